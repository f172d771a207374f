"""Golden numbers: each built-in method's short fixed-seed run, stored next to its VERSION.

A method's ``VERSION`` is hashed into every run id, so a change of numbers must
come with a bump, or finished records of the old numbers are silently reused.
Each built-in method has a run here of a few seconds (tiny budget, fixed seed, on
``thesis/double_pendulum``) whose numbers -- the meter, the final evaluation, the
main curve, a fingerprint of the returned weights -- are stored in
``tests/golden/<method>.json`` with the method's version. The test fails when the
numbers change while the version did not (bump VERSION), and when the version
changed but the file was not regenerated. Regenerate (all, or some methods) with

    python -m tests.test_golden --update [method ...]

and commit the JSON files together with the VERSION bump.

The runs go through the method contract exactly as the runner does (resolved
config, metered budget, evaluation on :func:`algorithms.base.eval_seeds`, the
harness's final evaluation). Floats compare with a relative tolerance of 1e-6:
a change of algorithm moves them by far more, while a different BLAS build or
CPU may move the last bits.
"""
from __future__ import annotations

import argparse
import copy
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

GOLDEN_DIR = Path(__file__).resolve().parent / "golden"
UPDATE_COMMAND = "python -m tests.test_golden --update"
REL_TOL = 1e-6
TASK = "thesis/double_pendulum"

#: method -> (config overrides, budget): seconds each on a 2-core machine
RUNS: dict[str, tuple[dict, dict]] = {
    "ea": ({"population": 8, "workers": 1}, {"env_steps": 30_000, "eval_every": 10_000, "eval_episodes": 1}),
    "ppo": ({"traj_per_batch": 2, "n_envs": 1}, {"env_steps": 4000, "eval_every": 2000, "eval_episodes": 1}),
    # f = 0.8, K = 1: P = 6000, S = 24000, R = 12000, one generation of 2 x 6000
    "hybrid": ({"n_candidates": 1, "validation_episodes": 1, "ea_fraction": 0.8, "burn_in_iterations": 1,
                "ea": {"population": 2, "workers": 1}, "ppo": {"traj_per_batch": 2, "n_envs": 1}},
               {"env_steps": 30_000, "eval_every": 10_000, "eval_episodes": 1}),
    "sb3_ppo": ({"n_steps": 256, "batch_size": 64, "n_epochs": 2},
                {"env_steps": 512, "eval_every": 256, "eval_episodes": 1}),
    "sb3_sac": ({"learning_starts": 100, "batch_size": 32, "net_arch": [32, 32]},
                {"env_steps": 300, "eval_every": 150, "eval_episodes": 1}),
    "sb3_td3": ({"learning_starts": 100, "batch_size": 32, "net_arch": [32, 32]},
                {"env_steps": 300, "eval_every": 150, "eval_episodes": 1}),
}
SEED = 3


def _fingerprint(arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    """Sum, L2 norm and a few values of the returned weights (all float arrays, sorted by name)."""
    flat = np.concatenate([np.asarray(arrays[k], dtype=np.float64).ravel() for k in sorted(arrays)
                           if np.issubdtype(np.asarray(arrays[k]).dtype, np.floating)])
    idx = np.linspace(0, flat.size - 1, 6).astype(int)
    return {"n": int(flat.size), "sum": float(flat.sum()), "l2": float(np.sqrt((flat ** 2).sum())),
            "values": [float(v) for v in flat[idx]]}


def run_golden(method_name: str) -> dict[str, Any]:
    """The golden run of ``method_name`` through the train contract; its numbers as a JSON-able dict."""
    from algorithms.base import Budget, RunLog, eval_seeds, evaluate_policy
    from algorithms.registry import get_method
    from bench.run.runner import _seed_everything
    from tasks.registry import get_task

    overrides, budget_d = RUNS[method_name]
    task = get_task(TASK)
    method = get_method(method_name)
    config = method.resolve_config(task, copy.deepcopy(overrides))
    _seed_everything(SEED)
    budget = Budget(**budget_d).bind(lambda s: task.make_env(s))
    seeds = eval_seeds(SEED, int(budget_d["eval_episodes"]))
    log = RunLog(budget, lambda pol: evaluate_policy(lambda s: task.make_env(s), pol, seeds))
    policy = method.train(task, budget, SEED, copy.deepcopy(config), log)
    final = log.evaluate(policy)
    main = [r for r in log.curve if r["curve"] == "main"]
    out = {"method": method_name, "version": str(method.version), "task": TASK, "task_version": task.version,
           "seed": SEED, "overrides": overrides, "budget": budget_d, "meter": int(budget.meter.count),
           "final_return": float(final["return_mean"]), "final_length": float(final["length_mean"]),
           "main_curve": [[int(r["env_steps"]), float(r["return_mean"])] for r in main],
           "n_curve_points": len(log.curve), "weights": _fingerprint(policy.to_arrays())}
    return out


def _path(method_name: str) -> Path:
    return GOLDEN_DIR / f"{method_name}.json"


def _diff(stored: Any, now: Any, where: str = "") -> list[str]:
    """Places where ``now`` differs from ``stored`` (floats within REL_TOL are equal)."""
    if isinstance(stored, dict) and isinstance(now, dict):
        out = [f"{where}.{k}: missing" for k in stored if k not in now]
        out += [f"{where}.{k}: new" for k in now if k not in stored]
        for k in stored:
            if k in now:
                out += _diff(stored[k], now[k], f"{where}.{k}")
        return out
    if isinstance(stored, list) and isinstance(now, list):
        if len(stored) != len(now):
            return [f"{where}: length {len(stored)} -> {len(now)}"]
        return [d for i, (a, b) in enumerate(zip(stored, now)) for d in _diff(a, b, f"{where}[{i}]")]
    if isinstance(stored, float) or isinstance(now, float):
        if isinstance(stored, (int, float)) and isinstance(now, (int, float)) and \
                math.isclose(stored, now, rel_tol=REL_TOL, abs_tol=1e-12):
            return []
    elif stored == now:
        return []
    return [f"{where}: {stored!r} -> {now!r}"]


def check(method_name: str, now: dict[str, Any]) -> None:
    """Raise AssertionError unless ``now`` matches the stored golden numbers of ``method_name``."""
    path = _path(method_name)
    if not path.exists():
        raise AssertionError(f"no golden numbers for {method_name!r} ({path}); create them with "
                             f"`{UPDATE_COMMAND} {method_name}` and commit the file")
    stored = json.loads(path.read_text())
    if stored["version"] != now["version"]:
        raise AssertionError(
            f"{method_name}: VERSION is {now['version']!r} but {path.name} holds the numbers of version "
            f"{stored['version']!r}; regenerate them with `{UPDATE_COMMAND} {method_name}` and commit the file")
    diffs = _diff({k: v for k, v in stored.items() if k != "version"}, {k: v for k, v in now.items() if k != "version"})
    if diffs:
        raise AssertionError(
            f"{method_name}: the numbers of the golden run changed while VERSION stayed {now['version']!r}:\n  "
            + "\n  ".join(diffs[:12]) + ("\n  ..." if len(diffs) > 12 else "")
            + f"\nIf the change is intended, bump {method_name}'s VERSION (its run ids must move) and regenerate "
              f"with `{UPDATE_COMMAND} {method_name}`; otherwise the change altered numbers by accident.")


@pytest.mark.parametrize("method_name", sorted(RUNS))
def test_golden_numbers_match_the_method_version(method_name):
    check(method_name, run_golden(method_name))


def test_every_builtin_method_has_a_golden_run():
    from algorithms.registry import _BUILTIN, _load_builtins

    _load_builtins()
    assert set(RUNS) == set(_BUILTIN), "add a golden run for every built-in method"


def test_the_comparison_catches_a_change_and_a_stale_version(tmp_path, monkeypatch):
    now = {"version": "2", "meter": 10, "final_return": 1.0, "weights": {"values": [0.5, 0.25]}}
    monkeypatch.setattr(sys.modules[__name__], "GOLDEN_DIR", tmp_path)
    (tmp_path / "m.json").write_text(json.dumps(now))
    check("m", dict(now, final_return=1.0 + 1e-9))                 # within the tolerance
    with pytest.raises(AssertionError, match=r"(?s)final_return: 1.0 -> 1.001.*bump m's VERSION"):
        check("m", dict(now, final_return=1.001))
    with pytest.raises(AssertionError, match=r"weights.values\[1\]"):
        check("m", dict(now, weights={"values": [0.5, 0.3]}))
    with pytest.raises(AssertionError, match=r"meter: 10 -> 11"):
        check("m", dict(now, meter=11))
    with pytest.raises(AssertionError, match=r"(?s)VERSION is .3..*version .2..*--update m"):
        check("m", dict(now, version="3"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.test_golden", description=__doc__.split("\n")[0])
    ap.add_argument("--update", action="store_true", help="rewrite tests/golden/<method>.json from fresh runs")
    ap.add_argument("methods", nargs="*", help=f"methods (default: all of {sorted(RUNS)})")
    args = ap.parse_args(argv)
    names = args.methods or sorted(RUNS)
    bad = [n for n in names if n not in RUNS]
    if bad:
        ap.error(f"unknown method(s) {bad}; allowed: {sorted(RUNS)}")
    failed = 0
    for name in names:
        now = run_golden(name)
        if args.update:
            GOLDEN_DIR.mkdir(exist_ok=True)
            _path(name).write_text(json.dumps(now, indent=1, sort_keys=True) + "\n")
            print(f"wrote {_path(name)} (version {now['version']}, final return {now['final_return']:.6g})")
        else:
            try:
                check(name, now)
                print(f"{name}: ok (version {now['version']})")
            except AssertionError as e:
                failed += 1
                print(e)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
