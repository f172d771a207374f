"""``locobench claims EXP --profile P [--json]``: every thesis claim with its verdict and evidence."""
from __future__ import annotations

import argparse
import json
import math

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
        rows = [{k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in r.items()}
                for r in df.to_dict(orient="records")]
        print(json.dumps({"experiment": tables.experiment, "profile": args.profile,
                          "runs_scored": len(tables.runs), "runs_not_scored": len(tables.excluded),
                          "not_in_current_spec": list(tables.stale.run_id), "claims": rows}, indent=2))
    else:
        print(f"{tables.experiment} / {args.profile}: {len(tables.runs)} finished in-budget runs scored, "
              f"{len(tables.excluded)} not scored, {len(tables.stale)} folders not in the current spec\n")
        print("\n".join(claims.claim_lines(df)))
    return 1 if (df.verdict == claims.ERROR).any() else 0
