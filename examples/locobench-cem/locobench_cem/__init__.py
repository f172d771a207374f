"""The cross-entropy method (CEM) as a locobench plugin: a worked example of the method contract.

    train(task, budget, seed, config, log) -> TrainedPolicy

Every env comes from ``budget.make_env`` (metered: each step counts against the
budget), the harness evaluates through ``log.maybe_evaluate``, and the result
is an :class:`algorithms.policies.NetworkPolicy` (saved as plain arrays).
"""
from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from algorithms.base import Method, TrainingDiverged
from algorithms.config import Float, Int, MethodConfig
from algorithms.policies import NetworkPolicy, PolicySpec

__version__ = "0.1.0"


class CEMConfig(MethodConfig):
    """The config keys an experiment's ``config:`` may set (and only these): type, default, bounds, doc.

    locobench validates every experiment against this model before any compute, and
    ``locobench methods --config cem`` prints it.
    """

    method_name = "cem"

    policy: Literal["ffnn", "rnn"] = Field("ffnn", description="policy network: 'ffnn' or 'rnn' (an Elman layer "
                                           "of rnn_units tanh units)")
    rnn_units: Int = Field(16, ge=1, description="Elman recurrent units for policy 'rnn'")
    hidden: list[Int] = Field([32, 16], description="hidden sizes, used only when the task has no appendix B "
                              "layer sizes")
    population: Int = Field(16, ge=2, description="candidate parameter vectors per generation")
    elite_frac: Float = Field(0.25, gt=0, le=1, description="fraction of the population the next distribution "
                              "is fit to")
    init_std: Float = Field(0.5, gt=0, description="initial per-parameter standard deviation")
    extra_std: Float = Field(0.02, ge=0, description="added to the elite std each generation (keeps exploring)")


def default_config(task) -> dict:
    """The defaults (from :class:`CEMConfig`)."""
    return CEMConfig.defaults_for(task)


def _episode(env, policy: NetworkPolicy, seed: int, budget) -> float:
    """One training episode's return; it stops at the budget (readers do not score a run past it)."""
    obs, _ = env.reset(seed=seed)
    state = policy.initial_state()
    total, done = 0.0, False
    while not done and not budget.spent():
        action, state = policy.act(obs, state)
        obs, r, term, trunc, _ = env.step(action)
        total += float(r)
        done = term or trunc
    return total


def train(task, budget, seed: int, config: dict, log) -> NetworkPolicy:
    """CEM: sample around a Gaussian, keep the elite, refit mean and std, repeat until the budget is spent."""
    rng = np.random.default_rng(seed)
    layers = tuple(task.layers) if task.layers else (task.obs_dim, *config["hidden"], task.act_dim)
    spec = PolicySpec.make(layers, config["policy"], config["rnn_units"])
    mean = spec.xavier(rng)
    std = np.full(spec.n_params, float(config["init_std"]))
    n_pop = int(config["population"])
    n_elite = max(1, int(round(config["elite_frac"] * n_pop)))
    env = budget.make_env(seed)
    log.maybe_evaluate(NetworkPolicy(spec, mean), generation=0)
    generation = 0
    while not budget.spent():
        pop = mean + std * rng.standard_normal((n_pop, spec.n_params))
        fitness = np.empty(n_pop)
        for i, flat in enumerate(pop):
            # training episodes use seeds below the evaluation range (EVAL_SEED_BASE = 1e9)
            fitness[i] = _episode(env, NetworkPolicy(spec, flat), int(rng.integers(0, 999_999_999)), budget)
            if budget.spent():
                fitness[i + 1:] = -np.inf
                break
        if not np.isfinite(fitness).any():
            raise TrainingDiverged(f"CEM generation {generation}: no finite fitness")
        elite = pop[np.argsort(fitness)[-n_elite:]]
        mean = elite.mean(axis=0)
        std = elite.std(axis=0) + float(config["extra_std"])
        generation += 1
        finite = fitness[np.isfinite(fitness)]
        log.scalars(generation=generation, best=finite.max(), mean_fitness=finite.mean(), std_mean=std.mean())
        log.maybe_evaluate(NetworkPolicy(spec, mean), generation=generation)
    env.close()
    return NetworkPolicy(spec, mean, meta={"generations": generation})


METHOD = Method(name="cem", train=train, config_model=CEMConfig,
                description="cross-entropy method on the policy's flat parameters (example plugin)",
                version=__version__)
