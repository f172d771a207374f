"""Metered environments: every step a method takes is counted by the harness."""
from __future__ import annotations

import os
from typing import Any, Callable

import gymnasium as gym
import numpy as np

from algorithms.base import StepMeter


class MeteredEnv(gym.Wrapper):
    """Counts each ``step`` on the run's :class:`StepMeter`."""

    def __init__(self, env: gym.Env, meter: StepMeter) -> None:
        super().__init__(env)
        self.meter = meter

    def step(self, action):
        self.meter.add(1)
        return self.env.step(action)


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

    The meter lives in this process, so counting stays exact with subprocess envs.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnvWrapper

    class VecMeter(VecEnvWrapper):
        def __init__(self, venv):
            super().__init__(venv)
            self.meter = meter

        def reset(self):
            return self.venv.reset()

        def step_async(self, actions: np.ndarray) -> None:
            self.meter.add(self.num_envs)
            self.venv.step_async(actions)

        def step_wait(self):
            return self.venv.step_wait()

    if n_envs < 1:
        raise ValueError(f"n_envs={n_envs} must be >= 1")
    if subprocess is None:
        subprocess = n_envs > 1 and (os.cpu_count() or 1) > 1
    thunks = [_env_thunk(factory, seed + i) for i in range(n_envs)]
    venv: Any = SubprocVecEnv(thunks, start_method="fork") if subprocess else DummyVecEnv(thunks)
    venv.seed(seed)
    return VecMeter(venv)
