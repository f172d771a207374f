"""locobench tasks: the thesis bodies as Gymnasium ids and a dm_control suite.

Importing the package registers the Gymnasium ids with lazy string entry
points (a body module is imported only when its env is made):
``locobench/DoublePendulum-v0``, ``locobench/Walker2d-v0``,
``locobench/Quadruped-v0``, ``locobench/Humanoid-v0``. Episodes are truncated
by :class:`tasks.gym_env.BodyEnv` itself at the body's horizon. ``MUJOCO_GL``
defaults to ``egl`` (set it before importing to choose another backend).
"""
from __future__ import annotations

import os

# Offscreen rendering needs a headless GL backend chosen before mujoco is first
# imported; EGL unless the user already picked one (e.g. osmesa or glfw).
os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium

#: Gymnasium id -> Body class path ("module:Class").
GYM_IDS: dict[str, str] = {
    "locobench/DoublePendulum-v0": "tasks.double_pendulum:DoublePendulum",
    "locobench/Walker2d-v0": "tasks.walker2d:Walker2d",
    "locobench/Quadruped-v0": "tasks.quadruped:Quadruped",
    "locobench/Humanoid-v0": "tasks.humanoid:Humanoid",
}


def _register() -> None:
    for env_id, body in GYM_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="tasks.gym_env:BodyEnv", kwargs={"body": body})


_register()

__all__ = ["GYM_IDS"]
