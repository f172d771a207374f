"""``locobench perf ppo``: throughput of this PPO against Stable-Baselines3's PPO, same hyper-parameters.

Thesis tasks (``--task thesis/walker2d``, the default): this PPO at appendix B's settings (the task's
``traj_per_batch`` whole trajectories per batch, one env each on the batched vector env over all cores;
minibatch, epochs and network from the task's defaults, e.g. walker2d 32 / 64 / 1 / 64x32x32 tanh)
against SB3 PPO with the same network (tanh MLP, separate value net of the same hidden sizes), minibatch,
epochs and rollout size (``n_steps * n_envs`` = the mean batch size this PPO just collected), on
``--sb3-envs`` envs (default: the cores) as ``DummyVecEnv`` and as ``SubprocVecEnv``; both are measured
and the faster one is the baseline. Reported: every rate, ``ratio`` (ours / the faster SB3), env
steps/s, and the share of this PPO's wall time in rollouts (``collect``) and in the learner
(``update``). Evaluation is excluded (a no-op evaluator), so are process start-up and imports.

Reference tasks (``--task gym/Walker2d-v5``): both train on the same metered SB3 vec env (``--n-envs``,
``--subprocess``) with the same network (``--hidden``), rollout length (``--n-steps`` per env; ours:
``max_steps_per_batch = n_steps * n_envs``), minibatch, epochs and learning rate.

Options (argparse, added by bench/perf/perf.py): ``--task`` (thesis/walker2d), ``--steps`` (this PPO's env
steps; thesis 200000, reference 40960), ``--sb3-steps`` (thesis: SB3's env steps per variant, 16384),
``--sb3-envs`` (thesis: cores), ``--workers`` (thesis: vector env processes, default all cores),
``--n-envs`` (2), ``--n-steps`` (1024), ``--minibatch`` (64), ``--epochs`` (1), ``--hidden`` ("64,64"),
``--subprocess`` (auto|yes|no), ``--seed`` (0), ``--learner-only`` (time only ``PPO.update``, below), ``--json``.
"""
from __future__ import annotations

import json
import os
import time
from typing import Any

import numpy as np

DEFAULTS = {"task": "thesis/walker2d", "steps": None, "sb3_steps": 16384, "sb3_envs": None, "workers": None,
            "n_envs": 2, "n_steps": 1024, "minibatch": 64, "epochs": 1, "hidden": "64,64", "subprocess": "auto",
            "seed": 0, "json": False}


def add_arguments(parser: Any) -> None:
    """The options of ``locobench perf ppo`` (for bench/perf/perf.py to call on its sub-parser)."""
    parser.add_argument("--task", default=DEFAULTS["task"], help="task name (tasks.registry)")
    parser.add_argument("--steps", type=int, default=None,
                        help="env steps of this PPO (default: 200000 thesis tasks, 40960 reference tasks)")
    parser.add_argument("--sb3-steps", dest="sb3_steps", type=int, default=DEFAULTS["sb3_steps"],
                        help="thesis tasks: env steps of each SB3 variant")
    parser.add_argument("--sb3-envs", dest="sb3_envs", type=int, default=None,
                        help="thesis tasks: SB3's envs (default: the cores)")
    parser.add_argument("--workers", type=int, default=None, help="thesis tasks: vector env processes (default: all cores)")
    parser.add_argument("--n-envs", dest="n_envs", type=int, default=DEFAULTS["n_envs"], help="reference tasks: parallel envs")
    parser.add_argument("--n-steps", dest="n_steps", type=int, default=DEFAULTS["n_steps"],
                        help="reference tasks: rollout steps per env per update")
    parser.add_argument("--minibatch", type=int, default=DEFAULTS["minibatch"], help="minibatch size")
    parser.add_argument("--epochs", type=int, default=DEFAULTS["epochs"], help="epochs per rollout")
    parser.add_argument("--hidden", default=DEFAULTS["hidden"], help="reference tasks: hidden layer sizes, comma-separated")
    parser.add_argument("--subprocess", choices=["auto", "yes", "no"], default=DEFAULTS["subprocess"],
                        help="reference tasks: subprocess envs (auto: when n_envs > 1 and > 1 core)")
    parser.add_argument("--seed", type=int, default=DEFAULTS["seed"], help="seed")
    parser.add_argument("--learner-only", dest="learner_only", action="store_true",
                        help="time only PPO.update on a random batch of --steps samples (default 65536)")
    parser.add_argument("--json", action="store_true", help="print only the JSON object")


def _opt(args: Any, name: str) -> Any:
    return getattr(args, name, None) if getattr(args, name, None) is not None else DEFAULTS[name]


def _noop_log(budget: Any) -> Any:
    from algorithms.base import EvalResult, RunLog
    return RunLog(budget, evaluator=lambda pol: EvalResult(np.zeros(1), np.zeros(1)))   # evaluation is not timed


def _warm_up() -> None:
    import stable_baselines3  # noqa: F401  (imports are not timed: warm them up for both)
    import torch
    torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))])


def _time_sb3(task: Any, steps: int, seed: int, cfg: dict) -> tuple[float, int]:
    from algorithms import sb3
    from algorithms.base import Budget

    b = Budget(env_steps=steps, eval_every=10 * steps).bind(lambda s: task.make_env(s))
    t0 = time.perf_counter()
    sb3.SB3_PPO.train(task, b, seed, sb3.SB3_PPO.resolve_config(task, cfg), _noop_log(b))
    return time.perf_counter() - t0, b.meter.count


def run_thesis(args: Any) -> dict:
    """This PPO at appendix B settings on the vector env vs SB3 PPO (DummyVecEnv and SubprocVecEnv)."""
    from algorithms import ppo as our_ppo
    from algorithms.base import Budget
    from tasks.registry import get_task
    from tasks.lockstep import StepTimer
    from tasks.vector import available_cores

    task = get_task(_opt(args, "task"))
    seed = int(_opt(args, "seed"))
    steps = int(getattr(args, "steps", None) or 200_000)
    cores = available_cores()
    workers = getattr(args, "workers", None) or cores
    sb3_envs = int(getattr(args, "sb3_envs", None) or cores)
    load = os.getloadavg()[0]
    cfg = our_ppo.resolve_config(task, {"minibatch": int(_opt(args, "minibatch")), "epochs": int(_opt(args, "epochs")),
                                        "workers": int(workers)})
    _warm_up()
    b = Budget(env_steps=steps, eval_every=10 * steps).bind(lambda s: task.make_env(s))
    learner = our_ppo.PPO(task, b, seed, cfg, _noop_log(b))
    timer = StepTimer()
    spent = timer.spent
    spent.update(collect=0.0, update=0.0)
    learner.collect, learner.update = timer.wrap(learner.collect, "collect"), timer.wrap(learner.update, "update")
    t0 = time.perf_counter()
    try:
        learner.learn()
    finally:
        learner.close()
    our_t, our_n = time.perf_counter() - t0, b.meter.count
    batches = [r["batch_steps"] for r in learner.log.scalar_rows]
    mean_batch = float(np.mean(batches))
    n_steps = max(1, int(round(mean_batch / sb3_envs)))
    hidden = list(cfg["layers"][1:-1])
    sb3_cfg = {"net_arch": hidden, "n_envs": sb3_envs, "normalize": False, "n_steps": n_steps,
               "batch_size": int(cfg["minibatch"]), "n_epochs": int(cfg["epochs"]), "learning_rate": float(cfg["lr"]),
               "gamma": float(cfg["gamma"]), "max_grad_norm": 1e9}
    sb3_steps = max(int(_opt(args, "sb3_steps")), n_steps * sb3_envs)
    rates = {}
    for name, sub in (("DummyVecEnv", False), ("SubprocVecEnv", True)):
        t, n = _time_sb3(task, sb3_steps, seed, {**sb3_cfg, "subprocess_envs": sub})
        rates[name] = n / t
    baseline = max(rates, key=rates.get)
    ours = our_n / our_t
    out = {"task": task.name, "cpu_count": os.cpu_count(), "load_average_before": round(load, 2),
           "workers": int(workers), "traj_per_batch": int(cfg["traj_per_batch"]), "minibatch": int(cfg["minibatch"]),
           "epochs": int(cfg["epochs"]), "layers": list(cfg["layers"]), "iterations": learner.iteration,
           "batch_steps_mean": round(mean_batch, 1), "env_steps": our_n, "wall_s": round(our_t, 3),
           "steps_per_s": round(ours, 1), "env_steps_per_s": round(ours, 1),
           "rollout_s": round(spent["collect"], 3), "learner_s": round(spent["update"], 3),
           "rollout_share": round(spent["collect"] / our_t, 3), "learner_share": round(spent["update"] / our_t, 3),
           "learner_samples_per_s": round(our_n / max(spent["update"], 1e-9), 1),
           "rollout_steps_per_s": round(our_n / max(spent["collect"], 1e-9), 1),
           "sb3_envs": sb3_envs, "sb3_n_steps": n_steps, "sb3_env_steps": sb3_steps,
           "sb3_dummy_steps_per_s": round(rates["DummyVecEnv"], 1),
           "sb3_subproc_steps_per_s": round(rates["SubprocVecEnv"], 1),
           "sb3_baseline": baseline, "sb3_steps_per_s": round(rates[baseline], 1),
           "ratio": round(ours / rates[baseline], 3)}
    return out


def run_learner(args: Any) -> dict:
    """``--learner-only``: one :meth:`PPO.update` on a fixed random batch of ``--steps`` samples (default
    65536) at the task's appendix B settings (walker2d: minibatch 64, 64x32x32 tanh, sigma 0.4 as in decay
    mode), one torch thread; samples per second of wall and of CPU time (after one warm-up update)."""
    from algorithms import ppo as our_ppo
    from algorithms.base import Budget, RunLog
    from tasks.registry import get_task

    task = get_task(_opt(args, "task"))
    n = int(getattr(args, "steps", None) or 65536)
    b = Budget(env_steps=10**9).bind(lambda s: task.make_env(s))
    learner = our_ppo.PPO(task, b, int(_opt(args, "seed")), {"minibatch": int(_opt(args, "minibatch")),
                                                              "epochs": int(_opt(args, "epochs"))}, RunLog(b))
    rng = np.random.default_rng(0)
    ends = np.zeros(n, dtype=bool)
    ends[999::1000] = ends[-1] = True
    batch = our_ppo.Batch(rng.standard_normal((n, task.obs_dim)), rng.standard_normal((n, task.act_dim)), None,
                          rng.standard_normal(n), rng.standard_normal(n), ends, [], [], 0.4)
    learner.update(batch)
    t0, c0 = time.perf_counter(), time.process_time()
    learner.update(batch)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"task": task.name, "samples": n, "minibatch": int(learner.cfg["minibatch"]),
            "layers": list(learner.cfg["layers"]), "wall_s": round(wall, 3), "cpu_s": round(cpu, 3),
            "samples_per_s": round(n / wall, 1), "samples_per_cpu_s": round(n / cpu, 1),
            "load_average": round(os.getloadavg()[0], 2)}


def run_reference(args: Any) -> dict:
    """Reference tasks: SB3 PPO and this PPO on the same metered SB3 vec env and settings."""
    from algorithms import ppo as our_ppo
    from algorithms.base import Budget
    from tasks.registry import get_task

    task = get_task(_opt(args, "task"))
    steps = int(getattr(args, "steps", None) or 40960)
    n_envs, n_steps = int(_opt(args, "n_envs")), int(_opt(args, "n_steps"))
    mb, epochs, seed = int(_opt(args, "minibatch")), int(_opt(args, "epochs")), int(_opt(args, "seed"))
    hidden = [int(h) for h in str(_opt(args, "hidden")).split(",") if h]
    sub = {"auto": None, "yes": True, "no": False}[_opt(args, "subprocess")]
    _warm_up()
    sb3_cfg = {"net_arch": hidden, "n_envs": n_envs, "subprocess_envs": sub, "normalize": False,
               "n_steps": n_steps, "batch_size": mb, "n_epochs": epochs, "learning_rate": 3e-4,
               "gamma": 0.995, "max_grad_norm": 1e9}
    ours_cfg = {"layers": [task.obs_dim, *hidden, task.act_dim], "n_envs": n_envs, "subprocess_envs": sub,
                "max_steps_per_batch": n_steps * n_envs, "traj_per_batch": 1 << 30, "minibatch": mb,
                "epochs": epochs, "lr": 3e-4, "gamma": 0.995}
    sb3_t, sb3_n = _time_sb3(task, steps, seed, sb3_cfg)
    b = Budget(env_steps=steps, eval_every=10 * steps).bind(lambda s: task.make_env(s))
    t0 = time.perf_counter()
    our_ppo.train(task, b, seed, ours_cfg, _noop_log(b))
    our_t, our_n = time.perf_counter() - t0, b.meter.count
    return {"task": task.name, "steps": steps, "n_envs": n_envs, "n_steps": n_steps, "minibatch": mb,
            "epochs": epochs, "hidden": hidden, "subprocess": sub, "cpu_count": os.cpu_count(),
            "sb3_env_steps": sb3_n, "env_steps": our_n, "sb3_wall_s": round(sb3_t, 3), "wall_s": round(our_t, 3),
            "sb3_steps_per_s": round(sb3_n / sb3_t, 1), "steps_per_s": round(our_n / our_t, 1),
            "ratio": round((our_n / our_t) / (sb3_n / sb3_t), 3)}


def run(args: Any) -> dict:
    """Thesis tasks: :func:`run_thesis`; others: :func:`run_reference`. Prints the JSON (``--json``: only it).
    With one torch thread, as a run has it (:func:`algorithms.torch_private.torch_scope`)."""
    from algorithms.torch_private import torch_scope

    with torch_scope(threads=1):
        return _run(args)


def _run(args: Any) -> dict:
    from tasks.registry import get_task

    task = get_task(_opt(args, "task"))
    if getattr(args, "learner_only", False):
        out = run_learner(args)
        print(json.dumps(out))
        return out
    out = run_thesis(args) if task.kind == "thesis" else run_reference(args)
    if getattr(args, "json", False) or task.kind != "thesis":
        print(json.dumps(out))
    else:
        print(f"PPO on {out['task']} ({out['traj_per_batch']} trajectories per batch, mean {out['batch_steps_mean']} "
              f"steps; minibatch {out['minibatch']}, {out['epochs']} epoch, layers {out['layers']}; "
              f"{out['workers']} workers)")
        print(f"  this PPO: {out['steps_per_s']:,.0f} env steps/s (rollouts {out['rollout_share']:.0%}, "
              f"learner {out['learner_share']:.0%}: {out['learner_samples_per_s']:,.0f} samples/s)")
        print(f"  SB3 PPO, {out['sb3_envs']} envs x {out['sb3_n_steps']} steps: DummyVecEnv "
              f"{out['sb3_dummy_steps_per_s']:,.0f}, SubprocVecEnv {out['sb3_subproc_steps_per_s']:,.0f} steps/s")
        print(f"  ratio (vs {out['sb3_baseline']}): {out['ratio']:.1f}")
    return out


if __name__ == "__main__":
    import argparse
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_arguments(p)
    run(p.parse_args())
