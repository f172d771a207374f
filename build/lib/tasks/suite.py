"""The thesis bodies as a dm_control suite: ``load(domain, task)``.

Each suite task is a :class:`BodyTask` (a dm_control ``base.Task``) around the
same :class:`tasks.base.Body` the Gymnasium env uses, and it makes the same
calls on ``MjData`` in the same order with the same generator, so for a seed
and an action sequence both give bit-identical observations and rewards:

* ``random`` (an int seed, ``None`` or a ``numpy.random.Generator``) becomes the
  task's generator via :func:`tasks.base.make_rng` -- Gymnasium's construction;
  reset noise is drawn in ``initialize_episode``, motor noise in ``before_step``.
* reset = ``mj_resetData`` + actuation-free ``mj_forward`` (``reset_context``),
  ``Body.reset``, actuation-free ``mj_forward`` (``after_reset``) -- exactly
  :func:`tasks.base.reset_episode`.
* a step = ``set_control`` + ``mj_step2`` + ``mj_step1`` (``legacy_step=True``,
  one sub-step) -- exactly :func:`tasks.base.physics_step`.
"""
from __future__ import annotations

import collections
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs

from tasks.base import Body, TaskArgumentError, make_rng
from tasks.gym_env import resolve_body_class


class BodyTask(base.Task):
    """A dm_control Task defined entirely by a :class:`Body`."""

    def __init__(self, body: Body, random: int | np.random.Generator | None = None):
        self.body = body
        self._rng = random if isinstance(random, np.random.Generator) else make_rng(random)
        # base.Task keeps a RandomState too; seed it from the same int (unused by the body).
        super().__init__(random=random if isinstance(random, (int, np.integer)) else None)
        self._action = np.zeros(body.act_dim)

    @property
    def rng(self) -> np.random.Generator:
        return self._rng

    def initialize_episode(self, physics: dm_mujoco.Physics) -> None:
        self.body.reset(physics.model.ptr, physics.data.ptr, self._rng)

    def before_step(self, action, physics: dm_mujoco.Physics) -> None:
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(self.body.act_dim), -1.0, 1.0)
        self._action = a
        physics.set_control(self.body.ctrl_from_action(a, self._rng))

    def action_spec(self, physics: dm_mujoco.Physics) -> specs.BoundedArray:
        n = self.body.act_dim
        return specs.BoundedArray((n,), np.float64, -np.ones(n), np.ones(n), name="action")

    def observation_spec(self, physics: dm_mujoco.Physics) -> collections.OrderedDict:
        return collections.OrderedDict(
            (name, specs.Array((n,), np.float64, name=name)) for name, n in self.body.obs_groups)

    def get_observation(self, physics: dm_mujoco.Physics) -> collections.OrderedDict:
        groups = self.body.observation_groups(physics.data.sensordata)
        return collections.OrderedDict(
            (name, np.array(groups[name], dtype=np.float64)) for name, _ in self.body.obs_groups)

    def reward_terms(self, physics: dm_mujoco.Physics) -> dict[str, np.ndarray]:
        return self.body.reward_terms(physics.data.sensordata, self._action)

    def get_reward(self, physics: dm_mujoco.Physics) -> float:
        return float(sum(self.reward_terms(physics).values()))

    def get_termination(self, physics: dm_mujoco.Physics) -> float | None:
        return 0.0 if bool(self.body.terminated(physics.data.sensordata)) else None


class BodyEnvironment(control.Environment):
    """``control.Environment`` with the step limit set to exactly ``body.horizon`` steps.

    (``time_limit / control_timestep`` can round to horizon - 1e-12 or + 1e-12.)
    """

    def __init__(self, physics: dm_mujoco.Physics, task: BodyTask, **kwargs: Any):
        body = task.body
        control_timestep = kwargs.pop("control_timestep", body.dt)
        if control_timestep != body.dt or kwargs.pop("n_sub_steps", 1) != 1:
            raise TaskArgumentError(f"environment_kwargs: control_timestep must be the body's dt ({body.dt}) "
                                    "and n_sub_steps 1 (one physics step per control step)")
        kwargs.setdefault("time_limit", body.horizon * body.dt)
        super().__init__(physics, task, n_sub_steps=1, legacy_step=True, **kwargs)
        self._step_limit = round(kwargs["time_limit"] / body.dt)


# --- tagged registry ---------------------------------------------------------------

class TaggedTasks:
    """(domain, task) -> factory, with tags; refuses duplicates."""

    def __init__(self) -> None:
        self._factories: dict[tuple[str, str], Callable[..., control.Environment]] = {}
        self._tags: dict[tuple[str, str], frozenset[str]] = {}

    def add(self, domain: str, task: str, factory: Callable[..., control.Environment],
            tags: tuple[str, ...] = ()) -> None:
        key = (domain, task)
        if key in self._factories:
            raise ValueError(f"suite task {domain}/{task} is already registered")
        self._factories[key] = factory
        self._tags[key] = frozenset(tags)

    def __contains__(self, key: tuple[str, str]) -> bool:
        return key in self._factories

    def __iter__(self) -> Iterator[tuple[str, str]]:
        return iter(self._factories)

    def __getitem__(self, key: tuple[str, str]) -> Callable[..., control.Environment]:
        return self._factories[key]

    def tagged(self, tag: str) -> tuple[tuple[str, str], ...]:
        return tuple(k for k in self._factories if tag in self._tags[k])


TASKS = TaggedTasks()


def _body_factory(body_path: str) -> Callable[..., control.Environment]:
    def make(task_kwargs: dict | None = None, environment_kwargs: dict | None = None,
             random: int | np.random.Generator | None = None) -> control.Environment:
        body = resolve_body_class(body_path)(**(task_kwargs or {}))
        model = body.make_model()
        physics = dm_mujoco.Physics.from_model(dm_mujoco.wrapper.MjModel(model))
        return BodyEnvironment(physics, BodyTask(body, random=random), **(environment_kwargs or {}))
    return make


# Body classes by path, so the registry needs no import of a body module until load().
_BODIES = (
    ("double_pendulum", "balance", "tasks.double_pendulum:DoublePendulum", ("thesis", "easy")),
    ("walker2d", "run", "tasks.walker2d:Walker2d", ("thesis",)),
    ("quadruped", "obstacles", "tasks.quadruped:Quadruped", ("thesis", "hard")),
    ("humanoid", "walk", "tasks.humanoid:Humanoid", ("thesis", "hard")),
)
for _domain, _task, _path, _tags in _BODIES:
    TASKS.add(_domain, _task, _body_factory(_path), tags=_tags)

#: Every (domain, task) of the suite.
ALL_TASKS: tuple[tuple[str, str], ...] = tuple(TASKS)
#: Domain -> body class path.
BODY_PATHS: dict[str, str] = {d: p for d, _, p, _ in _BODIES}


def load(domain: str, task: str, task_kwargs: dict | None = None, environment_kwargs: dict | None = None,
         random: int | np.random.Generator | None = None) -> control.Environment:
    """A dm_control environment of a thesis body (``task_kwargs`` go to the Body)."""
    domains = sorted({d for d, _ in ALL_TASKS})
    if domain not in domains:
        raise TaskArgumentError(f"unknown domain {domain!r}; allowed domains: {domains}")
    if (domain, task) not in TASKS:
        allowed = [t for d, t in ALL_TASKS if d == domain]
        raise TaskArgumentError(f"unknown task {task!r} for domain {domain!r}; allowed tasks: {allowed}")
    task_kwargs = dict(task_kwargs or {})
    if "random" in task_kwargs:  # dm_control convention: the seed may ride in task_kwargs
        random = task_kwargs.pop("random")
    return TASKS[(domain, task)](task_kwargs, environment_kwargs, random)

