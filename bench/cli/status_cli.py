"""``locobench status EXP --profile P``: done/running/failed/pending runs per cell."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from bench.cli import add_spec_arguments
from bench.run.store import STATES


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_spec_arguments(p)
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")


def status(experiment: str, profile: str, results: str) -> dict:
    """The ``--json`` object: every run with its state, totals and per-cell counts."""
    from bench.run import runner
    from bench.run.spec import load_experiment

    exp = load_experiment(experiment)
    specs = runner.expand(exp, profile)
    st = runner.states(specs, results)
    from bench.analysis.aggregate import score_problem
    from bench.run.store import read_status, run_dir

    runs = [{"run_id": s.run_id, "task": s.task, "method": s.method, "label": s.label, "seed": s.seed,
             "state": st[s.run_id]} for s in specs]
    for r, s in zip(runs, specs):  # done for the runner, but not scored by the readers (e.g. over budget)
        if r["state"] in ("done", "failed"):
            rd = run_dir(results, s.experiment, s.profile, s.run_id)
            # what ended training (records from before these fields: None)
            rec = read_status(rd) or {}
            r["env_steps_used"], r["stopped_by"] = rec.get("env_steps_used"), rec.get("stopped_by")
            r["budget_env_steps"] = int(s.budget["env_steps"])
            r["summary"] = run_summary(r)
        if r["state"] == "done":
            why = score_problem(run_dir(results, s.experiment, s.profile, s.run_id))
            r["scored"], r["not_scored_reason"] = why is None, why
    cells: dict[tuple[str, str], dict[str, int]] = {}
    for r in runs:
        c = cells.setdefault((r["task"], r["label"]), {k: 0 for k in STATES})
        c[r["state"]] += 1
    known = {r["run_id"] for r in runs}
    runs_root = Path(results) / exp.name / profile / "runs"
    other = sorted(p.name for p in runs_root.iterdir() if p.is_dir() and p.name not in known) \
        if runs_root.is_dir() else []
    return {"experiment": exp.name, "profile": profile, "runs": runs,
            # folders whose id the current spec does not produce (old configs/budgets/versions): never pooled
            "not_in_current_spec": other,
            "counts": {k: sum(r["state"] == k for r in runs) for k in STATES},
            "cells": [{"task": t, "label": lab, **c} for (t, lab), c in cells.items()]}


def run_summary(r: dict) -> str:
    """A run's state with what ended its training when that was not its env-step budget, e.g. "done
    (stopped by wall_s at 3,384 of 960,000,000 env steps)"; just the state otherwise (and for records
    without ``stopped_by``)."""
    state, by, used, budget = r.get("state"), r.get("stopped_by"), r.get("env_steps_used"), r.get("budget_env_steps")
    if by in (None, "env_steps") or used is None:
        return str(state)
    of = f" of {budget:,}" if isinstance(budget, int) else ""
    return f"{state} (stopped by {by} at {int(used):,}{of} env steps)"


def main(args: argparse.Namespace) -> int:
    from bench.run.spec import ExperimentError

    try:
        out = status(args.experiment, args.profile, args.results)
    except ExperimentError as e:
        print(f"locobench status: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    wt = max([len(c["task"]) for c in out["cells"]] + [4])
    wl = max([len(c["label"]) for c in out["cells"]] + [5])
    print(f"{out['experiment']} / {out['profile']}")
    print(f"{'task':<{wt}}  {'label':<{wl}}  " + "  ".join(f"{k:>7}" for k in STATES))
    for c in out["cells"]:
        print(f"{c['task']:<{wt}}  {c['label']:<{wl}}  " + "  ".join(f"{c[k]:>7}" for k in STATES))
    tot = out["counts"]
    print(f"{'total':<{wt}}  {'':<{wl}}  " + "  ".join(f"{tot[k]:>7}" for k in STATES))
    short = [r for r in out["runs"] if r["state"] == "done" and r.get("stopped_by") == "wall_s"]
    if short:
        print(f"{len(short)} done run(s) stopped by their wall-clock limit before their env-step budget:")
        for r in short:
            print(f"  {r['run_id']}  {r['task']} {r['label']} seed {r['seed']}: {r['summary']}")
    unscored = [r for r in out["runs"] if r.get("scored") is False]
    if unscored:
        print(f"{len(unscored)} done run(s) not scored by the readers:")
        for r in unscored:
            print(f"  {r['run_id']}  {r['task']} {r['label']} seed {r['seed']}: {r['not_scored_reason']}")
    if out["not_in_current_spec"]:
        print(f"{len(out['not_in_current_spec'])} run folder(s) not in the current spec (another config, budget or "
              "version; no reader pools them): " + ", ".join(out["not_in_current_spec"]))
    return 0
