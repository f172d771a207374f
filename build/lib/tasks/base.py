"""One definition per body: the contract every thesis task implements.

A :class:`Body` holds everything that defines a thesis task -- MJCF model,
observation layout, reward terms, termination and reset noise -- and nothing
about any RL API. :mod:`tasks.gym_env` wraps it as a Gymnasium ``Env`` and
:mod:`tasks.suite` as a dm_control ``control.Environment``; both call the same
methods in the same order, so they give the same numbers for a seed.

Conventions (shared by every body):

* Every quantity the observation, reward or termination needs is an MJCF
  ``<sensor>``. Observation sensors come first, in ``obs_groups`` order; any
  reward-only sensors (tip height, cart position, ...) follow. Observation,
  reward and termination are then pure, vectorised functions of
  ``data.sensordata`` (shape ``(..., nsensordata)``), so a population can be
  evaluated from batched sensor arrays with no Python per individual.
* One control step = one physics step (frame skip 0), performed exactly as
  dm_control's ``Physics.step`` does: ``data.ctrl[:] = ctrl``, ``mj_step2``,
  ``mj_step1`` (see :func:`physics_step`). After a reset, ``mj_forward``.
* Actions are in [-1, 1]; ``ctrl_from_action`` maps them to ``data.ctrl``
  (clipping and any motor noise, using the episode's ``numpy.random.Generator``).
  Reward terms see the clipped action (what the agent asked for), not the
  noisy control.
* A reset is :func:`reset_episode`, the exact sequence of dm_control's
  ``Physics.reset_context`` + ``Task.initialize_episode``: ``mj_resetData``,
  ``mj_forward`` with actuation disabled, ``Body.reset`` (noise from the
  episode generator), ``mj_forward`` with actuation disabled.
* RNG: one ``numpy.random.Generator`` per environment, created from the seed as
  Gymnasium does (``PCG64(SeedSequence(seed))``, see :func:`make_rng`); it is
  drawn from in the same order in both wrappers (reset noise at each reset,
  then the motor noise of each step), so equal seeds + equal actions give
  bit-identical observations and rewards in both suites.

Observation timing. With step2-then-step1, position- and velocity-stage
sensors (jointpos, jointvel, framepos, framequat, velocimeter, rangefinder,
...) reflect the *new* state after integration, while acceleration-stage
sensors (touch, accelerometer, force, ...) are computed in ``mj_step2`` and so
reflect the contact solve of the *pre-integration* state -- one step stale.
This is dm_control's semantics (``legacy_step=True``) and both wrappers share
it. After a reset every sensor is consistent (``mj_forward``).
* All constants (reward weights, thresholds, noise scales, layouts) are
  constructor arguments, validated with :func:`check_arg`.
"""
from __future__ import annotations

import abc
from collections.abc import Callable, Mapping, Sequence
from typing import Any, ClassVar

import mujoco
import numpy as np


#: Offscreen buffer size, skybox and checker floor material shared by every body's MJCF.
SCENE_ASSETS = """  <visual><global offwidth="1280" offheight="960"/></visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1=".4 .6 .8" rgb2="0 0 0" width="64" height="64"/>
    <texture name="grid" type="2d" builtin="checker" rgb1=".2 .3 .4" rgb2=".1 .15 .2" width="300" height="300"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true" reflectance=".2"/>
  </asset>"""


#: Default classes shared by the free-floating bodies (quadruped, humanoid): contact friction and
#: colour, motors in [-1, 1], invisible sensor sites; each adds its own ``<joint>`` default.
FREE_BODY_DEFAULTS = """    <geom friction="1 0.1 0.1" rgba="0.8 0.6 0.4 1"/>
    <motor ctrlrange="-1 1" ctrllimited="true"/>
    <site group="3" rgba="0.9 0.2 0.2 0.3"/>"""

#: A light and a 120 m x 120 m floor for bodies that travel freely in the plane.
OPEN_FLOOR = """    <light pos="0 0 4" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="60 60 0.1" material="grid"/>"""


def mjcf_closing(actuators: str, sensors: str, tendons: str = "") -> str:
    """The end of a body's MJCF after its last ``<body>``: worldbody closed, tendons, actuators, sensors."""
    tendon = f"  <tendon>\n{tendons}\n  </tendon>\n" if tendons else ""
    return f"""  </worldbody>
{tendon}  <actuator>
{actuators}
  </actuator>
  <sensor>
{sensors}
  </sensor>
</mujoco>
"""


class TaskArgumentError(ValueError):
    """A bad constructor argument or task name; the message names it and what is allowed."""


def _range_text(low: float | None, high: float | None, strict_low: bool) -> str:
    lo = "-inf" if low is None else repr(low)
    hi = "inf" if high is None else repr(high)
    return f"{'(' if strict_low or low is None else '['}{lo}, {hi}{']' if high is not None else ')'}"


def check_arg(name: str, value: Any, *, low: float | None = None, high: float | None = None,
              allowed: Sequence[Any] | None = None, strict_low: bool = False) -> Any:
    """Validate one constructor argument, raising :class:`TaskArgumentError` naming it.

    With ``allowed`` the value must be one of them; otherwise it must be a finite
    real number in ``[low, high]`` (``(low, high]`` with ``strict_low``). The
    message names the argument, the value and the allowed values or range.
    """
    if allowed is not None:
        if value not in allowed:
            raise TaskArgumentError(f"argument {name!r}={value!r} is not allowed; allowed values: {list(allowed)}")
        return value
    rng = _range_text(low, high, strict_low)
    if isinstance(value, (bool, np.bool_)):
        raise TaskArgumentError(f"argument {name!r}={value!r} must be a number in {rng}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise TaskArgumentError(f"argument {name!r}={value!r} must be a number in {rng}") from None
    if not np.isfinite(v):
        raise TaskArgumentError(f"argument {name!r}={value!r} must be a finite number in {rng}")
    if (low is not None and (v < low or (strict_low and v == low))) or (high is not None and v > high):
        raise TaskArgumentError(f"argument {name!r}={value!r} is out of range; allowed range: {rng}")
    return value


def make_rng(seed: int | None) -> np.random.Generator:
    """The episode generator exactly as ``gymnasium.utils.seeding.np_random(seed)`` builds it."""
    if seed is not None and not (isinstance(seed, (int, np.integer)) and seed >= 0):
        raise TaskArgumentError(f"argument 'seed'={seed!r} must be a non-negative int or None")
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed)))


def _forward_without_actuation(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    old = model.opt.disableflags
    model.opt.disableflags = old | mujoco.mjtDisableBit.mjDSBL_ACTUATION
    try:
        mujoco.mj_forward(model, data)
    finally:
        model.opt.disableflags = old


def reset_episode(body: Body, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
    """Start an episode exactly as dm_control's ``Environment.reset`` does (see module doc)."""
    mujoco.mj_resetData(model, data)
    _forward_without_actuation(model, data)
    body.reset(model, data, rng)
    _forward_without_actuation(model, data)


def physics_step(model: mujoco.MjModel, data: mujoco.MjData, ctrl: np.ndarray) -> None:
    """One control step, as dm_control's ``Physics.step`` does it (step2 then step1)."""
    data.ctrl[:] = ctrl
    mujoco.mj_step2(model, data)
    mujoco.mj_step1(model, data)


class Body(abc.ABC):
    """A thesis body: model, observation layout, reward terms, termination, reset noise.

    Subclasses set the class attributes and implement the abstract methods; all
    numeric constants are keyword arguments of ``__init__``.
    """

    #: dm_control domain and task name, e.g. ("walker2d", "run").
    domain: ClassVar[str]
    task: ClassVar[str]
    #: Gymnasium id registered on ``import tasks``.
    gym_id: ClassVar[str]
    #: Harness task name, e.g. "thesis/walker2d".
    harness_name: ClassVar[str]
    #: Control (= physics) timestep in seconds and episode horizon in steps.
    dt: ClassVar[float]
    horizon: ClassVar[int]
    #: Ordered observation groups (name, size); sizes sum to ``obs_dim``.
    obs_groups: ClassVar[tuple[tuple[str, int], ...]]
    act_dim: ClassVar[int]
    #: Appendix B policy layer sizes (input, hidden..., output).
    layers: ClassVar[tuple[int, ...]]
    #: Bump when anything that changes the numbers changes (the run id hashes it).
    version: ClassVar[int] = 0
    #: Name of an MJCF camera that tracks the body (render.py falls back to a
    #: free tracking camera on body 1 when the model has none of that name).
    camera: ClassVar[str] = "track"

    @property
    def obs_dim(self) -> int:
        return int(sum(n for _, n in self.obs_groups))

    @abc.abstractmethod
    def mjcf(self) -> str:
        """The MJCF model as an XML string (all obs/reward quantities declared as sensors)."""

    def make_model(self) -> mujoco.MjModel:
        """Compile :meth:`mjcf` with ``opt.timestep = dt``."""
        model = mujoco.MjModel.from_xml_string(self.mjcf())
        model.opt.timestep = self.dt
        return model

    @abc.abstractmethod
    def observation(self, sensordata: np.ndarray) -> np.ndarray:
        """Flat observation, ``(..., nsensordata) -> (..., obs_dim)`` float64."""

    def observation_groups(self, sensordata: np.ndarray) -> dict[str, np.ndarray]:
        """The observation split into its named groups (the dm_control observation spec)."""
        flat = self.observation(sensordata)
        out, i = {}, 0
        for name, n in self.obs_groups:
            out[name] = flat[..., i:i + n]
            i += n
        return out

    @abc.abstractmethod
    def reward_terms(self, sensordata: np.ndarray, action: np.ndarray) -> dict[str, np.ndarray]:
        """Named reward terms whose sum is the reward; vectorised over leading axes."""

    def reward(self, sensordata: np.ndarray, action: np.ndarray) -> np.ndarray:
        terms = self.reward_terms(sensordata, action)
        return sum(terms.values())

    @abc.abstractmethod
    def terminated(self, sensordata: np.ndarray) -> np.ndarray:
        """Boolean termination (a fatal state), vectorised over leading axes."""

    def lockstep_plan(self, sensordata: np.ndarray, action: np.ndarray,
                      obs_out: np.ndarray) -> Callable[[], tuple[np.ndarray, np.ndarray]]:
        """The EA's lockstep loop's per-control-step call, made once per live-slot count: each call reads
        the current ``(n, nsensordata)`` sensors and ``(n, act_dim)`` float64 actions (arrays the loop
        updates in place), writes ``observation(sensordata)`` into ``obs_out`` (cast to its dtype) and
        returns ``(reward(sensordata, action), terminated(sensordata))`` as ``(n,)`` float64 and bool
        arrays (the caller may modify them; they are rewritten at the next call). A body may override it
        with fewer numpy calls on views and buffers made here (each call costs microseconds right after
        the physics step has evicted the caches); it must give the same values bit for bit (tests check
        every body)."""
        def run() -> tuple[np.ndarray, np.ndarray]:
            obs_out[...] = self.observation(sensordata)
            term = np.array(self.terminated(sensordata), dtype=bool).reshape(-1)
            return self.reward(sensordata, action), term
        return run

    @abc.abstractmethod
    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        """Reset ``data`` to the initial state plus uniform noise; must end with ``mj_forward``."""

    def ctrl_from_action(self, action: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Map an action in [-1, 1] to ``data.ctrl`` (default: clip, no motor noise)."""
        return np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)

    @property
    def max_return(self) -> float | None:
        """The theoretical maximum episode return where the spec defines one (else None)."""
        return None

    def info(self, terms: Mapping[str, np.ndarray]) -> dict[str, float]:
        """Reward terms as the ``info`` dict entries (``reward_<name>``)."""
        return {f"reward_{k}": float(v) for k, v in terms.items()}
