"""Offscreen RGB rendering of any task, with a camera that tracks the body.

Uses ``mujoco.Renderer``; ``import tasks`` defaults ``MUJOCO_GL`` to ``egl``
(``osmesa`` also works headless), which must happen before mujoco is imported.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np


def tracking_camera(model: mujoco.MjModel, body_id: int = 1) -> mujoco.MjvCamera:
    """A free camera that follows ``body_id`` (default: the first body), seen from the side."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    cam.trackbodyid = min(body_id, model.nbody - 1)
    cam.distance = 2.5 * float(model.stat.extent)
    cam.azimuth = 90.0
    cam.elevation = -15.0
    return cam


class Renderer:
    """Renders ``MjData`` of one model to ``(height, width, 3)`` uint8 arrays.

    ``camera`` names an MJCF camera; if the model has no camera of that name a
    :func:`tracking_camera` on the first body is used.
    """

    def __init__(self, model: mujoco.MjModel, width: int = 480, height: int = 480, camera: str | None = "track"):
        self.model = model
        # The offscreen buffer must be at least the image size.
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), int(width))
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), int(height))
        self._renderer = mujoco.Renderer(model, height=int(height), width=int(width))
        cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) if camera else -1
        self.camera: int | mujoco.MjvCamera = cam_id if cam_id >= 0 else tracking_camera(model)

    def render(self, data: mujoco.MjData) -> np.ndarray:
        self._renderer.update_scene(data, camera=self.camera)
        return self._renderer.render().copy()

    def close(self) -> None:
        self._renderer.close()


def render_frames(task_name_or_env: Any, policy_fn: Callable[[np.ndarray], np.ndarray] | None = None,
                  n_frames: int = 10, every: int = 1, width: int = 320, height: int = 240,
                  seed: int = 0) -> list[np.ndarray]:
    """Roll out ``policy_fn`` (default: seeded uniform random actions) and grab frames.

    ``task_name_or_env`` is a harness task name (``thesis/...``, ``gym/...``,
    ``dmc/...``) or a Gymnasium env made with ``render_mode="rgb_array"``. One
    frame is taken at reset and then every ``every`` steps, ``n_frames`` in all;
    the episode restarts when it ends.
    """
    if n_frames < 1 or every < 1:
        raise ValueError(f"n_frames={n_frames!r} and every={every!r} must be >= 1")
    own = isinstance(task_name_or_env, str)
    if own:
        from tasks.registry import get_task
        env = get_task(task_name_or_env).make_env(render_mode="rgb_array", width=width, height=height)
    else:
        env = task_name_or_env
    try:
        env.action_space.seed(seed)
        obs, _ = env.reset(seed=seed)
        frames = [np.asarray(env.render())]
        while len(frames) < n_frames:
            for _ in range(every):
                action = env.action_space.sample() if policy_fn is None else policy_fn(obs)
                obs, _, terminated, truncated, _ = env.step(action)
                if terminated or truncated:
                    obs, _ = env.reset()
            frames.append(np.asarray(env.render()))
        return frames
    finally:
        if own:
            env.close()
