"""``locobench perf rates EXP --profile P``: the planner's rate table, measured.

A rate is env steps per wall second of whole runs (evaluation and start-up included), summed
over finished runs as their provenance recorded them. Either from the finished runs of the
experiment's current spec in ``--results``, or (``--measure``) by running seed 0 of every
cell now, its budget cut to ``--steps`` (or the smallest budget the method accepts, e.g. one
whole EA generation for the hybrid; evaluation interval and episodes unchanged, so evaluation
costs the same share of a run), ``--jobs`` runs at once.
"""
from __future__ import annotations

import argparse
import json
import sys


def add_arguments(p: argparse.ArgumentParser) -> None:
    from bench.cli import add_spec_arguments

    add_spec_arguments(p)
    p.add_argument("--jobs", type=int, required=True,
                   help="how many runs executed at once when these runs were computed (the runner's --jobs); "
                        "with --measure, how many to run at once now")
    p.add_argument("--measure", action="store_true",
                   help="run seed 0 of every cell now (short budgets, in a temporary results folder) "
                        "instead of reading --results")
    p.add_argument("--steps", type=int, default=100_000,
                   help="with --measure: env steps per calibration run (default 100000; never more than "
                        "the cell's budget, never less than the method accepts)")
    p.add_argument("--out", default=None, help="where to write the table (default: bench/experiments/rates.json)")
    p.add_argument("--json", action="store_true", help="print the table as JSON")


def main(args: argparse.Namespace) -> int:
    from bench.run import plan, runner
    from bench.run.spec import ExperimentError, load_experiment

    if args.steps < 1:
        print(f"locobench perf rates: --steps={args.steps} must be >= 1", file=sys.stderr)
        return 2
    source = f"locobench perf rates {args.experiment} --profile {args.profile} --jobs {args.jobs}"
    try:
        exp = load_experiment(args.experiment)
        specs = runner.expand(exp, args.profile)
        if args.measure:
            import tempfile

            source += f" --measure --steps {args.steps}"
            with tempfile.TemporaryDirectory(prefix="locobench-rates-") as tmp:
                specs = calibration_specs(specs, args.steps)
                runner.run_specs(specs, tmp, args.jobs, desc="perf rates")
                table = plan.measure_rates(specs, tmp, args.jobs, source=source)
        else:
            table = plan.measure_rates(specs, args.results, args.jobs, source=source)
    except (ExperimentError, plan.RateTableError) as e:
        print(f"locobench perf rates: {e}", file=sys.stderr)
        return 2
    out = args.out or plan.RATES
    from bench.run.store import atomic_write_bytes

    blob = json.dumps(table.to_json(), indent=1, sort_keys=True) + "\n"
    atomic_write_bytes(out, blob.encode())
    print(blob if args.json else f"wrote {out}: {sum(len(r) for r in table.rates.values())} rates "
          f"({plan.machine_line(table)})")
    return 0


def calibration_specs(specs: list, steps: int) -> list:
    """Seed 0 (the first seed) of every cell, its budget cut to ``steps`` (never below what the
    method's own budget check needs, never above the cell's budget)."""
    import dataclasses

    out, seen = [], set()
    for s in specs:
        if (s.task, s.label) in seen:
            continue
        seen.add((s.task, s.label))
        n = _smallest_feasible(s, int(min(s.budget["env_steps"], steps)))
        budget = dict(s.budget, env_steps=n, eval_every=min(int(s.budget["eval_every"]), n))
        out.append(dataclasses.replace(s, budget=budget, run_id=f"{s.run_id[:8]}cal{n:x}"[:16]))
    return out


def _smallest_feasible(spec, n: int) -> int:
    """``n``, or (x1.25 steps) the smallest budget up to the cell's own that the method's
    ``check_budget`` accepts (e.g. the hybrid needs one whole EA generation before PPO)."""
    from algorithms.registry import get_method
    from tasks.registry import get_task

    method, task, full = get_method(spec.method), get_task(spec.task), int(spec.budget["env_steps"])
    while True:
        try:
            method.validate_budget(task, spec.config, dict(spec.budget, env_steps=n))
            return n
        except ValueError:
            if n >= full:
                return full
            n = min(full, int(n * 1.25) + 1)

