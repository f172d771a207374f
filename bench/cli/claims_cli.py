"""``locobench claims EXP --profile P [--json]``: every thesis claim with its verdict and evidence."""
from __future__ import annotations

import argparse

from bench.cli import add_reps_argument, add_spec_arguments


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_spec_arguments(p)
    p.add_argument("--json", action="store_true", help="print a JSON list of claims instead of text")
    add_reps_argument(p)


def main(args: argparse.Namespace) -> int:
    from bench.analysis import claims
    from bench.analysis.aggregate import load_for_spec

    tables = load_for_spec(args.results, args.experiment, args.profile)
    df = claims.check_claims(tables, reps=args.reps)
    if args.json:
        print(claims.claims_json(tables, args.profile, df))
    else:
        print(f"{tables.experiment} / {args.profile}: {len(tables.runs)} finished in-budget runs scored, "
              f"{len(tables.excluded)} not scored, {len(tables.stale)} folders not in the current spec\n")
        print("\n".join(claims.claim_lines(df)))
    return 1 if (df.verdict == claims.ERROR).any() else 0
