"""``locobench perf {ea,ppo}``: throughput against a baseline measured in the same run.

``ea``: (b) the EA's lockstep population evaluation with policy inference
(:class:`algorithms.population_eval.PopulationEvaluator`, Xavier populations,
a fresh seed set per generation) on ``--workers`` processes, and (a) the raw
MuJoCo limit of the same model: one process per worker, replaying episodes of
Xavier individuals recorded by the same evaluator -- their reset states and
applied controls, so the same physics and episode lengths -- with plain
``mj_step`` in C (``mujoco.rollout``: no Python per step, no policy). The two
alternate ``--rounds`` times (the time split among them), so that drift in a
shared machine's speed hits both alike. Prints ``limit_steps_per_s`` (summed
over processes), ``steps_per_s`` and ``ratio`` (wall clock; also per round),
and the same per CPU-second (``cpu_ratio``).

The default population, 2048, is a mid-run EA generation: the population
starts at appendix B's 128 and grows by its offspring (on thesis/walker2d
quick-profile runs it reaches 2000-3300 individuals by generation 8-10).

``ppo``: dispatched to :func:`bench.perf.perf_ppo.run` (ours vs Stable-Baselines3).
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import time
from typing import Any


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="which", metavar="which", required=True)
    p = sub.add_parser("ea", help="EA population evaluation vs the raw MuJoCo rate on all cores")
    p.add_argument("--task", default="thesis/walker2d", help="thesis task name (needs a Body)")
    p.add_argument("--population", type=int, default=2048,
                   help="individuals per generation (default: a mid-run EA generation)")
    p.add_argument("--seconds", type=float, default=10.0, help="seconds for each of the two measurements")
    p.add_argument("--generations", type=int, default=None,
                   help="evaluate this many generations instead of --seconds (the limit still runs --seconds)")
    p.add_argument("--rounds", type=int, default=5,
                   help="alternate the two measurements this many times (--seconds is split among them), so "
                        "that drift in the machine's speed affects both alike")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--batch", type=int, default=None, help="lockstep slots per worker (default: the EA's)")
    p.add_argument("--policy", choices=["ffnn", "rnn"], default="ffnn", help="policy kind")
    p.add_argument("--precision", choices=["float32", "float64"], default=None,
                   help="forward-pass dtype (default: the EA's, float32)")
    p.add_argument("--breakdown", action="store_true",
                   help="also time each part of the lockstep loop in one process (us per individual-step)")
    p.add_argument("--json", action="store_true", help="print only the JSON object")
    q = sub.add_parser("ppo", help="this PPO vs Stable-Baselines3 PPO, same settings")
    try:
        from bench.perf import perf_ppo
        perf_ppo.add_arguments(q)
    except ModuleNotFoundError as e:  # written by another helper
        if e.name != "bench.perf.perf_ppo":
            raise
        q.add_argument("--json", action="store_true")


def _limit_worker(body: Any, episodes: list[tuple[int, Any]], seconds: float, queue: Any) -> None:
    """Replay episodes (reset seed, applied controls) with mujoco.rollout for ``seconds``; put (steps, s)."""
    import mujoco
    import numpy as np
    from mujoco import rollout

    from tasks.base import make_rng, reset_episode

    model = body.make_model()
    data = mujoco.MjData(model)
    kind = mujoco.mjtState.mjSTATE_FULLPHYSICS
    starts = []
    for seed, _ in episodes:  # reset states prepared outside the timed loop
        reset_episode(body, model, data, make_rng(seed))
        st = np.empty(mujoco.mj_stateSize(model, kind))
        mujoco.mj_getState(model, data, st, kind)
        starts.append(st[None])
    ctrls = [c[None] for _, c in episodes]
    steps, i, t0, c0 = 0, 0, time.perf_counter(), time.process_time()
    while time.perf_counter() - t0 < seconds:
        k = i % len(ctrls)
        rollout.rollout(model, data, starts[k], ctrls[k])
        steps += ctrls[k].shape[1]
        i += 1
    queue.put((steps, time.perf_counter() - t0, time.process_time() - c0))


def measure_limit(body: Any, episodes: list[tuple[int, Any]], seconds: float,
                  workers: int) -> tuple[float, float, float]:
    """Raw MuJoCo stepping replaying ``episodes`` on ``workers`` processes (each cycles through its
    share): (steps, seconds, CPU seconds), the seconds being those at which steps / seconds is the
    per-process rates summed."""
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    queue = ctx.Queue()
    procs = [ctx.Process(target=_limit_worker, args=(body, episodes[w::workers] or episodes, seconds, queue))
             for w in range(workers)]
    for p in procs:
        p.start()
    results = [queue.get() for _ in procs]
    for p in procs:
        p.join()
    steps, cpu = float(sum(r[0] for r in results)), float(sum(r[2] for r in results))
    rate = float(sum(n / dt for n, dt, _ in results))
    return steps, steps / rate, cpu


def loop_breakdown(task: Any, spec: Any, batch: int, population: int = 1024) -> dict[str, float]:
    """Microseconds per individual-step of each part of one in-process lockstep evaluation of a Xavier
    population: MuJoCo stepping, forward pass, resets and refills, the body's functions, the rest."""
    import contextlib

    import numpy as np

    from algorithms import population_eval as pe

    body = task.body()  # this body, runner and their patched methods are thrown away afterwards
    runner = pe.LockstepRunner(body, spec, task.horizon, batch)
    spent: dict[str, float] = {}

    def timed(fn, key):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[key] = spent.get(key, 0.0) + time.perf_counter() - t0
        return wrapper

    def timed_plan(key):  # the lockstep loop runs the forward pass and body functions through plans it makes
        def patch(make_plan):
            def wrapper(*a, **k):
                return timed(make_plan(*a, **k), key)
            return wrapper
        return patch

    targets = [(pe, "forward_plan", timed_plan("forward")), (runner.sim, "step", "mujoco_step"),
               (pe._Jobs, "end", "resets_and_refills"), (body, "lockstep_plan", timed_plan("body_functions"))]
    X = spec.xavier(np.random.default_rng(0), population)
    seeds = np.array([pe.episode_seed(0, 0, i) for i in range(population)])
    with contextlib.ExitStack() as stack:
        for obj, name, key in targets:
            orig = getattr(obj, name)
            setattr(obj, name, key(orig) if callable(key) else timed(orig, key))
            stack.callback(setattr, obj, name, orig)
        t0 = time.perf_counter()
        res = runner.run(X, seeds)
        total = time.perf_counter() - t0
    steps = float(res.lengths.sum())
    out = {k: round(v / steps * 1e6, 2) for k, v in spent.items()}
    out["loop_rest"] = round((total - sum(spent.values())) / steps * 1e6, 2)
    out["total"] = round(total / steps * 1e6, 2)
    return out


def run_ea_perf(args: Any) -> dict:
    import os

    import numpy as np

    from algorithms import ea
    from algorithms.population_eval import LockstepRunner, PopulationEvaluator, default_workers, episode_seed
    from tasks.registry import get_task

    task = get_task(args.task)
    body = task.body()
    if body is None:
        raise SystemExit(f"locobench perf ea: --task {args.task!r} has no Body; use a thesis/* task")
    workers = args.workers or default_workers()
    rounds = max(1, int(args.rounds))
    cfg = ea.resolve_config(task, {"policy": args.policy, **({"precision": args.precision} if args.precision else {})})
    batch = int(args.batch or cfg["lockstep_batch"])
    spec = ea.policy_spec(task, cfg)
    rng = np.random.default_rng(0)
    load = os.getloadavg()[0]
    # the limit replays Xavier individuals' own episodes (the same reset states and applied controls, so
    # the same physics and episode lengths as what the EA evaluates)
    n_ref = min(args.population, 256)
    runner = LockstepRunner(body, spec, task.horizon, batch)
    runner.log_ctrl = True
    runner.run(spec.xavier(np.random.default_rng(12345), n_ref), np.array([episode_seed(1, 0, i) for i in range(n_ref)]))
    episodes = runner.ctrl_log
    steps, gens, cpu, elapsed, worker_cpu = 0, 0, 0.0, 0.0, 0.0
    lim_steps, lim_s, lim_cpu, per_round = 0.0, 0.0, 0.0, []
    with PopulationEvaluator(body, spec, task.horizon, workers, batch) as evaluator:
        evaluator.evaluate(spec.xavier(rng, min(8, args.population)), np.arange(min(8, args.population)))  # warm-up
        for r in range(rounds):
            # (b) the EA's evaluation; only evaluate() is timed (hand-out, stepping, results), not the
            # drawing of the benchmark's random populations
            r_steps, r_s = 0, 0.0
            while True:
                X = spec.xavier(rng, args.population)
                seeds = np.array([episode_seed(0, gens, i) for i in range(args.population)])
                t0, c0 = time.perf_counter(), time.process_time()
                res = evaluator.evaluate(X, seeds)
                r_s += time.perf_counter() - t0
                cpu += time.process_time() - c0  # this process's share (hand-out, waiting)
                r_steps += int(res.lengths.sum())
                if workers > 1:  # with one worker the evaluation ran in this process: counted above
                    cpu += res.cpu_s
                    worker_cpu += res.cpu_s
                gens += 1
                if args.generations is not None:
                    if gens >= args.generations * (r + 1) // rounds:
                        break
                elif r_s >= args.seconds / rounds:
                    break
            # (a) the raw MuJoCo limit, right after, so that drift in the machine's speed hits both
            l_steps, l_s, l_cpu = measure_limit(body, episodes, args.seconds / rounds, workers)
            steps, elapsed = steps + r_steps, elapsed + r_s
            lim_steps, lim_s, lim_cpu = lim_steps + l_steps, lim_s + l_s, lim_cpu + l_cpu
            per_round.append(round((r_steps / max(r_s, 1e-12)) / (l_steps / l_s), 3))
    rate = steps / elapsed
    limit = lim_steps / lim_s
    limit_per_cpu_s = lim_steps / lim_cpu  # per CPU-second of one process
    lengths = [len(c) for _, c in episodes]
    return {"task": task.name, "workers": workers, "population": args.population, "policy": args.policy,
            "precision": spec.dtype, "batch": batch, "generations": gens, "env_steps": steps, "rounds": rounds,
            "mean_episode_length": round(float(np.mean(lengths)), 1), "load_average_before": round(load, 2),
            "steps_per_s": round(rate, 1), "limit_steps_per_s": round(limit, 1), "ratio": round(rate / limit, 3),
            "ratio_per_round": per_round,
            # the workers' CPU seconds over workers x wall seconds (1.0: no worker ever waited)
            "worker_utilisation": round(worker_cpu / (workers * elapsed), 3) if workers > 1 else 1.0,
            # contention-robust view: steps per CPU-second (EA: workers + main process)
            "steps_per_cpu_s": round(steps / cpu, 1), "limit_steps_per_cpu_s": round(limit_per_cpu_s, 1),
            "cpu_ratio": round((steps / cpu) / limit_per_cpu_s, 3),
            **({"us_per_step_one_process": loop_breakdown(task, spec, batch)} if args.breakdown else {})}


def main(args: Any) -> int:
    if args.which == "ppo":
        from bench.perf import perf_ppo
        perf_ppo.run(args)
        return 0
    out = run_ea_perf(args)
    if args.json:
        print(json.dumps(out))
    else:
        print(f"EA population evaluation on {out['task']} ({out['workers']} workers, population "
              f"{out['population']}, {out['policy']} in {out['precision']}, {out['generations']} generations, mean episode "
              f"{out['mean_episode_length']} steps)")
        print(f"  EA evaluation with policy inference: {out['steps_per_s']:,.0f} steps/s")
        print(f"  raw MuJoCo mj_step limit, same episodes' lengths: {out['limit_steps_per_s']:,.0f} steps/s")
        if "us_per_step_one_process" in out:
            print("  one process, us per individual-step: " +
                  ", ".join(f"{k} {v}" for k, v in out["us_per_step_one_process"].items()))
        print(f"  ratio: {out['ratio']:.2f}, per round {out['ratio_per_round']}   (per CPU-second: {out['steps_per_cpu_s']:,.0f} vs "
              f"{out['limit_steps_per_cpu_s']:,.0f}, ratio {out['cpu_ratio']:.2f})")
    return 0
