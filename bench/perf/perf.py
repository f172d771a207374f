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

``vec``: (b) :class:`tasks.vector.ThesisVectorEnv` (``--envs`` copies on ``--workers`` processes)
stepping random actions (uniform in [-1, 1], drawn before the timed loop), autoresets included, vs (a)
the same raw MuJoCo limit as ``ea``, replaying random-action episodes of the same body recorded from the
single Gym env (reset states and applied controls). Alternating ``--rounds`` as ``ea``; prints both rates,
``ratio``, per round, and the same per CPU-second (workers' CPU read from ``/proc``). ``--breakdown``
adds :func:`vec_breakdown`: each part of a step timed in one process against the limit in that process,
and ``bound_ratio``, the ratio no lockstep design around the same per-step code can pass; and
:func:`vec_without_barrier`: one independent one-process vector env per core, every core busy, no barrier.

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
    v = sub.add_parser("vec", help="the batched thesis vector env vs the raw MuJoCo rate on all cores")
    v.add_argument("--task", default="thesis/walker2d", help="thesis task name (needs a Body)")
    v.add_argument("--envs", type=int, default=64, help="copies in the vector env")
    v.add_argument("--seconds", type=float, default=10.0, help="seconds for each of the two measurements")
    v.add_argument("--rounds", type=int, default=5, help="alternate the two measurements this many times")
    v.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    v.add_argument("--no-info-terms", action="store_true", help="leave the reward terms out of the infos")
    v.add_argument("--spin-s", type=float, default=None,
                   help="seconds a process busy-waits before it blocks (default: the vector env's)")
    v.add_argument("--breakdown", action="store_true",
                   help="also time each part of a step in one process against the one-process limit (us per "
                        "env step) and the ratio a wait-free spread over the cores would give")
    v.add_argument("--json", action="store_true", help="print only the JSON object")
    q = sub.add_parser("ppo", help="this PPO vs Stable-Baselines3 PPO, same settings")
    try:
        from bench.perf import perf_ppo
        perf_ppo.add_arguments(q)
    except ModuleNotFoundError as e:  # written by another helper
        if e.name != "bench.perf.perf_ppo":
            raise
        q.add_argument("--json", action="store_true")
    from bench.perf import rates
    rates.add_arguments(sub.add_parser("rates", help="the planner's rate table, from an experiment's finished runs"))
    from bench.perf import cluster_perf
    cluster_perf.add_arguments(sub.add_parser("cluster", help="one walker2d run spread over simulated Ray nodes "
                                                         "vs the local backend: rate ratio, checkpoint cost"))
    from bench.perf import layout
    layout.add_arguments(sub.add_parser("layout", help="the cluster planner's numbers: serial shares, Ray round "
                                                       "trip and bandwidth (bench/experiments/layout.json)"))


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
    import numpy as np

    from algorithms import population_eval as pe
    from tasks.lockstep import StepTimer

    timer = StepTimer()  # the runner wraps its parts with it: forward, mujoco_step, resets_and_refills, body_functions
    runner = pe.LockstepRunner(task.body(), spec, task.horizon, batch, timer=timer)
    X = spec.xavier(np.random.default_rng(0), population)
    seeds = np.array([pe.episode_seed(0, 0, i) for i in range(population)])
    t0 = time.perf_counter()
    res = runner.run(X, seeds)
    total = time.perf_counter() - t0
    spent = timer.spent
    steps = float(res.lengths.sum())
    out = {k: round(v / steps * 1e6, 2) for k, v in spent.items()}
    out["loop_rest"] = round((total - sum(spent.values())) / steps * 1e6, 2)
    out["total"] = round(total / steps * 1e6, 2)
    return out


def _thesis_setup(args: Any, which: str) -> tuple[Any, Any, int, int]:
    """(task, a fresh Body, workers, rounds) of a ``perf ea`` / ``perf vec`` run; a task without a Body exits."""
    from tasks.registry import get_task
    from tasks.vector import available_cores

    task = get_task(args.task)
    body = task.body()
    if body is None:
        raise SystemExit(f"locobench perf {which}: --task {args.task!r} has no Body; use a thesis/* task")
    return task, body, args.workers or available_cores(), max(1, int(args.rounds))


def _reference_episodes(body: Any, spec: Any, horizon: int, batch: int, n: int) -> list:
    """(reset seed, applied controls) of ``n`` Xavier individuals' episodes: what the raw MuJoCo limit
    replays (the same reset states and controls, so the same physics and episode lengths as the EA's)."""
    import numpy as np

    from algorithms.population_eval import LockstepRunner, episode_seed

    runner = LockstepRunner(body, spec, horizon, batch)
    runner.log_ctrl = True
    runner.run(spec.xavier(np.random.default_rng(12345), n), np.array([episode_seed(1, 0, i) for i in range(n)]))
    return runner.ctrl_log


def _ea_round(evaluator: Any, spec: Any, rng: Any, args: Any, gens: int, r: int, rounds: int,
              workers: int) -> tuple[int, float, float, float, int]:
    """One round of the EA's evaluation: only ``evaluate()`` is timed (hand-out, stepping, results), not the
    drawing of the benchmark's random populations. (steps, seconds, CPU s, workers' CPU s, generations)."""
    import numpy as np

    from algorithms.population_eval import episode_seed

    r_steps, r_s, cpu, worker_cpu = 0, 0.0, 0.0, 0.0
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
    return r_steps, r_s, cpu, worker_cpu, gens


def run_ea_perf(args: Any) -> dict:
    import os

    import numpy as np

    from algorithms import ea
    from algorithms.population_eval import PopulationEvaluator

    task, body, workers, rounds = _thesis_setup(args, "ea")
    cfg = ea.resolve_config(task, {"policy": args.policy, **({"precision": args.precision} if args.precision else {})})
    batch = int(args.batch or cfg["lockstep_batch"])
    spec = ea.policy_spec(task, cfg)
    rng = np.random.default_rng(0)
    load = os.getloadavg()[0]
    episodes = _reference_episodes(body, spec, task.horizon, batch, min(args.population, 256))
    steps, gens, cpu, elapsed, worker_cpu = 0, 0, 0.0, 0.0, 0.0
    lim_steps, lim_s, lim_cpu, per_round = 0.0, 0.0, 0.0, []
    with PopulationEvaluator(body, spec, task.horizon, workers, batch) as evaluator:
        evaluator.evaluate(spec.xavier(rng, min(8, args.population)), np.arange(min(8, args.population)))  # warm-up
        for r in range(rounds):
            r_steps, r_s, r_cpu, r_wcpu, gens = _ea_round(evaluator, spec, rng, args, gens, r, rounds, workers)
            cpu, worker_cpu = cpu + r_cpu, worker_cpu + r_wcpu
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


def _proc_cpu_s(pid: int) -> float:
    """User + system CPU seconds of a live process (Linux ``/proc``; 0.0 where unavailable)."""
    import os
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def random_episodes(task: Any, n_episodes: int, seed: int = 0) -> list[tuple[int, Any]]:
    """(reset seed, applied controls (T, nu)) of ``n_episodes`` random-action episodes of the single Gym env."""
    import numpy as np

    rng = np.random.default_rng(seed)
    env = task.make_env()
    out = []
    for e in range(n_episodes):
        s = 10_000 + e
        env.reset(seed=s)
        ctrls, done = [], False
        while not done:
            _, _, term, trunc, _ = env.step(rng.uniform(-1.0, 1.0, size=task.act_dim))
            ctrls.append(env.unwrapped.data.ctrl.copy())
            done = term or trunc
        out.append((s, np.asarray(ctrls)))
    env.close()
    return out


def _step_random(env: Any, pool: Any, k: int, seconds: float) -> tuple[int, float, int, int]:
    """Step ``env`` with the rows of ``pool`` from ``k`` on (cycled), 16 calls at a time, until ``seconds``
    have passed: (env steps, seconds, episodes ended, the next ``k``). The one timed loop of ``perf vec``."""
    import numpy as np

    steps = ended = 0
    t0 = time.perf_counter()
    while True:
        for _ in range(16):
            _, _, term, trunc, _ = env.step(pool[k % len(pool)])
            ended += int(np.count_nonzero(term | trunc))
            k += 1
        steps += 16 * env.num_envs
        elapsed = time.perf_counter() - t0
        if elapsed >= seconds:
            return steps, elapsed, ended, k


class _Box:
    """A one-slot stand-in for a queue (``_limit_worker`` run in this process)."""

    def put(self, item: Any) -> None:
        self.item = item


def vec_breakdown(task: Any, body: Any, n: int, episodes: list[tuple[int, Any]], seconds: float, rounds: int,
                  info_terms: bool = True) -> dict[str, float]:
    """Microseconds per env step of each part of :class:`tasks.vector.ThesisVectorEnv`'s step, all ``n``
    envs in this one process (``workers=1``: no waiting), alternating ``rounds`` times with the limit's
    replay (``mujoco.rollout``) in this process, medians over the rounds.

    Parts: ``mujoco_step`` (the batch's C step call), ``body_functions`` (the body's ``lockstep_plan``:
    observation, reward, termination; and ``reward_terms`` for the infos), ``resets`` (autoresets, starts
    made ahead included), ``share_rest`` (the action clip, copies, truncation checks), ``api`` (``step``
    outside the share: the action cast, the returned copies, the infos; and the timed loop's own count of
    ended episodes, as in the main measurement). ``total`` is their sum, ``limit``
    the replay's us per step, and ``bound_ratio`` = limit / total: the ratio a spread over the cores with
    no waiting and each process as fast as this one would reach -- the ceiling of any barrier design
    around this per-step code.
    """
    import numpy as np

    from tasks.lockstep import StepTimer
    from tasks.vector import ThesisVectorEnv

    parts = ("mujoco_step", "body_functions", "resets", "share_rest", "api")
    pool = np.random.default_rng(2).uniform(-1.0, 1.0, size=(1024, n, task.act_dim))
    per_round: dict[str, list[float]] = {k: [] for k in (*parts, "total", "limit")}
    timer = StepTimer()  # the env's own share wraps its parts with it: mujoco_step, body_functions, resets, share
    spent = timer.spent
    with ThesisVectorEnv(body, n, 0, horizon=task.horizon, workers=1, info_terms=info_terms,
                         name=task.name, timer=timer) as env:
        env.reset()
        k = 0
        for _ in range(8):  # warm-up
            env.step(pool[k])
            k += 1
        for _ in range(rounds):
            spent.clear()
            steps, total, _, k = _step_random(env, pool, k, seconds / rounds)
            us = {key: v / steps * 1e6 for key, v in spent.items()}
            inner = us["mujoco_step"] + us["body_functions"] + us["resets"]
            per_round["mujoco_step"].append(us["mujoco_step"])
            per_round["body_functions"].append(us["body_functions"])
            per_round["resets"].append(us["resets"])
            per_round["share_rest"].append(us["share"] - inner)
            per_round["api"].append(total / steps * 1e6 - us["share"])
            per_round["total"].append(total / steps * 1e6)
            box = _Box()
            _limit_worker(body, episodes, seconds / rounds, box)
            per_round["limit"].append(box.item[1] / box.item[0] * 1e6)
    out = {k: round(float(np.median(v)), 2) for k, v in per_round.items()}
    ratios = np.array(per_round["limit"]) / np.array(per_round["total"])
    out["bound_ratio"] = round(float(np.median(ratios)), 3)
    out["bound_ratio_per_round"] = [round(float(r), 3) for r in ratios]
    return out


def _halves_worker(task_name: str, n: int, seconds: float, queue: Any) -> None:
    """A one-process vector env of ``n`` envs stepping random actions for ``seconds``: put (steps, s)."""
    import numpy as np

    from tasks.registry import get_task
    from tasks.vector import ThesisVectorEnv

    task = get_task(task_name)
    pool = np.random.default_rng(3).uniform(-1.0, 1.0, size=(1024, n, task.act_dim))
    with ThesisVectorEnv(task.body(), n, 0, horizon=task.horizon, workers=1, name=task.name) as env:
        env.reset()
        for k in range(8):  # warm-up
            env.step(pool[k])
        steps, elapsed, _, _ = _step_random(env, pool, 0, seconds)
        queue.put((steps, elapsed))


def vec_without_barrier(task: Any, body: Any, n: int, workers: int, episodes: list[tuple[int, Any]],
                        seconds: float, rounds: int) -> dict[str, Any]:
    """``workers`` processes at once, each with its own one-process vector env of ``n / workers`` envs
    (its own API calls, nothing shared, no waiting for one another), alternating ``rounds`` times with
    the limit on as many processes: the rate of the per-step code with every core busy and no barrier."""
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    k = max(1, n // workers)
    rates, limits = [], []
    for _ in range(rounds):
        queue = ctx.Queue()
        procs = [ctx.Process(target=_halves_worker, args=(task.name, k, seconds / rounds, queue))
                 for _ in range(workers)]
        for p in procs:
            p.start()
        rates.append(sum(s / dt for s, dt in (queue.get() for _ in procs)))
        for p in procs:
            p.join()
        l_steps, l_s, _ = measure_limit(body, episodes, seconds / rounds, workers)
        limits.append(l_steps / l_s)
    per_round = [round(r / lim, 3) for r, lim in zip(rates, limits)]
    return {"envs_per_process": k, "steps_per_s": round(sum(rates) / rounds, 1),
            "limit_steps_per_s": round(sum(limits) / rounds, 1), "ratio": round(sum(rates) / sum(limits), 3),
            "ratio_per_round": per_round}


def run_vec_perf(args: Any) -> dict:
    import os

    import numpy as np

    from tasks.vector import SPIN_S, ThesisVectorEnv

    task, body, workers, rounds = _thesis_setup(args, "vec")
    if args.envs < 1:
        raise SystemExit(f"locobench perf vec: --envs {args.envs} must be >= 1")
    spin = SPIN_S if args.spin_s is None else float(args.spin_s)
    load = os.getloadavg()[0]
    # 256 recorded episodes for the limit (64 before: less sampling spread in its episode lengths)
    episodes = random_episodes(task, 256)
    # 1024 steps of actions per env, cycled (drawn before the timed loop): a 64-step cycle replayed nearly
    # the same actions in consecutive episodes, which ran longer than the single env's (thesis/walker2d:
    # mean 63.5 steps vs the limit's 59.8; with 1024, 61.8)
    pool = np.random.default_rng(1).uniform(-1.0, 1.0, size=(1024, args.envs, task.act_dim))
    steps = env_steps = ended = 0
    elapsed = cpu = lim_steps = lim_s = lim_cpu = 0.0
    per_round = []
    with ThesisVectorEnv(body, args.envs, 0, horizon=task.horizon, workers=workers, spin_s=spin,
                         info_terms=not args.no_info_terms, name=task.name) as env:
        env.reset()
        for k in range(8):  # warm-up
            env.step(pool[k])
        pids = [p.pid for p in env._procs]
        for _ in range(rounds):
            c0, p0 = time.process_time(), [_proc_cpu_s(p) for p in pids]
            r_steps, r_s, r_ended, _ = _step_random(env, pool, 0, args.seconds / rounds)
            ended += r_ended
            cpu += time.process_time() - c0 + sum(_proc_cpu_s(p) - c for p, c in zip(pids, p0))
            steps, elapsed = steps + r_steps, elapsed + r_s
            l_steps, l_s, l_cpu = measure_limit(body, episodes, args.seconds / rounds, workers)
            lim_steps, lim_s, lim_cpu = lim_steps + l_steps, lim_s + l_s, lim_cpu + l_cpu
            per_round.append(round((r_steps / r_s) / (l_steps / l_s), 3))
        env_steps = steps
    rate, limit = steps / elapsed, lim_steps / lim_s
    return {"task": task.name, "envs": args.envs, "workers": workers, "info_terms": not args.no_info_terms,
            "spin_s": spin, "rounds": rounds, "env_steps": env_steps, "episodes_ended": ended,
            "mean_episode_length": round(env_steps / max(ended, 1), 1),
            "limit_mean_episode_length": round(float(np.mean([len(c) for _, c in episodes])), 1),
            "load_average_before": round(load, 2),
            "steps_per_s": round(rate, 1), "limit_steps_per_s": round(limit, 1), "ratio": round(rate / limit, 3),
            "ratio_per_round": per_round,
            "steps_per_cpu_s": round(steps / cpu, 1) if cpu > 0 else None,
            "limit_steps_per_cpu_s": round(lim_steps / lim_cpu, 1),
            "cpu_ratio": round((steps / cpu) / (lim_steps / lim_cpu), 3) if cpu > 0 else None,
            **({"us_per_step_one_process": vec_breakdown(task, task.body(), args.envs, episodes, args.seconds, rounds,
                                                         not args.no_info_terms),
                "without_barrier": vec_without_barrier(task, body, args.envs, workers, episodes, args.seconds,
                                                       rounds)} if args.breakdown else {})}


def main(args: Any) -> int:
    if args.which == "rates":
        from bench.perf import rates
        return rates.main(args)
    if args.which == "cluster":
        from bench.perf import cluster_perf
        return cluster_perf.main(args)
    if args.which == "layout":
        from bench.perf import layout
        return layout.main(args)
    if args.which == "ppo":
        from bench.perf import perf_ppo
        perf_ppo.run(args)
        return 0
    if args.which == "vec":
        out = run_vec_perf(args)
        if args.json:
            print(json.dumps(out))
        else:
            print(f"thesis vector env on {out['task']} ({out['envs']} envs, {out['workers']} workers, random actions, "
                  f"mean episode {out['mean_episode_length']} steps)")
            print(f"  vector env: {out['steps_per_s']:,.0f} steps/s")
            print(f"  raw MuJoCo mj_step limit, same body's random-action episodes: {out['limit_steps_per_s']:,.0f} steps/s")
            print(f"  ratio: {out['ratio']:.2f}, per round {out['ratio_per_round']}   (per CPU-second: "
                  f"{out['steps_per_cpu_s']} vs {out['limit_steps_per_cpu_s']:,.0f}, ratio {out['cpu_ratio']})")
            if "us_per_step_one_process" in out:
                b = out["us_per_step_one_process"]
                print("  one process, us per env step: " + ", ".join(
                    f"{k} {b[k]}" for k in ("mujoco_step", "body_functions", "resets", "share_rest", "api", "total")))
                print(f"  one-process limit {b['limit']} us per step: bound_ratio {b['bound_ratio']} (the ratio with "
                      f"no waiting at all), per round {b['bound_ratio_per_round']}")
                nb = out["without_barrier"]
                print(f"  {out['workers']} processes with their own one-process vector env of {nb['envs_per_process']} "
                      f"envs (no barrier): {nb['steps_per_s']:,.0f} vs limit {nb['limit_steps_per_s']:,.0f} steps/s, "
                      f"ratio {nb['ratio']}, per round {nb['ratio_per_round']}")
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
