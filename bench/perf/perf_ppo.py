"""``locobench perf ppo``: throughput of this PPO against Stable-Baselines3's PPO, same hyper-parameters.

Both train on the same metered vec env (same task, ``n_envs``, subprocess
setting) for the same number of steps with the same network (tanh MLP
``--hidden``), rollout length (``--n-steps`` per env; ours: ``max_steps_per_batch
= n_steps * n_envs`` and no episode limit), minibatch, epochs and learning rate.
Evaluation is excluded (a no-op evaluator). Returns ``sb3_steps_per_s``,
``steps_per_s`` and ``ratio`` (ours / SB3).

Options (argparse, added by bench/perf/perf.py): ``--task`` (gym/Walker2d-v5),
``--steps`` (40960), ``--n-envs`` (2), ``--n-steps`` (1024), ``--minibatch`` (64),
``--epochs`` (1), ``--hidden`` ("64,64"), ``--subprocess`` (auto|yes|no),
``--seed`` (0), ``--json``.
"""
from __future__ import annotations

import json
import os
import time
from typing import Any

import numpy as np

DEFAULTS = {"task": "gym/Walker2d-v5", "steps": 40960, "n_envs": 2, "n_steps": 1024, "minibatch": 64,
            "epochs": 1, "hidden": "64,64", "subprocess": "auto", "seed": 0, "json": False}


def add_arguments(parser: Any) -> None:
    """The options of ``locobench perf ppo`` (for bench/perf/perf.py to call on its sub-parser)."""
    parser.add_argument("--task", default=DEFAULTS["task"], help="task name (tasks.registry)")
    parser.add_argument("--steps", type=int, default=DEFAULTS["steps"], help="env steps per trainer")
    parser.add_argument("--n-envs", dest="n_envs", type=int, default=DEFAULTS["n_envs"], help="parallel envs")
    parser.add_argument("--n-steps", dest="n_steps", type=int, default=DEFAULTS["n_steps"],
                        help="rollout steps per env per update")
    parser.add_argument("--minibatch", type=int, default=DEFAULTS["minibatch"], help="minibatch size")
    parser.add_argument("--epochs", type=int, default=DEFAULTS["epochs"], help="epochs per rollout")
    parser.add_argument("--hidden", default=DEFAULTS["hidden"], help="hidden layer sizes, comma-separated")
    parser.add_argument("--subprocess", choices=["auto", "yes", "no"], default=DEFAULTS["subprocess"],
                        help="subprocess envs (auto: when n_envs > 1 and > 1 core)")
    parser.add_argument("--seed", type=int, default=DEFAULTS["seed"], help="seed")
    parser.add_argument("--json", action="store_true", help="print only the JSON object")


def _opt(args: Any, name: str) -> Any:
    return getattr(args, name, None) if getattr(args, name, None) is not None else DEFAULTS[name]


def run(args: Any) -> dict:
    """Train SB3 PPO and this PPO with the same settings; return (and print) the throughput JSON."""
    from algorithms import ppo as our_ppo
    from algorithms import sb3
    from algorithms.base import Budget, EvalResult, RunLog
    from tasks.registry import get_task

    task = get_task(_opt(args, "task"))
    steps, n_envs, n_steps = int(_opt(args, "steps")), int(_opt(args, "n_envs")), int(_opt(args, "n_steps"))
    mb, epochs, seed = int(_opt(args, "minibatch")), int(_opt(args, "epochs")), int(_opt(args, "seed"))
    hidden = [int(h) for h in str(_opt(args, "hidden")).split(",") if h]
    sub = {"auto": None, "yes": True, "no": False}[_opt(args, "subprocess")]
    import torch
    import stable_baselines3  # noqa: F401  (imports are not timed: warm them up for both)
    torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))])
    noop = lambda pol: EvalResult(np.zeros(1), np.zeros(1))   # evaluation is not timed

    def timed(fn) -> tuple[float, int]:
        b = Budget(env_steps=steps, eval_every=10 * steps).bind(lambda s: task.make_env(s))
        t0 = time.perf_counter()
        fn(b, RunLog(b, evaluator=noop))
        return time.perf_counter() - t0, b.meter.count

    sb3_cfg = {"net_arch": hidden, "n_envs": n_envs, "subprocess_envs": sub, "normalize": False,
               "n_steps": n_steps, "batch_size": mb, "n_epochs": epochs, "learning_rate": 3e-4,
               "gamma": 0.995, "max_grad_norm": 1e9}
    ours_cfg = {"layers": [task.obs_dim, *hidden, task.act_dim], "n_envs": n_envs, "subprocess_envs": sub,
                "max_steps_per_batch": n_steps * n_envs, "traj_per_batch": 1 << 30, "minibatch": mb,
                "epochs": epochs, "lr": 3e-4, "gamma": 0.995}
    sb3_t, sb3_n = timed(lambda b, log: sb3.SB3_PPO.train(task, b, seed, sb3.SB3_PPO.resolve_config(task, sb3_cfg), log))
    our_t, our_n = timed(lambda b, log: our_ppo.train(task, b, seed, ours_cfg, log))
    out = {"task": task.name, "steps": steps, "n_envs": n_envs, "n_steps": n_steps, "minibatch": mb,
           "epochs": epochs, "hidden": hidden, "subprocess": sub, "cpu_count": os.cpu_count(),
           "sb3_env_steps": sb3_n, "env_steps": our_n, "sb3_wall_s": round(sb3_t, 3), "wall_s": round(our_t, 3),
           "sb3_steps_per_s": round(sb3_n / sb3_t, 1), "steps_per_s": round(our_n / our_t, 1),
           "ratio": round((our_n / our_t) / (sb3_n / sb3_t), 3)}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    import argparse
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_arguments(p)
    run(p.parse_args())
