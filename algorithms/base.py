"""The one contract every method implements, built-in or plugin.

    train(task: TaskSpec, budget: Budget, seed: int, config: dict, log: RunLog) -> TrainedPolicy

* ``task`` is a :class:`tasks.registry.TaskSpec` (sizes, dt, horizon, appendix B layers).
* ``budget`` is the harness's: every environment a method steps comes from it
  (:meth:`Budget.make_env`, :meth:`Budget.make_vec_env`) and is metered, or -- for
  a method with its own batched simulator such as the EA -- is reported with
  :meth:`StepMeter.add`. Methods stop when :meth:`Budget.spent` is true (checked
  between whole batches, so the count may pass the budget by at most one batch).
* ``log`` receives method scalars (:meth:`RunLog.scalars`), extra tables
  (:meth:`RunLog.extra`), and hands the current policy to the harness's
  evaluator (:meth:`RunLog.maybe_evaluate`), which runs the same protocol for
  every method at fixed step intervals, with unmetered envs on evaluation seeds
  disjoint from training seeds.
"""
from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, Callable, Mapping, Protocol, runtime_checkable

import numpy as np

#: Evaluation seeds start here; training seeds must stay below it.
EVAL_SEED_BASE = 1_000_000_000


class BudgetError(ValueError):
    """A bad budget field; the message names it."""


class StepMeter:
    """Counts every environment step a run takes (the harness's meter)."""

    def __init__(self) -> None:
        self.count = 0

    def add(self, n: int) -> None:
        if n < 0:
            raise ValueError(f"StepMeter.add: n={n} must be >= 0")
        self.count += int(n)


@dataclasses.dataclass
class Budget:
    """A run's compute budget plus the harness's metered environment factory.

    ``env_steps`` is the step budget; ``wall_s`` an optional wall-clock limit.
    ``eval_every`` (env steps) and ``eval_episodes`` fix the evaluation protocol.
    """

    env_steps: int
    wall_s: float | None = None
    eval_every: int = 10_000
    eval_episodes: int = 5
    meter: StepMeter = dataclasses.field(default_factory=StepMeter)
    _env_factory: Callable[..., Any] | None = dataclasses.field(default=None, repr=False)
    _t0: float = dataclasses.field(default_factory=time.monotonic, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.env_steps, (int, np.integer)) or self.env_steps <= 0:
            raise BudgetError(f"budget field 'env_steps'={self.env_steps!r} must be a positive integer")
        if self.wall_s is not None and not (self.wall_s > 0):
            raise BudgetError(f"budget field 'wall_s'={self.wall_s!r} must be positive or null")
        if not isinstance(self.eval_every, (int, np.integer)) or self.eval_every <= 0:
            raise BudgetError(f"budget field 'eval_every'={self.eval_every!r} must be a positive integer")
        if not isinstance(self.eval_episodes, (int, np.integer)) or self.eval_episodes <= 0:
            raise BudgetError(f"budget field 'eval_episodes'={self.eval_episodes!r} must be a positive integer")

    # -- accounting -------------------------------------------------------
    @property
    def used(self) -> int:
        return self.meter.count

    @property
    def remaining(self) -> int:
        return max(0, int(self.env_steps) - self.meter.count)

    def elapsed(self) -> float:
        return time.monotonic() - self._t0

    def spent(self) -> bool:
        """True once the step budget (or the wall-clock limit) is used up."""
        if self.meter.count >= self.env_steps:
            return True
        return self.wall_s is not None and self.elapsed() >= self.wall_s

    # -- metered environments ---------------------------------------------
    def bind(self, env_factory: Callable[..., Any]) -> "Budget":
        """Attach the harness's env factory ``f(seed) -> gymnasium.Env``."""
        self._env_factory = env_factory
        return self

    def make_env(self, seed: int | None = None):
        """A metered Gymnasium env for training (each ``step`` counts one)."""
        from algorithms.metering import MeteredEnv

        if self._env_factory is None:
            raise RuntimeError("Budget.make_env: no env factory bound (the harness binds one)")
        return MeteredEnv(self._env_factory(seed), self.meter)

    def make_vec_env(self, n_envs: int, seed: int, subprocess: bool | None = None, *,
                     batched: bool | None = None, workers: int | None = None, **vector_kwargs: Any):
        """``n_envs`` metered copies of the bound env; env ``i``'s first episode is ``reset(seed=seed + i)``.

        Thesis bodies (the factory's env is a ``tasks.gym_env.BodyEnv`` under only ``gymnasium.make``'s
        wrappers): a :class:`tasks.vector.ThesisVectorEnv` (a ``gymnasium.vector.VectorEnv`` stepping
        all copies in batched MuJoCo calls on ``workers`` processes, None = all cores; ``subprocess=False``
        means one process; ``vector_kwargs`` such as ``autoreset_mode`` go to it), metered per env step.
        Other tasks, or ``batched=False``: today's SB3 ``VecEnv`` (``DummyVecEnv``, or ``SubprocVecEnv``
        when ``subprocess``, default when ``n_envs > 1`` and more than one core), each ``step`` counting
        ``n_envs``. ``tasks.vector.to_sb3(venv)`` gives an SB3 ``VecEnv`` in both cases.
        """
        from algorithms.metering import make_metered_vec_env

        if self._env_factory is None:
            raise RuntimeError("Budget.make_vec_env: no env factory bound (the harness binds one)")
        if batched is not False:
            from tasks.vector import ThesisVectorEnv, body_of_env

            probe = self._env_factory(seed)
            found = body_of_env(probe)
            probe.close()
            if found is None and batched:
                raise ValueError("Budget.make_vec_env: batched=True needs a thesis task (a BodyEnv from the factory)")
            if found is not None:
                body, horizon = found
                if subprocess is False:
                    workers = 1
                return ThesisVectorEnv(body, n_envs, seed, horizon=horizon, workers=workers, meter=self.meter,
                                       **vector_kwargs)
        if vector_kwargs or workers is not None:
            raise ValueError(f"Budget.make_vec_env: {sorted(vector_kwargs) + (['workers'] if workers else [])} "
                             f"apply to thesis tasks' batched vector env only")
        return make_metered_vec_env(self._env_factory, n_envs, seed, self.meter, subprocess)


@runtime_checkable
class TrainedPolicy(Protocol):
    """What ``train`` returns and what the evaluator runs.

    ``act`` is deterministic (sigma = 0). ``state`` is the recurrent state
    (None for feed-forward policies); ``initial_state()`` starts an episode.
    ``to_arrays`` gives the weights as plain float arrays (saved without pickle).
    """

    def initial_state(self) -> Any: ...

    def act(self, obs: np.ndarray, state: Any) -> tuple[np.ndarray, Any]: ...

    def to_arrays(self) -> dict[str, np.ndarray]: ...


@dataclasses.dataclass
class EvalResult:
    returns: np.ndarray
    lengths: np.ndarray

    def summary(self) -> dict[str, float]:
        r, n = self.returns, self.lengths
        return {
            "return_mean": float(np.mean(r)), "return_std": float(np.std(r)),
            "return_min": float(np.min(r)), "return_max": float(np.max(r)),
            "length_mean": float(np.mean(n)),
        }


def evaluate_policy(env_factory: Callable[[int], Any], policy: TrainedPolicy,
                    seeds: list[int]) -> EvalResult:
    """Run one deterministic episode per seed (the harness's evaluation protocol)."""
    returns, lengths = [], []
    for s in seeds:
        env = env_factory(s)
        obs, _ = env.reset(seed=s)
        state = policy.initial_state()
        total, steps, done = 0.0, 0, False
        while not done:
            action, state = policy.act(obs, state)
            obs, r, term, trunc, _ = env.step(action)
            total += float(r)
            steps += 1
            done = term or trunc
        env.close()
        returns.append(total)
        lengths.append(steps)
    return EvalResult(np.asarray(returns), np.asarray(lengths))


class TrainingDiverged(RuntimeError):
    """Raised when training produces NaN/inf; the run is recorded as failed with the reason."""


class TaskNotSupported(ValueError):
    """Raised by a method's config check for a task it cannot run (the EA on a task without a Body)."""


class RunLog:
    """Collects a run's learning curve, method scalars and extra tables.

    The harness creates one per run with its evaluator; methods call
    :meth:`maybe_evaluate` after each update (generation, iteration, rollout)
    and the evaluator runs whenever ``eval_every`` more env steps have passed.
    Several curves may be logged (the hybrid logs one per candidate) by name.
    """

    def __init__(self, budget: Budget, evaluator: Callable[[TrainedPolicy], EvalResult] | None = None,
                 on_record: Callable[[dict], None] | None = None) -> None:
        self.budget = budget
        self.evaluator = evaluator
        self.on_record = on_record
        self.curve: list[dict] = []
        self.scalar_rows: list[dict] = []
        self.extras: dict[str, list[dict]] = {}
        self.meta: dict[str, Any] = {}
        self._next_eval: dict[str, int] = {}

    def _stamp(self) -> dict[str, float]:
        return {"env_steps": int(self.budget.meter.count), "wall_s": float(self.budget.elapsed())}

    def scalars(self, **values: float) -> None:
        """Record method scalars (losses, entropy, sigma, niche counts) at the current step."""
        row = self._stamp()
        for k, v in values.items():
            v = float(v)
            if not math.isfinite(v):
                raise TrainingDiverged(f"scalar {k!r} is {v} at env_steps={row['env_steps']}")
            row[k] = v
        self.scalar_rows.append(row)

    def extra(self, name: str, rows: list[Mapping[str, Any]] | Mapping[str, Any]) -> None:
        """Append rows to a method extra table (EA niche history, hybrid candidates)."""
        if isinstance(rows, Mapping):
            rows = [rows]
        self.extras.setdefault(name, []).extend(dict(r) for r in rows)

    def evaluate(self, policy: TrainedPolicy, curve: str = "main", **tags: Any) -> dict:
        """Evaluate now (regardless of the interval) and append a curve point."""
        if self.evaluator is None:
            raise RuntimeError("RunLog has no evaluator")
        res = self.evaluator(policy)
        row = {"curve": curve, **self._stamp(), **res.summary(), **tags}
        every = int(self.budget.eval_every)
        self._next_eval[curve] = (row["env_steps"] // every + 1) * every
        if not math.isfinite(row["return_mean"]):
            raise TrainingDiverged(f"evaluation return is {row['return_mean']} at env_steps={row['env_steps']}")
        self.curve.append(row)
        if self.on_record is not None:
            self.on_record(row)
        return row

    def maybe_evaluate(self, policy: TrainedPolicy, curve: str = "main", **tags: Any) -> dict | None:
        """Evaluate if ``eval_every`` env steps passed since this curve's last point.

        The first call of each curve always evaluates (the starting point).
        """
        step = self.budget.meter.count
        nxt = self._next_eval.get(curve)
        if nxt is not None and step < nxt:
            return None
        return self.evaluate(policy, curve=curve, **tags)


def merge_config(method: str, defaults: Mapping[str, Any], overrides: Mapping[str, Any] | None) -> dict:
    """``defaults`` with ``overrides`` on top; a key not in the defaults is refused, naming the allowed ones."""
    cfg = dict(defaults)
    for k, v in (overrides or {}).items():
        if k not in cfg:
            raise KeyError(f"{method}: unknown config key {k!r}; allowed keys: {sorted(cfg)}")
        cfg[k] = v
    return cfg


TrainFn = Callable[[Any, Budget, int, dict, RunLog], TrainedPolicy]


@dataclasses.dataclass(frozen=True)
class Method:
    """A registered method: its ``train`` and its defaults.

    ``default_config(task) -> dict`` gives the per-task defaults (appendix B);
    experiment overrides are merged on top. Keys not in the defaults are
    rejected (so typos fail before any compute).
    """

    name: str
    train: TrainFn
    default_config: Callable[[Any], dict] = lambda task: {}
    description: str = ""
    #: Numbers-changing version of the method implementation (hashed into run ids).
    version: str = "0"
    #: ``check(task, config)`` raises ``ValueError`` naming the bad field (value ranges, a task the
    #: method cannot run); called on every resolved config, so an experiment fails before any compute.
    check: Callable[[Any, dict], Any] | None = None

    def resolve_config(self, task: Any, overrides: Mapping[str, Any] | None) -> dict:
        defaults = self.default_config(task)
        if not defaults:  # a method without declared defaults takes any keys
            cfg = dict(overrides or {})
        else:
            cfg = merge_config(f"method {self.name!r}", defaults, overrides)
        if self.check is not None:
            self.check(task, cfg)
        return cfg
