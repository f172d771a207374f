"""rliable statistics on normalised final returns: IQM/mean/median with stratified-bootstrap
CIs, probability of improvement, performance profiles, sample-efficiency curves.

Scores are normalised per task, ``(score - random) / (reference - random)``, with
the fixed numbers in ``bench/normalization/<version>.json``, so adding a method
never moves any earlier number. rliable's bootstrap draws from numpy's global
RNG; :func:`_seeded` seeds it for each call and restores it afterwards.
"""
from __future__ import annotations

import contextlib
import json
import warnings
from pathlib import Path
from typing import Callable, Iterator, Mapping, Sequence

import numpy as np
import pandas as pd
from rliable import library as rly
from rliable import metrics


def _arch_compat() -> None:
    """rliable 1.2 passes ``random_state=`` to arch's bootstraps, which arch >= 8 renamed ``seed=``
    (and arch 7 does not import under pandas 3). Swap in subclasses taking either name."""
    import arch
    import arch.bootstrap as arch_bs

    if int(arch.__version__.split(".")[0]) < 8 or getattr(rly, "_locobench_compat", False):
        return

    class StratifiedBootstrap(rly.StratifiedBootstrap):
        def __init__(self, *args, random_state=None, seed=None, task_bootstrap=False, **kwargs):
            arch_bs.IIDBootstrap.__init__(self, *args, seed=seed if seed is not None else random_state, **kwargs)
            self._args_shape = args[0].shape
            self._num_tasks = self._args_shape[1]
            self._parameters = [self._num_tasks, task_bootstrap]
            self._task_bootstrap = task_bootstrap
            self._strata_indices = self._get_strata_indices()

    class StratifiedIndependentBootstrap(rly.StratifiedIndependentBootstrap):
        def __init__(self, *args, random_state=None, seed=None, **kwargs):
            arch_bs.IndependentSamplesBootstrap.__init__(
                self, *args, seed=seed if seed is not None else random_state, **kwargs)
            self._args_shapes = [arg.shape for arg in args]
            self._kwargs_shapes = {key: val.shape for key, val in self._kwargs.items()}
            self._args_strata_indices = [self._get_strata_indices(sh) for sh in self._args_shapes]
            self._kwargs_strata_indices = {k: self._get_strata_indices(sh) for k, sh in self._kwargs_shapes.items()}

    rly.StratifiedBootstrap = StratifiedBootstrap
    rly.StratifiedIndependentBootstrap = StratifiedIndependentBootstrap
    rly._locobench_compat = True


_arch_compat()

NORMALIZATION_DIR = Path(__file__).resolve().parents[1] / "normalization"
DEFAULT_VERSION = "v1"
DEFAULT_REPS = 2000
DEFAULT_SEED = 0

AGGREGATES: dict[str, Callable[[np.ndarray], float]] = {
    "iqm": metrics.aggregate_iqm,
    "mean": metrics.aggregate_mean,
    "median": metrics.aggregate_median,
}


# -- normalisation --------------------------------------------------------
def load_normalization(version: str = DEFAULT_VERSION) -> dict[str, dict]:
    """``task -> {"random": float, "reference": float, ...}`` from ``normalization/<version>.json``."""
    path = NORMALIZATION_DIR / f"{version}.json"
    if not path.exists():
        have = sorted(p.stem for p in NORMALIZATION_DIR.glob("*.json"))
        raise FileNotFoundError(f"normalization version {version!r} not found; available: {have}")
    return json.loads(path.read_text())["tasks"]


class NormalizationMismatch(ValueError):
    """A normalisation entry computed for another version of its task."""


class NormalizationUnchecked(UserWarning):
    """A normalisation entry whose task version could not be compared (the task is not registered here)."""


def current_task_version(task: str) -> str | None:
    """``tasks.registry``'s version string of ``task`` (None if the task is not registered here).

    Only an unknown task gives None; any other failure of the registry propagates, since a None
    turns off :func:`check_normalization`'s version test.
    """
    from tasks.registry import TaskArgumentError, get_task

    try:
        spec = get_task(task)
    except TaskArgumentError:  # not a task of this installation: nothing to compare the entry with
        return None
    return str(spec.version)


def check_normalization(task: str, table: Mapping[str, dict]) -> str | None:
    """None if ``table``'s entry for ``task`` was computed for the task's current version, else why not.

    A task whose dynamics or reward changed (a new ``@version``) needs new constants (a new file).
    """
    entry = table.get(task)
    if entry is None:
        return f"task {task!r} has no normalization entry; tasks with one: {sorted(table)}"
    want, have = entry.get("task_version"), current_task_version(task)
    if want is not None and have is None:
        warnings.warn(f"normalization entry of {task!r} ({want!r}) not checked: the task is not registered "
                      "in this installation", NormalizationUnchecked, stacklevel=2)
    if want is not None and have is not None and want != have:
        return (f"normalization entry of {task!r} was computed for {want!r}, the registered task is {have!r}; "
                "add a new normalization version for it")
    return None


def normalize(scores: np.ndarray | float, task: str, table: Mapping[str, dict] | None = None) -> np.ndarray:
    """``(score - random) / (reference - random)`` for ``task``; refuses constants of another task version."""
    table = load_normalization() if table is None else table
    if task not in table:
        raise KeyError(f"task {task!r} has no normalization entry; tasks with one: {sorted(table)}")
    problem = check_normalization(task, table)
    if problem:
        raise NormalizationMismatch(problem)
    lo, hi = float(table[task]["random"]), float(table[task]["reference"])
    return (np.asarray(scores, dtype=float) - lo) / (hi - lo)


def random_policy_returns(task_name: str, episodes: int = 5, seed: int = 0) -> np.ndarray:
    """Returns of a uniform-random policy on ``task_name`` (tasks.registry), one per episode.

    Used to compute the ``random`` entries of the normalisation files; actions are
    ``env.action_space.sample()`` seeded with ``seed``, episodes seeded ``seed + i``.
    """
    from tasks.registry import get_task

    env = get_task(task_name).make_env(seed=seed)
    env.action_space.seed(seed)
    out = []
    try:
        for i in range(episodes):
            env.reset(seed=seed + i)
            total, done = 0.0, False
            while not done:
                _, r, term, trunc, _ = env.step(env.action_space.sample())
                total += float(r)
                done = term or trunc
            out.append(total)
    finally:
        env.close()
    return np.asarray(out)


# -- bootstrap helpers ----------------------------------------------------
@contextlib.contextmanager
def _seeded(seed: int) -> Iterator[None]:
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def interval_estimates(score_dict: Mapping[str, np.ndarray], metric_names: Sequence[str] = ("iqm", "mean", "median"),
                       reps: int = DEFAULT_REPS, seed: int = DEFAULT_SEED
                       ) -> pd.DataFrame:
    """Point estimates and 95% stratified-bootstrap CIs; ``score_dict``: label -> (runs x tasks).

    Returns one row per (label, metric) with columns ``value, ci_low, ci_high, n_runs, n_tasks,
    shown_as`` (``shown_as`` is "mean" for an IQM over fewer than 4 scores); no CI (NaN) from one score.
    """
    for m in metric_names:
        if m not in AGGREGATES:
            raise ValueError(f"metric {m!r} is not allowed; allowed values: {sorted(AGGREGATES)}")
    funcs = [AGGREGATES[m] for m in metric_names]

    def agg(x: np.ndarray) -> np.ndarray:
        return np.array([f(x) for f in funcs])

    rows = []
    for label, scores in score_dict.items():
        scores = np.asarray(scores, dtype=float)
        if scores.ndim != 2 or scores.shape[0] == 0:
            raise ValueError(f"scores of {label!r} have shape {scores.shape}; need (runs >= 1, tasks)")
        if scores.size < 2:  # no CI from one score
            point = agg(scores)
            ci = np.full((2, point.size), np.nan)
        else:
            with _seeded(seed):
                pe, ie = rly.get_interval_estimates({label: scores}, agg, reps=reps)
            point, ci = pe[label], ie[label]
        for i, m in enumerate(metric_names):
            rows.append({"label": label, "metric": m, "value": float(point[i]), "ci_low": float(ci[0, i]),
                         "ci_high": float(ci[1, i]), "n_runs": scores.shape[0], "n_tasks": scores.shape[1],
                         "shown_as": metric_name(scores.size, m)})
    return pd.DataFrame(rows)


def task_weights(per_task: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(scores, weights) of every score of every non-empty task, each task weighing 1 in total: a
    score of a task with ``n`` seeds weighs ``1 / (n_tasks * n)`` (the weights sum to 1)."""
    parts = [np.asarray(p, dtype=float).ravel() for p in per_task if np.size(p)]
    if not parts:
        return np.zeros(0), np.zeros(0)
    x = np.concatenate(parts)
    w = np.concatenate([np.full(p.size, 1.0 / (len(parts) * p.size)) for p in parts])
    return x, w


def weighted_trimmed_mean(x: np.ndarray, w: np.ndarray, cut: float = 0.25) -> float:
    """Mean of the middle ``1 - 2 cut`` of the weight mass of the distribution putting mass ``w`` on ``x``.

    Scores straddling a quartile count with the part of their weight inside it, so the
    interquartile mean (``cut=0.25``) of an equal-task-weight mixture is the same whether a task
    has 3 or 30 seeds with the same empirical distribution. With equal weights and a count
    divisible by 4 this is exactly ``scipy.stats.trim_mean(x, 0.25)`` (rliable's IQM).
    """
    x, w = np.asarray(x, dtype=float), np.asarray(w, dtype=float)
    order = np.argsort(x, kind="stable")
    x, w = x[order], w[order] / w.sum()
    hi_c = np.cumsum(w)
    lo_c = hi_c - w
    inside = np.clip(np.minimum(hi_c, 1.0 - cut) - np.maximum(lo_c, cut), 0.0, None)
    return float(np.dot(x, inside) / inside.sum())


#: Cumulative weight within this of 1/2 counts as exactly half (normalised float sums of equal weights miss
#: 0.5 by an ulp, e.g. 3 of 6 weights of 1/6): the median is then the mean of the two scores either side.
HALF_TOL = 1e-12


def weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    """The point with half the weight mass on either side (the mean of the two scores a split falls between)."""
    x, w = np.asarray(x, dtype=float), np.asarray(w, dtype=float)
    order = np.argsort(x, kind="stable")
    x, c = x[order], np.cumsum(w[order]) / w.sum()
    i = int(np.searchsorted(c, 0.5 - HALF_TOL))
    if abs(c[i] - 0.5) <= HALF_TOL and i + 1 < x.size:
        return float((x[i] + x[i + 1]) / 2)
    return float(x[i])


#: The aggregates over tasks with equal task weight: ``f(scores, weights)`` (see :func:`task_weights`).
WEIGHTED: dict[str, Callable[[np.ndarray, np.ndarray], float]] = {
    "iqm": weighted_trimmed_mean,
    "mean": lambda x, w: float(np.dot(x, w) / w.sum()),
    "median": weighted_median,
}

#: How the aggregate over tasks weighs them, as the leaderboard, report and figures state it.
AGGREGATE_RULE = ("tasks weighted equally: each task's seeds share weight 1/n_tasks (1/(n_tasks x n) each), "
                  "the IQM is the mean of the middle 50% of that weight; a 10-seed task counts as much as a 3-seed one")


def stratified_aggregate(per_task: Sequence[np.ndarray], metric: str = "iqm", reps: int = DEFAULT_REPS,
                         seed: int = DEFAULT_SEED) -> tuple[float, float, float, int]:
    """(value, ci_low, ci_high, n) of ``metric`` over tasks weighted equally, with a 95% stratified-
    bootstrap CI (each task's seeds resampled with replacement, its own count kept); ``n`` is the
    number of scores.

    Equal task weight (:data:`AGGREGATE_RULE`): every score of a task with ``n_t`` seeds weighs
    ``1 / (n_tasks * n_t)``, and the IQM is the weighted interquartile mean
    (:func:`weighted_trimmed_mean`: the mean of the middle half of the weight mass), the mean is
    the mean of per-task means, the median the weighted median. So a task run with more seeds
    does not outweigh the others (pooling the scores would let the quick profile's 10-seed double
    pendulum decide the aggregate), and no seed is dropped either, unlike subsampling to rliable's
    equal (runs x tasks) matrices. With equal seed counts divisible by 4 in total the IQM equals
    rliable's. No CI (NaN) for fewer than 2 scores.
    """
    if metric not in WEIGHTED:
        raise ValueError(f"metric {metric!r} is not allowed; allowed values: {sorted(WEIGHTED)}")
    f = WEIGHTED[metric]
    parts = [np.asarray(p, dtype=float).ravel() for p in per_task if np.size(p)]
    if not parts:
        raise ValueError("stratified_aggregate needs at least one score")
    x, w = task_weights(parts)
    value = float(f(x, w))
    if x.size < 2:
        return value, float("nan"), float("nan"), int(x.size)
    rng = np.random.default_rng(seed)
    boots = np.empty(reps)
    for i in range(reps):
        boots[i] = f(np.concatenate([p[rng.integers(0, p.size, p.size)] for p in parts]), w)
    lo, hi = np.percentile(boots, [2.5, 97.5])
    return value, float(lo), float(hi), int(x.size)


def stratified_profile(per_task: Sequence[np.ndarray], taus: np.ndarray, reps: int = DEFAULT_REPS,
                       seed: int = DEFAULT_SEED) -> tuple[np.ndarray, np.ndarray]:
    """Performance profile over every seed of every task: the mean over tasks of the fraction of a
    task's scores above each tau (rliable's definition), with a 95% stratified-bootstrap band.

    Tasks weigh equally (:data:`AGGREGATE_RULE`): each task's fraction counts once, whatever its
    seed count. Returns (points, (2, points)); equal to rliable's profile when seed counts are equal.
    """
    parts = [np.asarray(p, dtype=float).ravel() for p in per_task if np.size(p)]
    taus = np.asarray(taus, dtype=float)

    def prof(ps: list[np.ndarray]) -> np.ndarray:
        return np.mean([(p[:, None] > taus[None, :]).mean(axis=0) for p in ps], axis=0)

    point = prof(parts)
    if sum(p.size for p in parts) < 2:
        return point, np.full((2, taus.size), np.nan)
    rng = np.random.default_rng(seed)
    boots = np.array([prof([p[rng.integers(0, p.size, p.size)] for p in parts]) for _ in range(reps)])
    return point, np.percentile(boots, [2.5, 97.5], axis=0)


def metric_name(n: int, metric: str = "iqm") -> str:
    """What an "IQM" over ``n`` scores is: with fewer than 4 the 25% trim removes nothing, a mean."""
    return "mean" if metric == "iqm" and n < 4 else metric


def probability_of_improvement(x: np.ndarray, y: np.ndarray, reps: int = DEFAULT_REPS,
                               seed: int = DEFAULT_SEED) -> tuple[float, float, float]:
    """P(X > Y) averaged over tasks (ties count half) with a 95% bootstrap CI.

    ``x``, ``y``: (runs x tasks) arrays; runs may differ in number. Returns (value, low, high).
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    x = x.reshape(-1, 1) if x.ndim == 1 else x
    y = y.reshape(-1, 1) if y.ndim == 1 else y
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"x has {x.shape[1]} tasks and y {y.shape[1]}; they must match")
    if min(x.shape[0], y.shape[0]) < 1:
        raise ValueError("probability_of_improvement needs >= 1 run per side")
    with _seeded(seed):
        pe, ie = rly.get_interval_estimates({"xy": [x, y]}, metrics.probability_of_improvement, reps=reps)
    lo, hi = np.ravel(ie["xy"])[:2]
    return float(np.ravel(pe["xy"])[0]), float(lo), float(hi)


def performance_profile(score_dict: Mapping[str, np.ndarray], taus: np.ndarray, reps: int = DEFAULT_REPS,
                        seed: int = DEFAULT_SEED) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Fraction of runs with normalised score > tau, per label, with 95% CIs (rliable)."""
    with _seeded(seed):
        return rly.create_performance_profile(dict(score_dict), np.asarray(taus), reps=reps)


def sample_efficiency(curve_dict: Mapping[str, np.ndarray], reps: int = DEFAULT_REPS, seed: int = DEFAULT_SEED
                      ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """IQM of normalised return at each grid point: ``curve_dict`` label -> (runs x tasks x points).

    Returns (label -> (points,), label -> (2, points)).
    """
    def iqm_per_point(s: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_iqm(s[..., j]) for j in range(s.shape[-1])])

    with _seeded(seed):
        return rly.get_interval_estimates(dict(curve_dict), iqm_per_point, reps=reps)


# -- score matrices from the tidy tables ----------------------------------
def final_score_matrix(runs: pd.DataFrame, labels: Sequence[str], tasks: Sequence[str],
                       table: Mapping[str, dict] | None = None, normalized: bool = True
                       ) -> tuple[dict[str, np.ndarray], list[str]]:
    """label -> (runs x tasks) of (normalised) final returns, and notes on what was cut.

    rliable needs the same number of runs on every task; a label with uneven
    seed counts keeps its first ``min`` seeds per task (noted). Labels missing
    a task are left out (noted).
    """
    table = load_normalization() if (table is None and normalized) else table
    out, notes = {}, []
    for lab in labels:
        cols = []
        for t in tasks:
            v = runs[(runs.task == t) & (runs.label == lab)].sort_values("seed")["final_return_mean"].to_numpy(float)
            if normalized:
                v = normalize(v, t, table)
            cols.append(v)
        lengths = [len(c) for c in cols]
        if min(lengths) == 0:
            notes.append(f"{lab}: no runs on {[t for t, c in zip(tasks, cols) if len(c) == 0]}")
            continue
        n = min(lengths)
        if max(lengths) != n:
            notes.append(f"{lab}: uneven seeds per task {dict(zip(tasks, lengths))}; first {n} used")
        out[lab] = np.stack([c[:n] for c in cols], axis=1)
    return out, notes


def normalized_curve_matrix(tables, labels: Sequence[str], tasks: Sequence[str], n_points: int = 50,
                            table: Mapping[str, dict] | None = None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """A shared fraction-of-budget grid and label -> (runs x tasks x points) normalised curves.

    Tasks have different budgets, so the x axis is the fraction of each run's
    own budget (env steps / budget env steps), 0..1.
    """
    from bench.analysis.aggregate import interpolate

    table = load_normalization() if table is None else table
    frac = np.linspace(0.0, 1.0, n_points)
    out = {}
    for lab in labels:
        per_task = []
        for t in tasks:
            rs = tables.runs[(tables.runs.task == t) & (tables.runs.label == lab)].sort_values("seed")
            if rs.empty:
                break
            mats = []
            for r in rs.itertuples():
                budget = float(r.budget_env_steps or r.env_steps)
                cur = tables.curves[tables.curves.run_id == r.run_id]
                m = np.array(interpolate(cur, frac * budget).to_numpy(float)[0])
                # past the last evaluation the final policy stands
                last = np.where(np.isfinite(m))[0]
                if last.size:
                    m[last[-1] + 1:] = m[last[-1]]
                mats.append(normalize(m, t, table))
            per_task.append(np.stack(mats))
        else:
            n = min(m.shape[0] for m in per_task)
            out[lab] = np.stack([m[:n] for m in per_task], axis=1)
    return frac, out
