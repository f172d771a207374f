"""Harness-level task registry: one :class:`TaskSpec` per task name.

Names: ``thesis/<body>`` (the four thesis bodies), ``gym/<Gymnasium id>``
(e.g. ``gym/Walker2d-v5``) and ``dmc/<domain>-<task>`` (e.g. ``dmc/walker-walk``).
Any Gymnasium id or dm_control suite task that exists upstream resolves, not
only those in :data:`REFERENCE_TASKS`. Sizes of reference tasks are measured
by building the env once (cached).
"""
from __future__ import annotations

import dataclasses
import functools
import importlib.metadata
from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

import tasks  # noqa: F401  (registers the locobench/* ids)
from tasks.base import Body, TaskArgumentError
from tasks.gym_env import resolve_body_class

#: Thesis task name -> Body class path.
THESIS_TASKS: dict[str, str] = {
    "thesis/double_pendulum": "tasks.double_pendulum:DoublePendulum",
    "thesis/walker2d": "tasks.walker2d:Walker2d",
    "thesis/quadruped": "tasks.quadruped:Quadruped",
    "thesis/humanoid": "tasks.humanoid:Humanoid",
}
#: Reference tasks listed by default (any upstream id/task also resolves).
REFERENCE_TASKS: tuple[str, ...] = (
    "gym/InvertedPendulum-v5", "gym/InvertedDoublePendulum-v5", "gym/HalfCheetah-v5", "gym/Hopper-v5",
    "gym/Walker2d-v5", "gym/Ant-v5", "gym/Humanoid-v5", "gym/Swimmer-v5", "gym/Reacher-v5",
    "dmc/cartpole-balance", "dmc/cartpole-swingup", "dmc/walker-walk", "dmc/walker-run",
    "dmc/cheetah-run", "dmc/hopper-hop", "dmc/quadruped-walk", "dmc/humanoid-walk",
)
KINDS = ("thesis", "gym", "dmc")


def _version(pkg: str) -> str:
    try:
        return importlib.metadata.version(pkg)
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover
        return "unknown"


@dataclasses.dataclass(frozen=True)
class TaskSpec:
    """What the harness needs to know about a task, plus how to make it."""

    name: str
    kind: str  # "thesis" | "gym" | "dmc"
    obs_dim: int
    act_dim: int
    dt: float
    horizon: int
    layers: tuple[int, ...] | None  # appendix B sizes (thesis tasks) or None
    max_return: float | None
    version: str  # e.g. "thesis/walker2d@0"; reference tasks carry their library's version
    description: str

    def make_env(self, seed: int | None = None, **kwargs: Any) -> gymnasium.Env:
        """A Gymnasium env with flat Box obs/actions (thesis/gym: actions already in [-1, 1] for thesis).

        ``kwargs`` go to the env (Body kwargs for thesis tasks; ``render_mode``,
        ``width``, ``height`` work for every kind). With ``seed`` the env is reset
        once with it (and its action space seeded), so later ``reset()`` calls
        continue that seeded stream.
        """
        if self.kind == "thesis":
            if "width" in kwargs:
                kwargs["render_width"] = kwargs.pop("width")
            if "height" in kwargs:
                kwargs["render_height"] = kwargs.pop("height")
            env = gymnasium.make(_body_class(self.name).gym_id, **kwargs)
        elif self.kind == "gym":
            env = gymnasium.make(self.name[len("gym/"):], **kwargs)
        else:
            domain, task = _split_dmc(self.name)
            env = DmcGymEnv(domain, task, **kwargs)
        if seed is not None:
            env.reset(seed=seed)
            env.action_space.seed(seed)
        return env

    def body(self) -> Body | None:
        """A fresh Body instance (thesis tasks only, else None)."""
        return _body_class(self.name)() if self.kind == "thesis" else None


# --- dm_control -> Gymnasium ------------------------------------------------------------

class DmcGymEnv(gymnasium.Env):
    """A dm_control suite env as a Gymnasium env: flat float64 obs, actions in [-1, 1].

    Observations are the spec's arrays flattened in spec order; actions are
    rescaled from [-1, 1] to the action spec's bounds. A LAST step with
    discount 0 is ``terminated``, otherwise ``truncated`` (time limit).
    ``reset(seed=s)`` reseeds the task's RandomState with ``s``.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, domain: str, task: str, render_mode: str | None = None, width: int = 320,
                 height: int = 240, camera_id: int = 0, task_kwargs: dict | None = None,
                 environment_kwargs: dict | None = None):
        from dm_control import suite as dm_suite
        self._env = dm_suite.load(domain, task, task_kwargs=dict(task_kwargs or {}),
                                  environment_kwargs=environment_kwargs)
        self.render_mode, self._width, self._height, self._camera_id = render_mode, width, height, camera_id
        obs_spec = self._env.observation_spec()
        n = int(sum(int(np.prod(s.shape)) for s in obs_spec.values()))
        a = self._env.action_spec()
        self._a_low, self._a_high = np.asarray(a.minimum, np.float64), np.asarray(a.maximum, np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, shape=a.shape, dtype=np.float32)
        self.dt = float(self._env.control_timestep())
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.dt)}

    @staticmethod
    def _flat(observation) -> np.ndarray:
        return np.concatenate([np.asarray(v, np.float64).ravel() for v in observation.values()])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._env.task._random = np.random.RandomState(seed)
        return self._flat(self._env.reset().observation), {}

    def step(self, action):
        a = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
        ts = self._env.step(self._a_low + (a + 1.0) * 0.5 * (self._a_high - self._a_low))
        last = ts.last()
        terminated = bool(last and ts.discount == 0.0)
        return self._flat(ts.observation), float(ts.reward), terminated, bool(last and not terminated), {}

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return self._env.physics.render(height=self._height, width=self._width, camera_id=self._camera_id)

    @property
    def horizon(self) -> int:
        return round(self._env._step_limit)


# --- resolution ----------------------------------------------------------------------------

def _body_class(name: str) -> type[Body]:
    try:
        return resolve_body_class(THESIS_TASKS[name])
    except ModuleNotFoundError as e:
        raise TaskArgumentError(f"thesis task {name!r} is not available: {e}") from e


def _split_dmc(name: str) -> tuple[str, str]:
    domain, sep, task = name[len("dmc/"):].partition("-")
    if not sep:
        raise TaskArgumentError(f"task name {name!r} must look like dmc/<domain>-<task>")
    return domain, task


def _unknown(name: str) -> TaskArgumentError:
    listed = sorted(THESIS_TASKS) + list(REFERENCE_TASKS)
    return TaskArgumentError(
        f"unknown task {name!r}; available tasks: {listed}; any Gymnasium id as gym/<id> "
        f"(e.g. gym/Hopper-v5) or dm_control suite task as dmc/<domain>-<task> (e.g. dmc/walker-walk) also works")


def _thesis_spec(name: str) -> TaskSpec:
    cls = _body_class(name)
    body = cls()
    return TaskSpec(name=name, kind="thesis", obs_dim=body.obs_dim, act_dim=int(cls.act_dim), dt=float(cls.dt),
                    horizon=int(cls.horizon), layers=tuple(cls.layers), max_return=body.max_return,
                    version=f"{name}@{cls.version}",
                    description=(cls.__doc__ or "").strip().splitlines()[0])


def _gym_spec(name: str) -> TaskSpec:
    env_id = name[len("gym/"):]
    if env_id not in gymnasium.registry:
        raise _unknown(name)
    env = gymnasium.make(env_id)
    try:
        spec = env.spec
        return TaskSpec(name=name, kind="gym", obs_dim=int(np.prod(env.observation_space.shape)),
                        act_dim=int(np.prod(env.action_space.shape)), dt=float(getattr(env.unwrapped, "dt", np.nan)),
                        horizon=int(spec.max_episode_steps or 0), layers=None, max_return=None,
                        version=f"{name}@gymnasium-{_version('gymnasium')}",
                        description=f"Gymnasium {env_id} (reference)")
    finally:
        env.close()


def _dmc_spec(name: str) -> TaskSpec:
    from dm_control import suite as dm_suite
    domain, task = _split_dmc(name)
    if (domain, task) not in dm_suite.ALL_TASKS:
        raise _unknown(name)
    env = DmcGymEnv(domain, task)
    horizon = env.horizon
    # dm_control suite rewards are in [0, 1] per step.
    return TaskSpec(name=name, kind="dmc", obs_dim=int(env.observation_space.shape[0]),
                    act_dim=int(env.action_space.shape[0]), dt=env.dt, horizon=horizon, layers=None,
                    max_return=float(horizon), version=f"{name}@dm_control-{_version('dm-control')}",
                    description=f"dm_control suite {domain}/{task} (reference)")


@functools.cache
def get_task(name: str) -> TaskSpec:
    """The spec of a task name (``thesis/...``, ``gym/<id>``, ``dmc/<domain>-<task>``)."""
    if not isinstance(name, str):
        raise TaskArgumentError(f"task name must be a string, got {name!r}")
    if name in THESIS_TASKS:
        return _thesis_spec(name)
    if name.startswith("gym/"):
        return _gym_spec(name)
    if name.startswith("dmc/"):
        return _dmc_spec(name)
    raise _unknown(name)


def list_tasks(kind: str | None = None, include_missing: bool = False) -> list[TaskSpec]:
    """The thesis tasks then the default reference tasks (optionally of one ``kind``).

    A thesis body whose module is not installed is skipped unless
    ``include_missing`` (then it raises).
    """
    if kind is not None and kind not in KINDS:
        raise TaskArgumentError(f"argument 'kind'={kind!r} is not allowed; allowed values: {list(KINDS)}")
    out = []
    for name in list(THESIS_TASKS) + list(REFERENCE_TASKS):
        if kind is not None and not name.startswith(kind + "/"):
            continue
        try:
            out.append(get_task(name))
        except TaskArgumentError:
            if include_missing or not name.startswith("thesis/"):
                raise
    return out


__all__ = ["REFERENCE_TASKS", "THESIS_TASKS", "DmcGymEnv", "TaskSpec", "get_task", "list_tasks"]
