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
harness's final evaluation).

Each file also records the CPU its numbers came from (``recorded_on``: vendor,
family, model, model name and the SIMD flags that pick a kernel's code path, from
``/proc/cpuinfo``). On a CPU of that type (:func:`same_cpu_type`: same vendor,
family, model and those flags) the numbers must match bit for bit. Elsewhere
torch's CPU kernels (MKL, oneDNN) take other code paths and round differently:
PPO's final return moved by 1.2e-6 relative on an AMD EPYC, and by 0.9e-7-4.2e-7
here with MKL forced to SSE4.2 or AVX2 or torch's dispatch to plain C++; so floats
compare within ``OTHER_CPU_REL_TOL`` = 1e-4 there, ~80x the largest rounding
difference seen, while a real change (another seed, 200 more env steps: one more
PPO update, a 1% larger learning rate) moves PPO's final return by 4e-2 relative
or more, 400x the tolerance
(:func:`test_a_real_change_moves_the_numbers_far_beyond_the_tolerance`).
Integers (the meter, curve points, weight counts) compare exactly everywhere.
"""
from __future__ import annotations

import argparse
import copy
import json
import math
import platform
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

GOLDEN_DIR = Path(__file__).resolve().parent / "golden"
UPDATE_COMMAND = "python -m tests.test_golden --update"
#: float tolerance on a CPU of another type than the record's (module docstring); on the same type: exact
OTHER_CPU_REL_TOL = 1e-4
#: absolute floor of that tolerance, for weights near 0 (a real change moves weights by 1e-3 and more)
OTHER_CPU_ABS_TOL = 1e-8
TASK = "thesis/double_pendulum"
#: /proc/cpuinfo flags that select a different code path in MKL, oneDNN, torch or numpy kernels
ISA_FLAGS = ("sse4_1", "sse4_2", "avx", "avx2", "fma", "f16c", "avx512f", "avx512dq", "avx512cd", "avx512bw",
             "avx512vl", "avx512ifma", "avx512vbmi", "avx512_vbmi2", "avx512_vnni", "avx512_bf16", "avx512_fp16",
             "amx_tile", "amx_bf16", "amx_int8", "avx_vnni")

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


def cpu_info(cpuinfo: str | None = None) -> dict[str, Any]:
    """The CPU type from ``/proc/cpuinfo`` text (its first processor; the running machine's when None):
    vendor, family, model, model name, and which of :data:`ISA_FLAGS` it has. Without /proc/cpuinfo
    (not Linux) only the architecture is known, so no record counts as the same type."""
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            cpuinfo = ""
    fields: dict[str, str] = {}
    for line in cpuinfo.splitlines():
        if not line.strip():
            if fields:
                break  # the first processor's block is enough: all cores of a machine are one type
            continue
        k, _, v = line.partition(":")
        fields.setdefault(k.strip(), v.strip())
    flags = set(fields.get("flags", "").split())
    return {"arch": platform.machine(), "vendor": fields.get("vendor_id"), "family": fields.get("cpu family"),
            "model": fields.get("model"), "model_name": fields.get("model name"),
            "isa": [f for f in ISA_FLAGS if f in flags]}


def same_cpu_type(recorded: dict[str, Any] | None, running: dict[str, Any]) -> bool:
    """Whether ``running`` is a CPU of the type the golden numbers were ``recorded`` on: the same
    vendor, family and model and the same :data:`ISA_FLAGS` (the model name is informative only: VMs
    and clock speeds vary it). Unknown on either side is never the same type."""
    if not recorded:
        return False
    keys = ("vendor", "family", "model")
    return all(recorded.get(k) and recorded.get(k) == running.get(k) for k in keys) and \
        sorted(recorded.get("isa") or []) == sorted(running.get("isa") or [])


def _cpu_text(c: dict[str, Any] | None) -> str:
    if not c:
        return "not recorded"
    return (f"{c.get('model_name') or '?'} ({c.get('vendor') or '?'} family {c.get('family') or '?'} model "
            f"{c.get('model') or '?'}; {' '.join(c.get('isa') or []) or 'no SIMD flags known'})")


def run_golden(method_name: str, seed: int | None = None, overrides: dict | None = None,
               budget: dict | None = None) -> dict[str, Any]:
    """The golden run of ``method_name`` through the train contract; its numbers as a JSON-able dict.
    ``seed``, ``overrides`` and ``budget`` replace the golden run's (to show what a real change does)."""
    from algorithms.base import Budget, RunLog, eval_seeds, evaluate_policy
    from algorithms.registry import get_method
    from bench.run.runner import _seed_everything
    from tasks.registry import get_task

    overrides = RUNS[method_name][0] if overrides is None else overrides
    budget_d = RUNS[method_name][1] if budget is None else budget
    seed = SEED if seed is None else seed
    task = get_task(TASK)
    method = get_method(method_name)
    config = method.resolve_config(task, copy.deepcopy(overrides))
    _seed_everything(seed)
    budget = Budget(**budget_d).bind(lambda s: task.make_env(s))
    seeds = eval_seeds(seed, int(budget_d["eval_episodes"]))
    log = RunLog(budget, lambda pol: evaluate_policy(lambda s: task.make_env(s), pol, seeds))
    policy = method.train(task, budget, seed, copy.deepcopy(config), log)
    final = log.evaluate(policy)
    main = [r for r in log.curve if r["curve"] == "main"]
    out = {"method": method_name, "version": str(method.version), "task": TASK, "task_version": task.version,
           "seed": seed, "overrides": overrides, "budget": budget_d, "meter": int(budget.meter.count),
           "final_return": float(final["return_mean"]), "final_length": float(final["length_mean"]),
           "main_curve": [[int(r["env_steps"]), float(r["return_mean"])] for r in main],
           "n_curve_points": len(log.curve), "weights": _fingerprint(policy.to_arrays())}
    return out


def _path(method_name: str) -> Path:
    return GOLDEN_DIR / f"{method_name}.json"


def _diff(stored: Any, now: Any, where: str = "", exact: bool = True) -> list[str]:
    """Places where ``now`` differs from ``stored``: floats bit for bit when ``exact``, else within
    OTHER_CPU_REL_TOL (OTHER_CPU_ABS_TOL near 0); everything else exactly."""
    if isinstance(stored, dict) and isinstance(now, dict):
        out = [f"{where}.{k}: missing" for k in stored if k not in now]
        out += [f"{where}.{k}: new" for k in now if k not in stored]
        for k in stored:
            if k in now:
                out += _diff(stored[k], now[k], f"{where}.{k}", exact)
        return out
    if isinstance(stored, list) and isinstance(now, list):
        if len(stored) != len(now):
            return [f"{where}: length {len(stored)} -> {len(now)}"]
        return [d for i, (a, b) in enumerate(zip(stored, now)) for d in _diff(a, b, f"{where}[{i}]", exact)]
    if isinstance(stored, float) or isinstance(now, float):
        if isinstance(stored, (int, float)) and isinstance(now, (int, float)) and (
                stored == now if exact else
                math.isclose(stored, now, rel_tol=OTHER_CPU_REL_TOL, abs_tol=OTHER_CPU_ABS_TOL)):
            return []
    elif stored == now:
        return []
    return [f"{where}: {stored!r} -> {now!r}"]


def check(method_name: str, now: dict[str, Any], cpu: dict[str, Any] | None = None) -> None:
    """Raise AssertionError unless ``now`` matches the stored golden numbers of ``method_name``: bit for
    bit when ``cpu`` (default: the running machine's) is of the type they were recorded on, within
    OTHER_CPU_REL_TOL otherwise."""
    path = _path(method_name)
    if not path.exists():
        raise AssertionError(f"no golden numbers for {method_name!r} ({path}); create them with "
                             f"`{UPDATE_COMMAND} {method_name}` and commit the file")
    stored = json.loads(path.read_text())
    if stored["version"] != now["version"]:
        raise AssertionError(
            f"{method_name}: VERSION is {now['version']!r} but {path.name} holds the numbers of version "
            f"{stored['version']!r}; regenerate them with `{UPDATE_COMMAND} {method_name}` and commit the file")
    cpu = cpu_info() if cpu is None else cpu
    recorded = stored.get("recorded_on")
    exact = same_cpu_type(recorded, cpu)
    skip = ("version", "recorded_on")
    diffs = _diff({k: v for k, v in stored.items() if k not in skip}, {k: v for k, v in now.items() if k not in skip},
                  exact=exact)
    if diffs:
        how = (f"bit for bit: this CPU is of the type the numbers were recorded on, {_cpu_text(recorded)}"
               if exact else f"within a relative {OTHER_CPU_REL_TOL:g}: this CPU, {_cpu_text(cpu)}, is not of the "
                             f"type they were recorded on, {_cpu_text(recorded)}")
        raise AssertionError(
            f"{method_name}: the numbers of the golden run changed while VERSION stayed {now['version']!r} "
            f"(compared {how}):\n  "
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


#: /proc/cpuinfo of three made-up machines: the record's, the same type at another clock, an AMD
FAKE_INTEL = ("processor\t: 0\nvendor_id\t: GenuineIntel\ncpu family\t: 6\nmodel\t\t: 106\n"
              "model name\t: Intel(R) Xeon(R) Processor @ 2.60GHz\nflags\t\t: fpu sse4_2 avx avx2 fma avx512f "
              "avx512bw avx512vl\n\nprocessor\t: 1\nvendor_id\t: GenuineIntel\n")
FAKE_INTEL_2 = FAKE_INTEL.replace("2.60GHz", "3.10GHz")
FAKE_AMD = ("processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 23\nmodel\t\t: 49\n"
            "model name\t: AMD EPYC 7B12\nflags\t\t: fpu sse4_2 avx avx2 fma\n")


def test_cpu_info_reads_the_first_processor_and_the_isa_flags():
    c = cpu_info(FAKE_INTEL)
    assert (c["vendor"], c["family"], c["model"], c["model_name"]) == (
        "GenuineIntel", "6", "106", "Intel(R) Xeon(R) Processor @ 2.60GHz")
    assert c["isa"] == ["sse4_2", "avx", "avx2", "fma", "avx512f", "avx512bw", "avx512vl"]  # fpu is not an ISA flag
    assert cpu_info("")["vendor"] is None and not same_cpu_type(cpu_info(""), cpu_info(""))  # unknown: not the same
    assert isinstance(cpu_info()["isa"], list)  # the running machine's, whatever it is


def test_same_cpu_type_on_faked_cpus():
    rec = cpu_info(FAKE_INTEL)
    assert same_cpu_type(rec, cpu_info(FAKE_INTEL)) and same_cpu_type(rec, cpu_info(FAKE_INTEL_2))  # clock: same
    assert not same_cpu_type(rec, cpu_info(FAKE_AMD))
    assert not same_cpu_type(rec, cpu_info(FAKE_INTEL.replace(" avx512f", "")))  # another kernel path
    assert not same_cpu_type(rec, cpu_info(FAKE_INTEL.replace("106", "85")))
    assert not same_cpu_type(None, rec) and not same_cpu_type({}, rec)  # a file without a record


def test_the_comparison_is_exact_on_the_records_cpu_and_tolerant_elsewhere(tmp_path, monkeypatch):
    now = {"version": "2", "meter": 10, "final_return": 86.25830204312058, "weights": {"values": [0.5, -4.3e-4]}}
    monkeypatch.setattr(sys.modules[__name__], "GOLDEN_DIR", tmp_path)
    (tmp_path / "m.json").write_text(json.dumps(dict(now, recorded_on=cpu_info(FAKE_INTEL))))
    amd_like = dict(now, final_return=86.25819447552598)  # what the AMD EPYC gave: 1.2e-6 relative
    # the record's CPU type (also at another clock): bit for bit, so the AMD difference fails
    check("m", dict(now), cpu=cpu_info(FAKE_INTEL_2))
    with pytest.raises(AssertionError, match=r"(?s)compared bit for bit: this CPU is of the type.*"
                                             r"final_return: 86.25830204312058 -> 86.25819447552598"):
        check("m", amd_like, cpu=cpu_info(FAKE_INTEL))
    with pytest.raises(AssertionError, match=r"weights.values\[1\]"):
        check("m", dict(now, weights={"values": [0.5, -4.3e-4 * (1 + 1e-15)]}), cpu=cpu_info(FAKE_INTEL))
    # another CPU type: within 1e-4 relative, so the AMD difference passes and a real change does not
    check("m", amd_like, cpu=cpu_info(FAKE_AMD))
    check("m", dict(now, weights={"values": [0.5, -4.3e-4 + 3e-10]}), cpu=cpu_info(FAKE_AMD))  # near 0: abs floor
    with pytest.raises(AssertionError, match=r"(?s)within a relative 0.0001: this CPU, AMD EPYC 7B12 .*"
                                             r"not of the type they were recorded on, Intel.*final_return"):
        check("m", dict(now, final_return=now["final_return"] * (1 + 1e-3)), cpu=cpu_info(FAKE_AMD))
    with pytest.raises(AssertionError, match=r"meter: 10 -> 11"):  # integers: exact everywhere
        check("m", dict(now, meter=11), cpu=cpu_info(FAKE_AMD))
    # a file without a record of its CPU: every machine is "another type"
    (tmp_path / "m.json").write_text(json.dumps(now))
    check("m", amd_like, cpu=cpu_info(FAKE_INTEL))


def test_the_comparison_catches_a_change_and_a_stale_version(tmp_path, monkeypatch):
    now = {"version": "2", "meter": 10, "final_return": 1.0, "weights": {"values": [0.5, 0.25]}}
    monkeypatch.setattr(sys.modules[__name__], "GOLDEN_DIR", tmp_path)
    (tmp_path / "m.json").write_text(json.dumps(dict(now, recorded_on=cpu_info(FAKE_INTEL))))
    for cpu in (cpu_info(FAKE_INTEL), cpu_info(FAKE_AMD)):
        check("m", dict(now), cpu=cpu)
        with pytest.raises(AssertionError, match=r"(?s)final_return: 1.0 -> 1.001.*bump m's VERSION"):
            check("m", dict(now, final_return=1.001), cpu=cpu)
        with pytest.raises(AssertionError, match=r"weights.values\[1\]"):
            check("m", dict(now, weights={"values": [0.5, 0.3]}), cpu=cpu)
        with pytest.raises(AssertionError, match=r"meter: 10 -> 11"):
            check("m", dict(now, meter=11), cpu=cpu)
        with pytest.raises(AssertionError, match=r"(?s)VERSION is .3..*version .2..*--update m"):
            check("m", dict(now, version="3"), cpu=cpu)


def test_a_real_change_moves_the_numbers_far_beyond_the_tolerance():
    """PPO, the method whose numbers move across CPUs: another seed (3.9 relative, measured), 200 more env
    steps (one more update of 2 trajectories; 4.2e-2) and a 1% larger learning rate (4.5e-2) each move its
    final return by >= 100x OTHER_CPU_REL_TOL."""
    base = json.loads(_path("ppo").read_text())["final_return"]
    overrides, budget = RUNS["ppo"]
    changed = {"another seed": run_golden("ppo", seed=SEED + 1),
               "one more update": run_golden("ppo", budget=dict(budget, env_steps=budget["env_steps"] + 200)),
               "lr 1% larger": run_golden("ppo", overrides=dict(overrides, lr=1.01e-4))}
    rel = {k: abs(v["final_return"] - base) / abs(base) for k, v in changed.items()}
    assert all(r >= 100 * OTHER_CPU_REL_TOL for r in rel.values()), rel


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
            now["recorded_on"] = cpu_info()
            _path(name).write_text(json.dumps(now, indent=1, sort_keys=True) + "\n")
            print(f"wrote {_path(name)} (version {now['version']}, final return {now['final_return']:.6g}, "
                  f"on {_cpu_text(now['recorded_on'])})")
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
