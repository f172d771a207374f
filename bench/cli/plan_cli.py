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
    p.add_argument("--nodes", type=int, default=None, metavar="K",
                   help="with --cores-per-node: plan for a cluster of K nodes, runs spread over cores where the "
                        "harness can (bench.run.cluster); prints the estimate, the critical path and the floor")
    p.add_argument("--cores-per-node", type=int, default=None, metavar="C", help="cores of each cluster node")
    p.add_argument("--layout", default=None, help="layout table (default: bench/experiments/layout.json)")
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
    if args.nodes is None and args.cores_per_node is None:
        return 0
    return _cluster(specs, table, args)


def _cluster(specs: list, table, args: argparse.Namespace) -> int:
    from bench.run import cluster, plan

    if args.nodes is None or args.cores_per_node is None:
        print("locobench plan: --nodes and --cores-per-node go together", file=sys.stderr)
        return 2
    try:
        lay = cluster.load_layout(args.layout or cluster.LAYOUT)
        cp = cluster.plan_cluster(specs, table, lay, args.nodes, args.cores_per_node)
    except (plan.RateTableError, ValueError) as e:
        print(f"locobench plan: {e}", file=sys.stderr)
        return 2
    print("")
    print("\n".join(cluster.cluster_lines(cp, lay)))
    return 0
