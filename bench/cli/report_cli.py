"""``locobench report EXP --profile P``: the PDF report of the spec's results; exits 1 when a
claim or a figure failed internally (the error is on its page)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from bench.cli import add_reps_argument, add_spec_arguments


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_spec_arguments(p)
    p.add_argument("--out", default=None, help="PDF path (default: reports/<experiment>-<profile>.pdf)")
    p.add_argument("--reports", default="reports", help="reports directory (default: reports)")
    add_reps_argument(p)
    p.add_argument("--no-filmstrips", action="store_true", help="skip rendering gait filmstrips")


def main(args: argparse.Namespace) -> int:
    from bench.analysis.aggregate import load_for_spec
    from bench.report.report import write_report

    tables = load_for_spec(args.results, args.experiment, args.profile)
    name = tables.experiment
    out = Path(args.out) if args.out else Path(args.reports) / f"{name}-{args.profile}.pdf"
    errors: list[str] = []
    write_report(tables, out, name, args.profile, reps=args.reps, filmstrips=not args.no_filmstrips,
                 strip_dir=Path(args.reports) / f"{name}-{args.profile}", errors=errors)
    print(f"written: {out}", file=sys.stderr)
    for e in errors:
        print(f"locobench report: error: {e}", file=sys.stderr)
    return 1 if errors else 0
