"""``locobench claims EXP --profile P [--json]``: every thesis claim with its verdict and evidence."""
from __future__ import annotations

import argparse
import json
import math
import textwrap

from bench.cli import add_reps_argument, add_spec_arguments


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_spec_arguments(p)
    p.add_argument("--json", action="store_true", help="print a JSON list of claims instead of text")
    add_reps_argument(p)


def claim_lines(df) -> list[str]:
    """The claims as text: verdict, claim, source; statistic with CI, test and p; seeds, budget, rule, reason."""
    import numpy as np

    lines = []
    for r in df.itertuples():
        val = "-" if not np.isfinite(r.value) else (
            f"{r.value:.3f}" + (f" [{r.ci_low:.3f}, {r.ci_high:.3f}]" if np.isfinite(r.ci_low) else ""))
        budget = "-" if not np.isfinite(r.budget_env_steps) else (
            f"{r.budget_env_steps:,.0f} env steps per run"
            + (f" = {100 * r.budget_fraction:.3g}% of the thesis budget" if np.isfinite(r.budget_fraction) else ""))
        test = f"{r.test}, p = {r.p_value:.3g}" if r.test and np.isfinite(r.p_value) else (r.test or "-")
        lines += [f"[{r.verdict.upper()}] {r.claim}  ({r.source})",
                  f"    statistic: {r.statistic} = {val}", f"    test: {test}",
                  f"    seeds per side: {r.seeds or '-'}    budget used: {budget}",
                  *textwrap.wrap(f"evidence rule: {r.rule or '-'}", 150, initial_indent="    ",
                                 subsequent_indent="      "),
                  *textwrap.wrap(f"reason: {r.reason}", 150, initial_indent="    ", subsequent_indent="      "), ""]
    return lines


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
        print("\n".join(claim_lines(df)))
    return 1 if (df.verdict == claims.ERROR).any() else 0
