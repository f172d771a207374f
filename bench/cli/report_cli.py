"""``locobench report EXP --profile P``: the report of the spec's results as a static web page
(``<reports>/<experiment>-<profile>/index.html``, its CSS, JS, figures as SVG and PNG and the gait
replays in that one folder; it opens from disk; the replays' 3D viewer needs ``make web-assets``,
else the page shows PNG filmstrips) and as a PDF typeset from the same content
(``<reports>/<experiment>-<profile>.pdf``). The web page's folder is also the reference folder (PDF
copy, leaderboard as Markdown and CSV, claims JSON, meta.json; see bench/report/reference.py).
Progress per section goes to stderr; exits 1 when a claim or a figure failed internally (the error
is shown in its place)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from bench.cli import add_reps_argument, add_spec_arguments


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_spec_arguments(p)
    p.add_argument("--out", default=None, help="PDF path (default: reports/<experiment>-<profile>.pdf)")
    p.add_argument("--reports", default="reports", help="reports directory (default: reports)")
    p.add_argument("--reference-out", default=None, metavar="DIR",
                   help="folder of the web page and the reference files (default: the PDF's path without .pdf, "
                        "i.e. reports/<experiment>-<profile>/); to commit one: reports/reference/<experiment>-<profile>")
    p.add_argument("--no-reference", action="store_true",
                   help="write the web page (reports/<experiment>-<profile>/) and the PDF, no reference files")
    add_reps_argument(p)
    p.add_argument("--no-replays", "--no-filmstrips", dest="no_filmstrips", action="store_true",
                   help="skip the gait replays (the 3D viewer's recordings, or the filmstrips without it)")


def main(args: argparse.Namespace) -> int:
    from bench.analysis import claims, leaderboard
    from bench.analysis.aggregate import load_for_spec
    from bench.report import reference
    from bench.report.report import write_report

    tables = load_for_spec(args.results, args.experiment, args.profile)
    name = tables.experiment
    out = Path(args.out) if args.out else Path(args.reports) / f"{name}-{args.profile}.pdf"
    ref = None if args.no_reference else Path(args.reference_out) if args.reference_out else \
        out.with_suffix("") if out.suffix else out.with_name(out.name + "-reference")
    site = ref if ref is not None else Path(args.reports) / f"{name}-{args.profile}"
    claims_df = claims.check_claims(tables, reps=args.reps)
    board = leaderboard.leaderboard_table(tables, reps=args.reps)
    errors: list[str] = []
    write_report(tables, out, name, args.profile, reps=args.reps, filmstrips=not args.no_filmstrips,
                 strip_dir=Path(args.reports) / f"{name}-{args.profile}-filmstrips", errors=errors, claims_df=claims_df,
                 board=board, site_dir=site, progress=True)
    print(f"written: web page {site / 'index.html'} (opens from disk)", file=sys.stderr)
    print(f"written: {out}", file=sys.stderr)
    if ref is not None:
        reference.write_reference(ref, tables, name, args.profile, args.reps, claims_df, board, pdf=out,
                                  experiment_arg=args.experiment)
        print(f"written: reference folder {ref}/ (compare a new run with: locobench compare RESULTS_DIR "
              f"--reference {ref})", file=sys.stderr)
    for e in errors:
        print(f"locobench report: error: {e}", file=sys.stderr)
    return 1 if errors else 0
