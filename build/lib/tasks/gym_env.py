"""A Gymnasium ``Env`` generic over a :class:`tasks.base.Body`."""
from __future__ import annotations

import importlib
from typing import Any, ClassVar

import gymnasium
import mujoco
import numpy as np
from gymnasium import spaces

from tasks.base import Body, physics_step, reset_episode


def resolve_body_class(body: str | type[Body]) -> type[Body]:
    """``"module:Class"`` (imported lazily) or a Body subclass -> the class."""
    if isinstance(body, str):
        module, _, name = body.partition(":")
        return getattr(importlib.import_module(module), name)
    if isinstance(body, type) and issubclass(body, Body):
        return body
    raise TypeError(f"body must be a 'module:Class' string or a Body subclass, got {body!r}")


class BodyEnv(gymnasium.Env):
    """Gymnasium view of a thesis body: flat float64 obs, float32 actions in [-1, 1].

    ``BodyEnv(body, render_mode=None, render_width=480, render_height=480, **body_kwargs)``;
    ``body`` is a Body subclass or a lazy ``"module:Class"`` string, ``body_kwargs``
    go to its constructor. One step = ``ctrl_from_action`` (motor noise from
    ``self.np_random``), :func:`tasks.base.physics_step`, then observation, reward
    and termination from ``data.sensordata``. Episodes are truncated by the env's
    own step counter at ``body.horizon``. ``info`` holds every reward term as
    ``reward_<name>``; they sum to the reward.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, body: str | type[Body], render_mode: str | None = None,
                 render_width: int = 480, render_height: int = 480, **body_kwargs: Any):
        self.body: Body = resolve_body_class(body)(**body_kwargs)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r} is not supported; allowed: "
                             f"{self.metadata['render_modes'] + [None]}")
        self.render_mode = render_mode
        self.render_width, self.render_height = int(render_width), int(render_height)
        self.model = self.body.make_model()
        self.data = mujoco.MjData(self.model)
        self.horizon = int(self.body.horizon)
        self.dt = float(self.body.dt)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.dt)}
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(self.body.obs_dim,), dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.body.act_dim,), dtype=np.float32)
        self._steps = 0
        self._renderer = None
        # A valid state before the first reset (reset() is still required).
        mujoco.mj_forward(self.model, self.data)

    # --- core API -----------------------------------------------------------------
    def _obs(self) -> np.ndarray:
        return np.asarray(self.body.observation(self.data.sensordata), dtype=np.float64)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        reset_episode(self.body, self.model, self.data, self.np_random)
        self._steps = 0
        return self._obs(), {}

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(self.body.act_dim), -1.0, 1.0)
        ctrl = self.body.ctrl_from_action(a, self.np_random)
        physics_step(self.model, self.data, ctrl)
        self._steps += 1
        sd = self.data.sensordata
        terms = self.body.reward_terms(sd, a)
        reward = float(sum(terms.values()))
        terminated = bool(self.body.terminated(sd))
        truncated = self._steps >= self.horizon
        info = self.body.info(terms)
        return self._obs(), reward, terminated, truncated, info

    # --- rendering ------------------------------------------------------------------
    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            from tasks.render import Renderer
            self._renderer = Renderer(self.model, width=self.render_width, height=self.render_height,
                                      camera=self.body.camera)
        return self._renderer.render(self.data)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
