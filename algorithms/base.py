"""The one contract every method implements, built-in or plugin.

    train(task: TaskSpec, budget: Budget, seed: int, config: dict, log: RunLog) -> TrainedPolicy

* ``task`` is a :class:`tasks.registry.TaskSpec` (sizes, dt, horizon, appendix B layers).
* ``budget`` is the harness's: every environment a method steps comes from it
  (:meth:`Budget.make_env`, :meth:`Budget.make_vec_env`) and is metered, or -- for
  a method with its own batched simulator such as the EA -- is reported with
  :meth:`StepMeter.add`. Methods stop when :meth:`Budget.spent` is true. The meter
  enforces the budget: the step of a metered env that brings the meter to the budget
  ends that env's running episodes (every env of a vector env; another single env made
  by ``make_env`` is not told and raises on its next step) (``truncated=True``,
  ``info["budget_exhausted"]`` and, where
  the budget alone ended it, ``info["budget_truncated"]``), and a step (or ``add``) past the
  budget raises :class:`BudgetError`, so no method spends more than its budget.
  :attr:`Budget.stopped_by` says what ended it ("env_steps" or "wall_s").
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

# -- seed ranges -----------------------------------------------------------------
# Three disjoint ranges of Gym reset seeds, all below 2**31 (what every env and
# numpy's legacy seeding accept), for a run seed 0 <= seed < MAX_RUN_SEED:
#
#   training    [0, TRAIN_SEED_LIMIT)                 a method's own episodes (EA episode seeds,
#                                                     PPO/SB3 rollout envs 1000*seed + i, CEM, ...)
#   evaluation  [EVAL_SEED_BASE, EVAL_SEED_BASE + 1000*MAX_RUN_SEED)
#                                                     the harness's score: EVAL_SEED_BASE + 1000*seed + i,
#                                                     i < EVAL_EPISODES_MAX (bench/runner.py)
#   validation  [VALIDATION_SEED_BASE, VALIDATION_SEED_BASE + 100*MAX_RUN_SEED)
#                                                     a method's own model selection (the hybrid's
#                                                     returned candidate): VALIDATION_SEED_BASE + 100*seed + i,
#                                                     i < VALIDATION_EPISODES_MAX
#
# Selection never sees the evaluation seeds: a method chooses (checkpoints,
# candidates) on validation or training episodes only, and the harness scores the
# chosen policy on evaluation episodes nobody chose on (tests/test_contract_base.py
# asserts the ranges are disjoint).

#: Run seeds lie in [0, MAX_RUN_SEED) (bench.run.spec.MAX_SEED is the same number).
MAX_RUN_SEED = 1_000_000
#: Training episodes use seeds below this.
TRAIN_SEED_LIMIT = 1_000_000_000
#: Evaluation seeds start here; training seeds must stay below it.
EVAL_SEED_BASE = 1_000_000_000
EVAL_EPISODES_MAX = 1000
#: Validation seeds (a method's own selection episodes) start here, above every evaluation seed.
VALIDATION_SEED_BASE = 2_000_000_000
VALIDATION_EPISODES_MAX = 100


def _check_seed(seed: int, n: int, limit: int, what: str) -> None:
    if not 0 <= int(seed) < MAX_RUN_SEED:
        raise ValueError(f"{what} seeds: run seed={seed!r} must lie in [0, {MAX_RUN_SEED})")
    if not 0 <= int(n) <= limit:
        raise ValueError(f"{what} seeds: n={n!r} episodes must lie in [0, {limit}]")


def eval_seeds(seed: int, n: int) -> list[int]:
    """The harness's evaluation seeds of run seed ``seed``: ``EVAL_SEED_BASE + 1000*seed + i``."""
    _check_seed(seed, n, EVAL_EPISODES_MAX, "evaluation")
    return [EVAL_SEED_BASE + 1000 * int(seed) + i for i in range(int(n))]


def validation_seeds(seed: int, n: int) -> list[int]:
    """A method's validation seeds of run seed ``seed``: ``VALIDATION_SEED_BASE + 100*seed + i``."""
    _check_seed(seed, n, VALIDATION_EPISODES_MAX, "validation")
    return [VALIDATION_SEED_BASE + 100 * int(seed) + i for i in range(int(n))]


def training_seed(*keys: int, span: int = 1000) -> int:
    """A training seed hashed from ``keys``, so that ``training_seed(...) + i`` stays a training seed for ``i < span``."""
    state = np.random.SeedSequence([int(k) for k in keys]).generate_state(1)
    return int(state[0]) % (TRAIN_SEED_LIMIT - int(span))


class BudgetError(ValueError):
    """A bad budget field, or a step past the budget; the message names it."""


#: ``info`` key of the step at which the budget ran out (every later step raises :class:`BudgetError`).
BUDGET_EXHAUSTED = "budget_exhausted"
#: ``info`` key of an episode the budget alone ended (``truncated=True`` set by the meter; the env
#: itself neither terminated nor truncated it). Methods that plan their own cut at the budget read
#: such a truncation as that cut (PPO, SB3).
BUDGET_TRUNCATED = "budget_truncated"


class StepMeter:
    """Counts every environment step a run takes (the harness's meter) and enforces its limit.

    ``limit`` is the run's env-step budget (set by the :class:`Budget` that owns the meter; None:
    no limit). :meth:`add` refuses to pass it (:class:`BudgetError`); :attr:`exhausted` is true once
    the count reached it, or once a metered env found that the rest cannot pay one more step of all
    its envs (:meth:`close`).
    """

    def __init__(self, limit: int | None = None) -> None:
        self.count = 0
        self.limit = None if limit is None else int(limit)
        self.closed = False

    @property
    def left(self) -> int | None:
        """Steps the limit still allows (None: no limit)."""
        return None if self.limit is None else max(0, self.limit - self.count)

    @property
    def exhausted(self) -> bool:
        return self.closed or (self.limit is not None and self.count >= self.limit)

    def close(self) -> None:
        """No more steps (a vector env whose next step of all envs would pass the limit)."""
        self.closed = True

    def refuse(self, n: int, what: str = "a step") -> None:
        """Raise :class:`BudgetError` if ``n`` more steps would pass the limit (or the meter is exhausted)."""
        if n > 0 and self.limit is not None and (self.closed or self.count + n > self.limit):
            state = "is spent" if self.exhausted else f"leaves {self.limit - self.count} env steps"
            raise BudgetError(
                f"budget 'env_steps'={self.limit} {state} (the meter is at {self.count}); {what} "
                f"({n} env step{'s' if n != 1 else ''}) would pass it. A metered env ends its episodes "
                f"(truncated) when the budget runs out: stop when budget.spent() is true")

    def add(self, n: int) -> None:
        if n < 0:
            raise ValueError(f"StepMeter.add: n={n} must be >= 0")
        self.refuse(int(n), "StepMeter.add")
        self.count += int(n)


@dataclasses.dataclass(frozen=True)
class Layout:
    """Where one run may spread its work: given by the runner, never part of the run id (a method's numbers
    do not depend on it). ``backend`` "local": this machine's processes (``cores`` None: the method's own
    default); "ray": actors on the Ray cluster the run executes in, ``cores`` of them."""

    backend: str = "local"
    cores: int | None = None

    def __post_init__(self) -> None:
        if self.backend not in ("local", "ray"):
            raise ValueError(f"layout backend={self.backend!r} is not allowed; allowed values: ['local', 'ray']")
        if self.cores is not None and (not isinstance(self.cores, int) or self.cores < 1):
            raise ValueError(f"layout cores={self.cores!r} must be a positive integer or None")

    @property
    def spread(self) -> bool:
        """True when the run's parallel parts go to Ray actors."""
        return self.backend == "ray" and (self.cores or 1) > 1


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
    _stopped_by: str | None = dataclasses.field(default=None, repr=False)
    #: where the run may spread its work (the runner sets it; not part of the budget's numbers)
    layout: Layout = dataclasses.field(default_factory=Layout, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.env_steps, (int, np.integer)) or self.env_steps <= 0:
            raise BudgetError(f"budget field 'env_steps'={self.env_steps!r} must be a positive integer")
        if self.wall_s is not None and not (self.wall_s > 0):
            raise BudgetError(f"budget field 'wall_s'={self.wall_s!r} must be positive or null")
        if not isinstance(self.eval_every, (int, np.integer)) or self.eval_every <= 0:
            raise BudgetError(f"budget field 'eval_every'={self.eval_every!r} must be a positive integer")
        if not isinstance(self.eval_episodes, (int, np.integer)) or self.eval_episodes <= 0:
            raise BudgetError(f"budget field 'eval_episodes'={self.eval_episodes!r} must be a positive integer")
        if self.meter.limit is None:
            # the first Budget of a meter sets its limit; a view of it (dataclasses.replace with a smaller
            # env_steps, the hybrid's EA phase) shares the meter and keeps the run's limit
            self.meter.limit = int(self.env_steps)

    # -- accounting -------------------------------------------------------
    @property
    def used(self) -> int:
        return self.meter.count

    @property
    def remaining(self) -> int:
        return max(0, int(self.env_steps) - self.meter.count)

    def elapsed(self) -> float:
        return time.monotonic() - self._t0

    def _stop(self, reason: str) -> None:
        if self._stopped_by is None:
            self._stopped_by = reason

    def steps_spent(self) -> bool:
        """True once the step budget is used up (the meter reached ``env_steps``, or a metered env found
        the rest too small for one more step of all its envs)."""
        if self.meter.count >= self.env_steps or self.meter.closed:
            self._stop("env_steps")
            return True
        return False

    def wall_over(self) -> bool:
        """True once the wall-clock limit ``wall_s`` has passed (remembered as :attr:`stopped_by`)."""
        if self.wall_s is not None and self.elapsed() >= self.wall_s:
            self._stop("wall_s")
            return True
        return False

    def spent(self) -> bool:
        """True once the step budget (or the wall-clock limit) is used up; the first limit seen is
        remembered as :attr:`stopped_by`."""
        return self.steps_spent() or self.wall_over()

    @property
    def stopped_by(self) -> str | None:
        """Why the budget was spent: "env_steps" (the meter reached the step budget) or "wall_s" (the
        wall-clock limit fired when a method asked :meth:`spent`); None while neither happened."""
        if self._stopped_by is None:
            self.steps_spent()
        return self._stopped_by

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
        self._clock: dict[str, tuple[int, int, str | None]] = {}  # curve -> (origin, every, origin column)
        from algorithms.checkpoint import Checkpoint

        #: mid-run checkpoints (algorithms.checkpoint): off unless the runner enables them for the run
        self.checkpoint = Checkpoint().attach(self)

    def state_dict(self) -> dict[str, Any]:
        """Everything this log has recorded and its evaluation schedule (for a checkpoint)."""
        return {"curve": [dict(r) for r in self.curve], "scalar_rows": [dict(r) for r in self.scalar_rows],
                "extras": {k: [dict(r) for r in v] for k, v in self.extras.items()}, "meta": dict(self.meta),
                "next_eval": dict(self._next_eval), "clock": dict(self._clock)}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Continue from :meth:`state_dict`'s record (replacing what this log holds)."""
        self.curve = [dict(r) for r in state["curve"]]
        self.scalar_rows = [dict(r) for r in state["scalar_rows"]]
        self.extras = {k: [dict(r) for r in v] for k, v in state["extras"].items()}
        self.meta = dict(state["meta"])
        self._next_eval = dict(state["next_eval"])
        self._clock = dict(state["clock"])

    def start_curve(self, curve: str, every: int | None = None, origin_column: str | None = None) -> None:
        """Clock curve ``curve`` from the current meter count: points every ``every`` steps from here
        (default ``eval_every``); with ``origin_column``, each point records its steps since here in
        that column (the hybrid's ``ppo_steps``: PPO env steps since a candidate's hand-off)."""
        every = int(self.budget.eval_every if every is None else every)
        if every <= 0:
            raise ValueError(f"RunLog.start_curve: every={every} must be > 0")
        self._clock[curve] = (int(self.budget.meter.count), every, origin_column)
        self._next_eval.pop(curve, None)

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
        origin, every, column = self._clock.get(curve, (0, int(self.budget.eval_every), None))
        since = row["env_steps"] - origin
        if column is not None:
            row[column] = int(since)
        self._next_eval[curve] = origin + (since // every + 1) * every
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
            hint = "" if cfg else (" (the method declares no config keys; a method that takes arbitrary keys "
                                   "says so with Method(accepts_any_config=True))")
            raise KeyError(f"{method}: unknown config key {k!r}; allowed keys: {sorted(cfg)}{hint}")
        cfg[k] = v
    return cfg


TrainFn = Callable[[Any, Budget, int, dict, RunLog], TrainedPolicy]


def _no_config(task: Any) -> dict:
    """The default ``Method.default_config``: no config keys."""
    return {}


@dataclasses.dataclass(frozen=True)
class Method:
    """A registered method: its ``train`` and its defaults.

    ``default_config(task) -> dict`` gives the per-task defaults (appendix B);
    experiment overrides are merged on top. Keys not in the defaults are
    rejected (so typos fail before any compute), also when the defaults are
    empty, unless the method opts in with ``accepts_any_config=True``.
    A method with a ``config_model`` (an :class:`algorithms.config.MethodConfig`
    subclass) gets its defaults, value checks and docs from that model instead.
    """

    name: str
    train: TrainFn
    default_config: Callable[[Any], dict] = _no_config
    description: str = ""
    #: Numbers-changing version of the method implementation (hashed into run ids).
    version: str = "0"
    #: ``check(task, config)`` raises ``ValueError`` naming the bad field (value ranges, a task the
    #: method cannot run); called on every resolved config, so an experiment fails before any compute.
    #: If it returns a mapping, that is the resolved config (the hybrid embeds its EA and PPO configs).
    check: Callable[[Any, dict], Any] | None = None
    #: True: config keys not in ``default_config`` are passed through (the method reads what it
    #: knows); False (the default): they are refused before compute, naming the allowed keys.
    accepts_any_config: bool = False
    #: ``check_budget(task, config, budget)`` raises ``ValueError`` naming the numbers when a resolved
    #: config cannot run within a cell's budget (``budget``: the spec's mapping with ``env_steps``,
    #: ``eval_every``, ...); called when an experiment is validated, for every cell a profile runs.
    check_budget: Callable[[Any, dict, Mapping[str, Any]], Any] | None = None
    #: ``run_id_config(resolved config) -> dict``: the part of the resolved config the run id hashes;
    #: default (None): all of it. Lets a key that cannot change numbers stay out of the run id.
    run_id_config: Callable[[dict], dict] | None = None
    #: A typed config (:class:`algorithms.config.MethodConfig` subclass): its fields are the config keys,
    #: with types, per-task defaults, bounds and docs. When set, ``default_config`` is the model's
    #: ``defaults_for`` and every resolved config is validated by the model (then by ``check``, if any);
    #: ``locobench methods --config NAME`` prints its fields.
    config_model: Any = None

    def __post_init__(self) -> None:
        if self.config_model is not None and self.default_config is _no_config:
            object.__setattr__(self, "default_config", self.config_model.defaults_for)
    #: True: ``train`` restores ``log.checkpoint.restore()`` at its start and offers its state at its
    #: boundaries (``log.checkpoint.offer``), so a killed run resumes to the same numbers
    #: (algorithms/checkpoint.py); False: a killed run starts again from zero
    checkpoints: bool = False

    def resolve_config(self, task: Any, overrides: Mapping[str, Any] | None) -> dict:
        """The defaults for ``task`` with ``overrides`` merged on top, checked (the model, ``check``)."""
        if self.config_model is not None:
            cfg = self.config_model.resolve(task, overrides, label=f"method {self.name!r}")
        elif self.accepts_any_config:
            cfg = {**self.default_config(task), **dict(overrides or {})}
        else:
            cfg = merge_config(f"method {self.name!r}", self.default_config(task), overrides)
        if self.check is not None:
            out = self.check(task, cfg)
            if isinstance(out, Mapping):  # a composed method fills in its parts' resolved configs
                cfg = dict(out)
        return cfg

    def validate_budget(self, task: Any, config: dict, budget: Mapping[str, Any]) -> None:
        """Run ``check_budget`` (if any) on a resolved config and a cell's budget mapping."""
        if self.check_budget is not None:
            self.check_budget(task, config, budget)
