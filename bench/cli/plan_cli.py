"""``locobench plan EXP --profile P [--jobs N] [--backend ray]``: env steps and wall time before any compute."""
from __future__ import annotations

import argparse
import sys


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("experiment", metavar="EXP",
                   help="experiment name (bench/experiments/<name>.yaml) or path to its YAML file")
    p.add_argument("--profile", required=True, help="budget profile defined by the experiment (smoke, quick, thesis)")
    p.add_argument("--jobs", type=int, default=None,
                   help="runs at once (Ray: slots; default: as many as when the rates were measured)")
    p.add_argument("--backend", choices=["local", "ray"], default="local",
                   help="local: this machine, shared as when the rates were measured; ray: --jobs slots")
    p.add_argument("--rates", default=None, help="rate table (default: bench/experiments/rates.json)")
    p.add_argument("--only-task", action="append", default=None, metavar="T", help="plan only task T (repeatable)")
    p.add_argument("--only-method", action="append", default=None, metavar="M",
                   help="plan only method label or name M (repeatable)")


def main(args: argparse.Namespace) -> int:
    from bench.run import plan, runner
    from bench.run.spec import ExperimentError, load_experiment

    try:
        table = plan.load_rates(args.rates or plan.RATES)
        specs = runner.select(runner.expand(load_experiment(args.experiment), args.profile),
                              args.only_task, args.only_method)
        p = plan.make_plan(specs, table, backend=args.backend, jobs=args.jobs)
    except (ExperimentError, plan.RateTableError, ValueError) as e:
        print(f"locobench plan: {e}", file=sys.stderr)
        return 2
    print("\n".join(plan.plan_lines(p)))
    return 0
