"""A small resumable method for the checkpoint tests: a (1+1) hill climber on a linear policy.

Each generation perturbs the weights with the run's generator, scores the candidate on one metered
training episode and keeps it if it is better; it offers its whole state at every generation
boundary. With ``LOCOBENCH_TEST_MARK`` set, it appends a line there after each checkpoint save, so a
test knows when to kill the run.
"""
from __future__ import annotations

import os

import numpy as np

from algorithms.base import Method
from algorithms.policies import NetworkPolicy, PolicySpec


def _episode(env, spec: PolicySpec, w: np.ndarray, seed: int) -> float:
    pol = NetworkPolicy(spec, w)
    obs, _ = env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        a, _ = pol.act(obs, None)
        obs, r, term, trunc, _ = env.step(a)
        total += float(r)
        done = term or trunc
    return total


def train(task, budget, seed, config, log):
    spec = PolicySpec.make([int(task.obs_dim), int(task.act_dim)], "ffnn", 0)
    state = log.checkpoint.restore()
    if state is None:
        rng = np.random.default_rng(seed)
        state = {"rng": rng, "w": spec.xavier(rng), "best": -np.inf, "generation": 0}
    env = budget.make_env(seed)
    mark = os.environ.get("LOCOBENCH_TEST_MARK")
    while not budget.spent():
        rng, gen = state["rng"], state["generation"]
        cand = state["w"] + float(config["step"]) * rng.standard_normal(state["w"].shape)
        score = _episode(env, spec, cand, int(rng.integers(1 << 30)))
        if score > state["best"]:
            state["w"], state["best"] = cand, score
        state["generation"] = gen + 1
        log.scalars(generation=gen, best=state["best"])
        log.maybe_evaluate(NetworkPolicy(spec, state["w"]))
        if log.checkpoint.offer(lambda: state) and mark:
            with open(mark, "a") as f:
                f.write(f"{budget.meter.count}\n")
    env.close()
    return NetworkPolicy(spec, state["w"])


METHOD = Method(name="resumable", train=train, default_config=lambda task: {"step": 0.3}, checkpoints=True,
                description="test: a resumable (1+1) hill climber")
