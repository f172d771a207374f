"""Metered environments: every step a method takes is counted by the harness, and none passes the budget.

The meter (:class:`algorithms.base.StepMeter`) carries the run's env-step limit. A metered env

* refuses a step the budget cannot pay: :class:`algorithms.base.BudgetError`, naming the budget;
* ends every running episode at the step where the budget runs out: ``truncated=True`` (SB3 ``VecEnv``:
  ``done`` with ``TimeLimit.truncated`` and ``terminal_observation``), ``info["budget_exhausted"] =
  True``, and ``info["budget_truncated"] = True`` where the budget alone ended the episode (the env
  itself neither terminated nor truncated it). The observation is not reset (there is no next episode).

So a loop written from the contract (``while not budget.spent(): ... until terminated or truncated``)
stops exactly at the budget. A method that plans its own cut at the budget (PPO's batches, SB3's
``total_timesteps``) reads a ``budget_truncated`` end as that cut (:func:`own_ends`,
:func:`strip_budget_ends`), so its numbers are those of its own plan.
"""
from __future__ import annotations

import os
from typing import Any, Callable

import gymnasium as gym
import numpy as np

from algorithms.base import BUDGET_EXHAUSTED, BUDGET_TRUNCATED, StepMeter


class MeteredEnv(gym.Wrapper):
    """Counts each ``step`` on the run's :class:`StepMeter`; ends the episode when the budget runs out."""

    def __init__(self, env: gym.Env, meter: StepMeter) -> None:
        super().__init__(env)
        self.meter = meter

    def step(self, action):
        self.meter.refuse(1, "a step of this env")   # BudgetError if the budget is spent (nothing is stepped)
        self.meter.add(1)
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.meter.exhausted:
            info = dict(info)
            info[BUDGET_EXHAUSTED] = True
            if not (terminated or truncated):
                truncated = True
                info[BUDGET_TRUNCATED] = True
        return obs, reward, terminated, truncated, info


def own_ends(dones: np.ndarray, infos: list[dict]) -> np.ndarray:
    """SB3 ``dones`` without the episodes the budget alone ended (a method's own cut at the budget)."""
    cut = [bool(i.get(BUDGET_TRUNCATED, False)) for i in infos]
    if not any(cut):
        return dones
    return np.asarray(dones, dtype=bool) & ~np.asarray(cut)


def strip_budget_ends(dones: np.ndarray, infos: list[dict]) -> tuple[np.ndarray, list[dict]]:
    """SB3 step results as the env gave them before the meter ended episodes at the budget: a
    ``budget_truncated`` env is not done, has no ``terminal_observation`` and ``TimeLimit.truncated``
    is False (its observation was not reset, so it is the one the env gave)."""
    kept = own_ends(dones, infos)
    if kept is dones:
        return dones, infos
    out = []
    for info in infos:
        if info.get(BUDGET_TRUNCATED):
            info = {k: v for k, v in info.items() if k != "terminal_observation"}
            info["TimeLimit.truncated"] = False
        out.append(info)
    return kept, out


def _env_thunk(factory: Callable[[int], gym.Env], seed: int) -> Callable[[], gym.Env]:
    def thunk() -> gym.Env:
        env = factory(seed)
        env.reset(seed=seed)
        env.action_space.seed(seed)
        return env
    return thunk


def make_metered_vec_env(factory: Callable[[int], gym.Env], n_envs: int, seed: int,
                         meter: StepMeter, subprocess: bool | None = None):
    """An SB3 VecEnv of ``n_envs`` envs seeded ``seed + i``; each step counts ``n_envs``.

    The meter lives in this process, so counting stays exact with subprocess envs. A step of all
    ``n_envs`` envs that the budget cannot pay raises ``BudgetError``; the step after which it cannot
    pay another ends every episode (module doc) and closes the meter (``Budget.spent()`` is then true).
    """
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnvWrapper

    class VecMeter(VecEnvWrapper):
        def __init__(self, venv):
            super().__init__(venv)
            self.meter = meter

        def reset(self):
            return self.venv.reset()

        def step_async(self, actions: np.ndarray) -> None:
            self.meter.refuse(self.num_envs, f"a step of all {self.num_envs} envs")   # BudgetError
            self.meter.add(self.num_envs)
            self.venv.step_async(actions)

        def step_wait(self):
            obs, rewards, dones, infos = self.venv.step_wait()
            left = self.meter.left
            if left is not None and left < self.num_envs:   # the budget cannot pay another step of all envs
                self.meter.close()
                dones = np.array(dones, dtype=bool)
                infos = [dict(i) for i in infos]
                for k, info in enumerate(infos):
                    info[BUDGET_EXHAUSTED] = True
                    if not dones[k]:
                        dones[k] = True
                        info[BUDGET_TRUNCATED] = True
                        info["TimeLimit.truncated"] = True
                        info["terminal_observation"] = ({key: np.array(v[k]) for key, v in obs.items()}
                                                        if isinstance(obs, dict) else np.array(obs[k]))
            return obs, rewards, dones, infos

    if n_envs < 1:
        raise ValueError(f"n_envs={n_envs} must be >= 1")
    if subprocess is None:
        subprocess = n_envs > 1 and (os.cpu_count() or 1) > 1
    thunks = [_env_thunk(factory, seed + i) for i in range(n_envs)]
    venv: Any = SubprocVecEnv(thunks, start_method="fork") if subprocess else DummyVecEnv(thunks)
    venv.seed(seed)
    return VecMeter(venv)
