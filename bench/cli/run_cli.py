"""``locobench run EXP --profile P``: run an experiment matrix, skipping finished runs."""
from __future__ import annotations

import argparse
import os
import sys

from bench.cli import add_spec_arguments


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_spec_arguments(p)
    p.add_argument("--jobs", type=int, default=None,
                   help="runs executed at once (default: os.cpu_count()); a method's own workers "
                        "(the EA's) come on top, so use --jobs 1 to give each run the whole machine")
    p.add_argument("--backend", choices=["local", "ray", "inline"], default="local",
                   help="local process pool (default), Ray (optional dependency), or inline (this process)")
    p.add_argument("--address", default=None, help="Ray cluster address (default: start a local instance)")
    p.add_argument("--run-cores", type=int, default=None, metavar="N",
                   help="cores one run may use for its parallel parts: with --backend ray, N Ray actors per run "
                        "(the EA's population evaluation); locally, N worker processes. The numbers do not "
                        "depend on it (default: each method's own)")
    p.add_argument("--only-task", action="append", default=None, metavar="T", help="run only task T (repeatable)")
    p.add_argument("--only-method", action="append", default=None, metavar="M",
                   help="run only method label or name M (repeatable)")
    p.add_argument("--shard", default=None, metavar="I/N",
                   help="run only shard I of N (1..N), a deterministic split balanced by expected run time, "
                        "for Slurm array jobs or separate machines; gather the folders with `locobench merge`")
    p.add_argument("--dry-run", action="store_true", help="list the runs, their ids and states; run nothing")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def main(args: argparse.Namespace) -> int:
    from bench.run import runner
    from bench.run.shard import ShardError
    from bench.run.spec import ExperimentError, load_experiment

    if args.run_cores is not None and args.run_cores < 1:
        print(f"locobench run: --run-cores {args.run_cores} must be >= 1", file=sys.stderr)
        return 2
    try:
        exp = load_experiment(args.experiment)
        specs = runner.select(runner.expand(exp, args.profile), args.only_task, args.only_method)
        shard = _shard(specs, args.shard)
    except (ExperimentError, ShardError) as e:
        print(f"locobench run: {e}", file=sys.stderr)
        return 2
    if shard is not None:
        specs, (i, n), digest = shard
        print(f"shard {i}/{n}: {len(specs)} runs (split {digest}: every shard of one split prints the same)",
              flush=True)
    print(_plan_line(specs, args), flush=True)
    if args.dry_run:
        st = runner.states(specs, args.results)
        print(f"{'run_id':<16}  {'state':<8}  {'task':<24}  {'label':<12}  {'seed':>4}  {'env_steps':>12}")
        for s in specs:
            print(f"{s.run_id:<16}  {st[s.run_id]:<8}  {s.task:<24}  {s.label:<12}  {s.seed:>4}  "
                  f"{s.budget['env_steps']:>12,}")
        counts = {k: sum(v == k for v in st.values()) for k in ("done", "running", "failed", "pending", "corrupt")}
        print(f"{len(specs)} runs: " + ", ".join(f"{v} {k}" for k, v in counts.items()))
        return 0
    log = (lambda m: print(m, file=sys.stderr, flush=True)) if args.no_progress else None
    try:
        if shard is None:
            res = runner.run_matrix(exp, args.profile, results=args.results, jobs=args.jobs or os.cpu_count(),
                                    backend=args.backend, address=args.address, only_task=args.only_task,
                                    only_method=args.only_method, progress=not args.no_progress, log=log,
                                    run_cores=args.run_cores)
        else:
            res = runner.run_specs(specs, args.results, args.jobs or os.cpu_count() or 1, args.backend, args.address,
                                   desc=f"{exp.name}/{args.profile} shard {args.shard}",
                                   progress=not args.no_progress, log=log, run_cores=args.run_cores)
    except (ExperimentError, RuntimeError, ValueError) as e:
        print(f"locobench run: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("locobench run: interrupted; finished runs are kept, run the same command again to resume",
              file=sys.stderr)
        return 130
    n_done = sum(v == "done" for v in res.states.values())
    print(f"{exp.name}/{args.profile}: {n_done}/{len(specs)} done, {len(res.executed)} executed now, "
          f"{len(res.failed)} failed, {len(res.skipped_running)} running elsewhere", file=sys.stderr)
    return 1 if res.failed else 0


def _shard(specs: list, text: str | None) -> tuple[list, tuple[int, int], str] | None:
    """``--shard I/N``: the shard's runs (bench.run.shard, balanced with the committed rate table)."""
    if text is None:
        return None
    from bench.run import plan
    from bench.run.shard import assignment_digest, parse_shard, select_shard

    i, n = parse_shard(text)
    try:
        table = plan.load_rates()
    except plan.RateTableError:
        table = None   # weights from the budgets alone; the digest printed shows whether shards agree
    return select_shard(specs, i, n, table), (i, n), assignment_digest(specs, n, table)


def _plan_line(specs: list, args: argparse.Namespace) -> str:
    """``locobench plan``'s summary for these runs (or why there is none), the first line ``run`` prints."""
    from bench.run import plan

    try:
        return plan.summary_line(plan.make_plan(specs, plan.load_rates(), backend=args.backend, jobs=args.jobs))
    except (plan.RateTableError, ValueError) as e:
        return f"plan: {len(specs)} runs, {sum(int(s.budget['env_steps']) for s in specs):,} env steps; no time estimate ({e})"
