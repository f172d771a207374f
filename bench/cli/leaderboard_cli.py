"""``locobench leaderboard EXP --profile P``: the leaderboard of the spec's finished, in-budget runs.

Printed to stdout; a file is written only when asked: ``--out FILE`` and/or ``--reports DIR`` (then
``DIR/<experiment>-<profile>-leaderboard.<format>``). Nothing is written into the repository by default.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from bench.cli import add_reps_argument, add_spec_arguments


def add_arguments(p: argparse.ArgumentParser) -> None:
    from bench.analysis.leaderboard import FORMATS

    add_spec_arguments(p)
    p.add_argument("--format", default="md", choices=FORMATS,
                   help="output format (default: md; html: a standalone page with sortable tables)")
    p.add_argument("--out", default=None, help="also write to this file")
    p.add_argument("--reports", default=None,
                   help="also write DIR/<experiment>-<profile>-leaderboard.<format> (default: write no file)")
    add_reps_argument(p)


def main(args: argparse.Namespace) -> int:
    from bench.analysis import leaderboard
    from bench.analysis.aggregate import load_for_spec

    tables = load_for_spec(args.results, args.experiment, args.profile)
    df, notes = leaderboard.leaderboard_table(tables, reps=args.reps)
    text = leaderboard.render(df, args.format, leaderboard.all_notes(tables, notes),
                              title=f"locobench leaderboard: {tables.experiment} ({args.profile})")
    sys.stdout.write(text)
    targets = []
    if args.reports:
        targets.append(Path(args.reports) / f"{tables.experiment}-{args.profile}-leaderboard.{args.format}")
    if args.out:
        targets.append(Path(args.out))
    for t in targets:
        t.parent.mkdir(parents=True, exist_ok=True)
        t.write_text(text)
    if targets:
        print(f"written: {', '.join(str(t) for t in targets)}", file=sys.stderr)
    return 0
