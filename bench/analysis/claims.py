"""The thesis-claims check: each claim of chapters 5-6 declared once (:data:`CLAIMS`), as data from
which its rule text, its summary and its decision come.

Verdicts are computed, never written in: ``reproduced``, ``not reproduced``,
``inconclusive`` (the reason names the missing evidence) or ``error`` (the claim's
code raised; ``locobench report`` then exits non-zero). The rules every claim applies:

- **Seeds.** A decided verdict needs at least :data:`MIN_SEEDS` (5) finished, in-budget
  seeds (or best-of-K groups) per side; the thesis averages 5 runs.
- **Budget actually trained.** A side's budget is the *smallest number of env steps any of
  its runs used* (the harness's meter), never the declared budget; a run stopped by its
  wall-clock limit is named and never counts as a full-budget run. "Reaches the maximum"
  is decided positively once reached, at any budget, but negatively only at the full
  thesis budget (appendix B, :func:`bench.analysis.thesis.thesis_budgets`); "in the long
  run" / "after training" claims need :data:`LONG_RUN_FRACTION` of it either way.
- **Difference.** "X beats Y" is decided when the 95% bootstrap CI of rliable's P(X > Y)
  excludes 0.5 *and* the two-sided Mann-Whitney U test agrees (p < :data:`ALPHA`), with its
  exact permutation p-value, mid-ranks for ties (:mod:`bench.analysis.exact`).
- **Alike.** "X and Y are alike" needs equivalence (TOST, two one-sided Welch t-tests,
  p < :data:`ALPHA`) within :data:`EQUIV_MARGIN` on normalised scores *and* every side at or
  above :data:`PERFORMANCE_FLOOR` (two methods that learned nothing are not "alike" in any
  sense the thesis meant); it is refuted only when the 95% CI of the difference lies
  outside the margin, never by a significant but negligible gap.
- **Steps to reach.** Each run's crossing of the level is an interval between two
  evaluations, a run that never reached is censored at its own last evaluation, and
  Gehan's generalised Wilcoxon test decides only pairs that are ordered whatever happened
  between evaluations, so neither a short budget nor a coarse evaluation interval can
  make a side look slower.
- **Best of K.** A best (or worst) hybrid candidate, chosen on validation episodes, is
  compared with the best (worst) of K plain PPO runs chosen the same way; without
  validation numbers the claim is inconclusive.
"""
from __future__ import annotations

import dataclasses
import json
import textwrap
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bench.analysis import exact, stats
from bench.analysis.aggregate import Tables, final_returns, pick_label
from bench.analysis.thesis import (
    DP,
    HUMANOID,
    QUAD,
    THESIS_TASKS,
    WALKER,
    max_return_of,
    thesis_budgets,
)

REPRODUCED, NOT_REPRODUCED, INCONCLUSIVE, ERROR = "reproduced", "not reproduced", "inconclusive", "error"
VERDICTS = (REPRODUCED, NOT_REPRODUCED, INCONCLUSIVE, ERROR)
#: Seeds per side for any decided verdict (the thesis averages 5 runs).
MIN_SEEDS = 5
#: Significance level of the exact test (difference), of Gehan's test and of TOST (equivalence).
ALPHA = 0.05
#: Equivalence margin on normalised scores ((score - random) / (reference - random), bench/normalization).
EQUIV_MARGIN = 0.1
#: "Alike" needs every side's mean normalised score at or above this: a tenth of the way from the
#: random policy to the reference. Below it both sides learned next to nothing.
PERFORMANCE_FLOOR = 0.1
#: "Far worse" (5.5): at least this gap in median normalised score, on top of a decided difference.
FAR_MARGIN = 0.2
#: Fraction of the theoretical maximum that counts as "reaching" it.
REACH_FRACTION = 0.95
#: "In the long run" / "after training" claims need this fraction of the thesis budget, either way.
LONG_RUN_FRACTION = 0.5
#: A run within this fraction of the full thesis budget counts as a full-budget run (unless stopped by
#: wall_s): a method that stops because its next whole generation or batch would not fit under-spends
#: by less (one EA generation is 0.16% of the double pendulum's budget, 0.0125% of the humanoid's).
FULL_BUDGET_TOLERANCE = 0.01
#: The thesis budgets (appendix B) the budget rules measure against.
THESIS_BUDGETS = thesis_budgets()
#: Sources of the humanoid contradiction, named on both of its claims.
HUMANOID_CONTRADICTION = ("the thesis contradicts itself on the humanoid: fig 5.10's caption (and 6.3) says the "
                          "hybrid 'does not appear to grant any extra performance over normal PPO', while 5.4 says "
                          "it 'achieved the best results' and 6.1 that it out-performed both other methods "
                          "across all environments; both statements are checked")


@dataclasses.dataclass
class Claim:
    """One claim's row in ``locobench claims`` and in the report."""

    claim: str
    source: str
    statistic: str
    rule: str = ""
    value: float = float("nan")
    ci_low: float = float("nan")
    ci_high: float = float("nan")
    test: str = ""
    p_value: float = float("nan")
    seeds: str = ""
    #: the env steps actually trained: the smallest meter count over the compared runs
    budget_env_steps: float = float("nan")
    budget_fraction: float = float("nan")
    #: the env steps per run this claim's budget rule needs (NaN: any budget)
    budget_needed: float = float("nan")
    verdict: str = INCONCLUSIVE
    reason: str = ""
    quote: str = ""


@dataclasses.dataclass
class Side:
    """One side of a comparison: its name, per-seed values, the env steps its runs actually
    trained (the smallest over them) and the runs that stopped on their wall-clock limit."""

    name: str
    values: np.ndarray
    budget: float = float("nan")
    short_stops: int = 0


# -- the declarations ---------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class SideSpec:
    """A side of a claim: a method (and policy variant) on the claim's task."""

    method: str
    variant: str | None = None
    name: str | None = None

    @property
    def title(self) -> str:
        return self.name or self.method + (f" {self.variant}" if self.variant else "")


@dataclasses.dataclass(frozen=True)
class ClaimSpec:
    """One thesis claim as data: what it says, where, which sides, and how it is decided.

    ``kind`` names the decision (:data:`KINDS`): ``reach`` (every side reaches the maximum),
    ``faster`` (the first side reaches it in fewer env steps), ``beats`` (the first side's final
    return is higher), ``best_of_k`` / ``far_worse`` (the best / worst hybrid candidate against the
    best / worst of K PPO runs), ``alike`` (all sides equivalent), ``no_gain`` (alike, or the first
    side decided worse), ``beats_all`` (the first side beats every other), and ``beats_everywhere``
    (``beats_all`` on every thesis task). ``need_fraction`` is the share of the thesis budget a
    decided verdict needs (0: any budget; for ``reach`` only a negative verdict needs the full one).
    """

    claim: str
    source: str
    quote: str
    kind: str
    task: str
    sides: tuple[SideSpec, ...]
    need_fraction: float = LONG_RUN_FRACTION
    margin: float | None = EQUIV_MARGIN
    note: str = ""

    def rule(self) -> str:
        return RULES[self.kind](self)

    def summary(self) -> str:
        """The claim, its thesis source and quote, and its evidence rule, in one paragraph."""
        return f"{self.source}: {self.claim} (\"{self.quote}\"). Evidence: {self.rule()}."


def _budget_text(spec: ClaimSpec) -> str:
    return (f">= {100 * spec.need_fraction:.0f}% of the thesis budget, counted in env steps actually trained"
            if spec.need_fraction > 0 else "any budget")


def _rule_difference(spec: ClaimSpec) -> str:
    eq = (f"; refuted by equivalence (TOST within {spec.margin} normalised, both sides >= {PERFORMANCE_FLOOR})"
          if spec.margin is not None else "")
    return (f">= {MIN_SEEDS} seeds per side; {_budget_text(spec)}; 95% bootstrap CI of P(X > Y) excludes 0.5 and "
            f"Mann-Whitney U p < {ALPHA} (permutation p-value: exact up to {exact.EXACT_LIMIT:,} splits, "
            f"else Monte Carlo, as the test column says){eq}")


def _rule_alike(spec: ClaimSpec) -> str:
    return (f">= {MIN_SEEDS} seeds per side; {_budget_text(spec)}; every side's mean normalised score >= "
            f"{PERFORMANCE_FLOOR} and every pair TOST-equivalent within {spec.margin} (p < {ALPHA}); refuted only "
            f"when a pair's Welch CI of the difference (95%, Bonferroni over the pairs) lies outside "
            f"+-{spec.margin}")


RULES: dict[str, Callable[[ClaimSpec], str]] = {
    "reach": lambda s: (f">= {MIN_SEEDS} seeds each; reached (95% CI of mean final / max_return >= {REACH_FRACTION}) "
                        "at any budget; not reached only at the full thesis budget, counted in env steps actually "
                        "trained, with no run stopped early"),
    "faster": lambda s: (f">= {MIN_SEEDS} seeds each; steps to {REACH_FRACTION:.0%} of max_return as intervals "
                         "between evaluations, a run that never reached censored at its own last evaluation; "
                         "every run read on one grid of the coarsest evaluation interval; Gehan's generalised "
                         f"Wilcoxon, permutation p < {ALPHA}, and the 95% bootstrap CI of P(first side reaches "
                         "first) excludes 0.5; decided at any budget"),
    "beats": _rule_difference,
    "best_of_k": lambda s: ("the best hybrid candidate (by final validation return) against the best of K plain PPO "
                            "runs chosen the same way, K = the hybrid's candidates, at equal PPO steps; "
                            + _rule_difference(s).replace("per side", "per side (best-of-K groups)")),
    "far_worse": lambda s: ("the worst hybrid candidate (by final validation return) against the worst of K plain "
                            "PPO runs chosen the same way, at equal PPO steps; "
                            + _rule_difference(s).replace("per side", "per side (worst-of-K groups)")
                            + f"; far: median gap >= {FAR_MARGIN} normalised"),
    "alike": _rule_alike,
    "no_gain": lambda s: _rule_alike(s) + "; the hybrid decided worse also counts",
    "beats_all": lambda s: _rule_difference(s) + ", against each other side; reproduced when it beats every one",
    "beats_everywhere": lambda s: _rule_difference(s) + ", on every thesis task; reproduced when it wins on all four",
}


# -- decisions (pure functions of the evidence; the test table drives these) ------------------
def mann_whitney(x: np.ndarray, y: np.ndarray) -> exact.TestResult:
    """Two-sided Mann-Whitney U test with its exact permutation p-value (mid-ranks for ties)."""
    return exact.mann_whitney(x, y)


def tost(x: np.ndarray, y: np.ndarray, margin: float) -> float:
    """TOST p-value for |mean(x) - mean(y)| < ``margin`` (two one-sided Welch t-tests; the larger p)."""
    from scipy.stats import t as t_dist

    x, y = np.asarray(x, float), np.asarray(y, float)
    d, se, df = _welch(x, y)
    if se == 0.0:
        return 0.0 if abs(d) < margin else 1.0
    p_low = 1.0 - t_dist.cdf((d + margin) / se, df)  # H0: d <= -margin
    p_high = t_dist.cdf((d - margin) / se, df)  # H0: d >= +margin
    return float(max(p_low, p_high))


def _welch(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """(mean difference, its standard error, Welch's degrees of freedom)."""
    d = float(x.mean() - y.mean())
    vx, vy = x.var(ddof=1) / x.size, y.var(ddof=1) / y.size
    se = float(np.sqrt(vx + vy))
    df = (vx + vy) ** 2 / (vx ** 2 / (x.size - 1) + vy ** 2 / (y.size - 1)) if se > 0 else float("inf")
    return d, se, float(df)


def difference_ci(x: np.ndarray, y: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """Welch's ``level`` CI of mean(x) - mean(y)."""
    from scipy.stats import t as t_dist

    d, se, df = _welch(np.asarray(x, float), np.asarray(y, float))
    if se == 0.0:
        return d, d
    h = float(t_dist.ppf(0.5 + level / 2, df)) * se
    return d - h, d + h


def _evidence_gaps(c: Claim, sides: list[Side], need_fraction: float, thesis_budget: float | None,
                   stops_are_gaps: bool = True) -> list[str]:
    """Missing seeds and budget, as reasons (empty: enough evidence); fills ``c.seeds`` and budgets.

    The budget is the env steps actually trained: the smallest over every compared run. A run stopped
    by its wall-clock limit trained what the host allowed, so it blocks a decided verdict (unless
    ``stops_are_gaps`` is False, where the caller only notes it); the note is left in ``c.reason``."""
    c.seeds = ", ".join(f"{s.name} {s.values.size}" for s in sides)
    gaps = [f"{s.name} has {s.values.size} finished in-budget seed(s), needs >= {MIN_SEEDS}"
            for s in sides if s.values.size < MIN_SEEDS]
    budgets = [s.budget for s in sides if np.isfinite(s.budget)]
    if budgets:
        c.budget_env_steps = float(min(budgets))
        if thesis_budget:
            c.budget_fraction = c.budget_env_steps / thesis_budget
    if need_fraction > 0 and thesis_budget:
        c.budget_needed = need_fraction * thesis_budget
    if need_fraction > 0:
        if not np.isfinite(c.budget_fraction):
            gaps.append("no thesis budget known for this task")
        elif c.budget_fraction < need_fraction:
            gaps.append(f"trained {c.budget_env_steps:,.0f} env steps = {100 * c.budget_fraction:.3g}% of the "
                        f"thesis's {thesis_budget:,.0f}; this claim needs >= {100 * need_fraction:.0f}% "
                        f"({need_fraction * thesis_budget:,.0f} env steps per run: the 'thesis' profile, "
                        "`locobench plan thesis --profile thesis` for its cost)")
    stops = [f"{s.short_stops} {s.name} run(s) stopped by their wall-clock limit (wall_s), not full-budget runs"
             for s in sides if s.short_stops]
    if stops_are_gaps and stops:
        gaps.append("a verdict on runs cut by a wall-clock limit would depend on the host's speed")
    c.reason = "; ".join(stops)
    return gaps


def _join(*parts: str) -> str:
    return "; ".join(p for p in parts if p)


def _floor_problem(sides: list[Side], floor: float | None) -> str:
    """Why equivalence may not be read (a side below the performance floor), or ''."""
    if floor is None:
        return ""
    low = [f"{s.name} {s.values.mean():.3f}" for s in sides if s.values.size and s.values.mean() < floor]
    return (f"mean normalised score below the floor {floor} ({', '.join(low)}): equivalence at a level where "
            "nothing was learned is not read") if low else ""


def decide_difference(c: Claim, x: Side, y: Side, need_fraction: float, thesis_budget: float | None,
                      reps: int, seed: int, margin: float | None = None,
                      floor: float | None = PERFORMANCE_FLOOR) -> Claim:
    """Verdict of "x beats y": CI of P(x > y) excludes 0.5 and the exact Mann-Whitney test agrees ->
    decided; otherwise, with ``margin``, TOST equivalence (both sides at or above ``floor``) refutes
    it; else inconclusive."""
    gaps = _evidence_gaps(c, [x, y], need_fraction, thesis_budget)
    stops = c.reason
    if x.values.size == 0 or y.values.size == 0:
        c.reason = _join(*gaps, stops)
        return c
    c.value, c.ci_low, c.ci_high = stats.probability_of_improvement(x.values, y.values, reps=reps, seed=seed)
    if min(x.values.size, y.values.size) < 2:  # no CI from one seed a side
        c.ci_low = c.ci_high = float("nan")
    mw = mann_whitney(x.values, y.values)
    c.test, c.p_value = mw.method, mw.p_value
    excl = c.ci_low > 0.5 or c.ci_high < 0.5
    stat = f"P({x.name} > {y.name}) {c.value:.2f} [{c.ci_low:.2f}, {c.ci_high:.2f}], MWU p = {c.p_value:.3g}"
    if gaps:
        c.reason = _join(*gaps, stops) + f" ({stat})"
        return c
    if excl and c.p_value < ALPHA:
        better = c.ci_low > 0.5
        c.verdict = REPRODUCED if better else NOT_REPRODUCED
        c.reason = _join(f"{stat}: {x.name} {'better' if better else 'worse'}", stops)
        return c
    why = "the CI contains 0.5" if not excl else f"the CI excludes 0.5 but MWU p >= {ALPHA}"
    if margin is not None and min(x.values.size, y.values.size) >= 2:
        p_eq = tost(x.values, y.values, margin)
        low = _floor_problem([x, y], floor)
        if p_eq < ALPHA and not low:
            c.verdict = NOT_REPRODUCED
            c.reason = _join(f"{stat}; equivalent within {margin} (TOST p = {p_eq:.3g}): no advantage", stops)
            return c
        why += f", and not shown equivalent within {margin} (TOST p = {p_eq:.3g}" + (f"; {low}" if low else "") + ")"
    c.reason = _join(f"{stat}: undecided, {why}", stops)
    return c


def decide_alike(c: Claim, sides: list[Side], need_fraction: float, thesis_budget: float | None,
                 reps: int, seed: int, margin: float = EQUIV_MARGIN, floor: float = PERFORMANCE_FLOOR) -> Claim:
    """Verdict of "these are alike" on normalised scores: every side at or above ``floor`` and every
    pair TOST-equivalent within ``margin`` -> reproduced; a pair whose 95% CI of the difference lies
    outside the margin -> not reproduced; else inconclusive."""
    gaps = _evidence_gaps(c, sides, need_fraction, thesis_budget)
    stops = c.reason
    if any(s.values.size == 0 for s in sides):
        c.reason = _join(*gaps, stops)
        return c
    c.test = (f"TOST (two one-sided Welch t-tests), margin {margin} normalised, floor {floor}; "
              "refutation: Welch CI of the difference (95%, Bonferroni over pairs) outside the margin")
    notes, p_eq_all, apart = [], [], []
    n_pairs = len(sides) * (len(sides) - 1) // 2
    level = 1 - (1 - 0.95) / max(1, n_pairs)  # Bonferroni: a refutation on any pair keeps 5% overall
    for i, a in enumerate(sides):
        for b in sides[i + 1:]:
            p, lo, hi = stats.probability_of_improvement(a.values, b.values, reps=reps, seed=seed)
            enough = min(a.values.size, b.values.size) >= 2
            p_eq = tost(a.values, b.values, margin) if enough else 1.0
            d_lo, d_hi = difference_ci(a.values, b.values, level) if enough else (float("nan"), float("nan"))
            p_eq_all.append(p_eq)
            if enough and (d_lo > margin or d_hi < -margin):
                apart.append(f"{a.name} vs {b.name}")
            notes.append(f"{a.name}-{b.name}: mean diff {a.values.mean() - b.values.mean():+.3f} "
                         f"[{d_lo:+.3f}, {d_hi:+.3f}], TOST p {p_eq:.3g}, P(>) {p:.2f} [{lo:.2f}, {hi:.2f}]")
            if not np.isfinite(c.value) or abs(p - 0.5) > abs(c.value - 0.5):
                c.value, c.ci_low, c.ci_high = p, lo, hi
    c.p_value = max(p_eq_all)
    low = _floor_problem(sides, floor)
    detail = "; ".join(notes)
    if gaps:
        c.reason = _join(*gaps, stops) + f" ({detail})"
    elif apart:
        c.verdict = NOT_REPRODUCED
        c.reason = _join(f"the {100 * level:.3g}% CI of the difference lies outside +-{margin} for " + ", ".join(apart),
                         detail, stops)
    elif c.p_value < ALPHA and not low:
        c.verdict, c.reason = REPRODUCED, _join(f"every pair equivalent within {margin}", detail, stops)
    else:
        c.reason = _join("undecided: " + (low or f"not shown equivalent within {margin}, and no difference CI "
                                                 "outside the margin"), detail, stops)
    return c


# -- data -------------------------------------------------------------------------------------
def _runs_of(tables: Tables, task: str, label: str | None) -> pd.DataFrame:
    r = tables.runs
    return r[(r.task == task) & (r.label == label)].sort_values("seed") if label is not None else r.iloc[0:0]


def steps_trained(runs: pd.DataFrame) -> float:
    """The smallest number of env steps any of ``runs`` actually trained (the meter's count; for records
    without it, the last evaluation's env steps), NaN for no runs. Never the declared budget."""
    col = "steps_used" if "steps_used" in runs.columns else "env_steps"
    v = pd.to_numeric(runs[col], errors="coerce")
    if col == "steps_used":
        v = v.fillna(pd.to_numeric(runs["env_steps"], errors="coerce"))
    return float(v.min()) if v.notna().any() else float("nan")


def wall_stops(runs: pd.DataFrame) -> int:
    """How many of ``runs`` were stopped by their wall-clock limit."""
    return int((runs["stopped_by"] == "wall_s").sum()) if "stopped_by" in runs.columns else 0


def _side(tables: Tables, task: str, s: SideSpec, normalized: bool = False) -> Side:
    """The finished, in-budget seeds of ``s`` on ``task`` (final returns; normalised if asked)."""
    label = pick_label(tables.runs, task, s.method, s.variant)
    if label is None:
        return Side(s.title, np.zeros(0))
    v = final_returns(tables.runs, task, label)
    if normalized:
        v = stats.normalize(v, task)
    runs = _runs_of(tables, task, label)
    return Side(s.title, v, steps_trained(runs), wall_stops(runs))


def _budget(budgets: Mapping[str, float] | None, task: str) -> float | None:
    return (budgets or THESIS_BUDGETS).get(task)


def _no_data(c: Claim, sides: list[Side], task: str, tables: Tables) -> bool:
    """Name the sides with no finished in-budget runs at all (inconclusive), and why the spec's
    other runs on ``task`` were not scored."""
    empty = [s.name for s in sides if s.values.size == 0]
    if empty:
        c.seeds = ", ".join(f"{s.name} {s.values.size}" for s in sides)
        c.reason = f"no finished in-budget {' or '.join(empty)} runs on {task}"
        ex = tables.excluded[tables.excluded.task == task] if not tables.excluded.empty else tables.excluded
        if len(ex):
            kinds = ex.reason.astype(str).str.split(":").str[0].value_counts()
            c.reason += " (runs of the spec on this task not scored: " + ", ".join(
                f"{n} {k}" for k, n in kinds.items()) + ")"
    return bool(empty)


def _new(spec: ClaimSpec, statistic: str) -> Claim:
    return Claim(spec.claim, spec.source, statistic, rule=spec.rule(), quote=spec.quote)


# -- reach and speed on the double pendulum ---------------------------------------------------
def _reach(spec: ClaimSpec, tables: Tables, reps: int, seed: int, budgets: Mapping[str, float] | None) -> Claim:
    c = _new(spec, f"min over {', '.join(s.title for s in spec.sides)} of mean final return / max_return "
                   f"(reached: CI >= {REACH_FRACTION})")
    sides = [_side(tables, spec.task, s) for s in spec.sides]
    if _no_data(c, sides, spec.task, tables):
        return c
    mr = max_return_of(tables, spec.task)
    if mr is None:
        c.reason = f"no max_return known for {spec.task}"
        return c
    gaps = _evidence_gaps(c, sides, 0.0, _budget(budgets, spec.task), stops_are_gaps=False)
    stops = c.reason
    est = {s.name: stats.interval_estimates({s.name: (s.values / mr)[:, None]}, ("mean",), reps=reps,
                                            seed=seed).iloc[0] for s in sides}
    worst = min(est.values(), key=lambda e: e.value)
    c.value, c.ci_low, c.ci_high = worst.value, worst.ci_low, worst.ci_high
    c.test = "95% stratified-bootstrap CI of the mean (rliable)"
    detail = ", ".join(f"{m} {e.value:.3f} [{e.ci_low:.3f}, {e.ci_high:.3f}]" for m, e in est.items())
    full = (np.isfinite(c.budget_fraction) and c.budget_fraction >= 1.0 - FULL_BUDGET_TOLERANCE
            and not any(s.short_stops for s in sides))
    if gaps:
        c.reason = _join(*gaps, stops) + f" ({detail})"
    elif all(e.ci_low >= REACH_FRACTION for e in est.values()):
        c.verdict, c.reason = REPRODUCED, _join(f"both reached: {detail}", stops)
    elif any(e.ci_high < REACH_FRACTION for e in est.values()):
        if full:
            c.verdict, c.reason = NOT_REPRODUCED, f"not reached at the full budget: {detail}"
        else:
            c.budget_needed = _budget(budgets, spec.task) or float("nan")
            c.reason = _join(f"not reached yet ({detail}), but after {100 * c.budget_fraction:.3g}% of the thesis "
                             "budget trained; 'not reached' needs the full budget", stops)
    else:
        c.reason = _join(f"undecided: a CI straddles {REACH_FRACTION}: {detail}", stops)
    return c


@dataclasses.dataclass
class Crossing:
    """Where one run's curve first reached a level: somewhere in ``(lo, hi]`` env steps (``hi`` inf:
    never, censored at ``lo``, its last evaluation), and the linear interpolation between the two."""

    lo: float
    hi: float
    estimate: float


def crossing(g: pd.DataFrame, level: float) -> Crossing:
    """The crossing of ``level`` by one run's curve (rows with ``env_steps``, ``return_mean``)."""
    g = g.sort_values("env_steps")
    s, r = g.env_steps.to_numpy(float), g.return_mean.to_numpy(float)
    hit = np.flatnonzero(r >= level)
    if hit.size == 0:
        return Crossing(float(s[-1]) if s.size else 0.0, float("inf"), float("inf"))
    k = int(hit[0])
    if k == 0:
        return Crossing(0.0, float(s[0]), float(s[0]))
    s0, s1, r0, r1 = s[k - 1], s[k], r[k - 1], r[k]
    return Crossing(float(s0), float(s1), float(s0 + (level - r0) / (r1 - r0) * (s1 - s0)))


def common_step(curves: pd.DataFrame, run_ids: list[str]) -> float:
    """The coarsest evaluation interval among ``run_ids``: the largest of each run's median spacing."""
    gaps = [float(np.median(np.diff(np.sort(g.env_steps.to_numpy(float)))))
            for _, g in curves[curves.run_id.isin(run_ids)].groupby("run_id") if len(g) > 1]
    return max(gaps) if gaps else 0.0


def on_grid(g: pd.DataFrame, step: float) -> pd.DataFrame:
    """One run's curve read at 0, step, 2 step, ... up to its last evaluation (linear interpolation), so
    that every run has as many chances to cross a level however often it was evaluated."""
    g = g.sort_values("env_steps")
    x, y = g.env_steps.to_numpy(float), g.return_mean.to_numpy(float)
    if step <= 0 or x.size < 2:
        return g[["env_steps", "return_mean"]]
    grid = np.arange(0.0, x[-1] + 0.5 * step, step)
    grid = grid[(grid >= x[0]) & (grid <= x[-1])]
    return pd.DataFrame({"env_steps": grid, "return_mean": np.interp(grid, x, y)})


def _crossings(tables: Tables, runs: pd.DataFrame, level: float, step: float) -> list[Crossing]:
    """Each run's crossing of ``level`` read on the common grid of spacing ``step``."""
    cur = tables.curves[(tables.curves.curve == "main") & tables.curves.run_id.isin(runs.run_id)]
    by = dict(tuple(cur.groupby("run_id")))
    out = []
    for r in runs.run_id:
        if r not in by:
            out.append(Crossing(0.0, float("inf"), float("inf")))
            continue
        c = crossing(on_grid(by[r], step), level)
        own = crossing(by[r], level)
        # a run that reached at none of its own evaluations is censored at its last one (what it trained)
        out.append(own if not np.isfinite(own.hi) else c)
    return out


def reach_first_probability(x: list[Crossing], y: list[Crossing], reps: int, seed: int
                            ) -> tuple[float, float, float, int]:
    """P(x reaches first): pairs surely ordered count 1 or 0, undecided pairs 1/2; a 95% bootstrap CI
    (runs of each side resampled independently, seeded); and the number of undecided pairs."""
    u = exact.earlier_matrix([c.lo for c in x], [c.hi for c in x], [c.lo for c in y], [c.hi for c in y])
    value = float((u.mean() + 1) / 2)
    rng = np.random.default_rng(seed)
    boots = np.empty(reps)
    for i in range(reps):
        ix, iy = rng.integers(0, len(x), len(x)), rng.integers(0, len(y), len(y))
        boots[i] = (u[np.ix_(ix, iy)].mean() + 1) / 2
    lo, hi = np.percentile(boots, [2.5, 97.5])
    return value, float(lo), float(hi), int((u == 0).sum())


def _faster(spec: ClaimSpec, tables: Tables, reps: int, seed: int, budgets: Mapping[str, float] | None) -> Claim:
    a, b = spec.sides
    c = _new(spec, f"P({a.title} reaches {REACH_FRACTION:.0%} of max_return in fewer env steps than {b.title})")
    sides = [_side(tables, spec.task, s) for s in spec.sides]
    if _no_data(c, sides, spec.task, tables):
        return c
    mr = max_return_of(tables, spec.task)
    if mr is None:
        c.reason = f"no max_return known for {spec.task}"
        return c
    side_runs = [_runs_of(tables, spec.task, pick_label(tables.runs, spec.task, s.method, s.variant))
                 for s in spec.sides]
    step = common_step(tables.curves[tables.curves.curve == "main"], [r for rs in side_runs for r in rs.run_id])
    cross = [_crossings(tables, rs, REACH_FRACTION * mr, step) for rs in side_runs]
    gaps = _evidence_gaps(c, sides, 0.0, _budget(budgets, spec.task))
    stops = c.reason
    c.value, c.ci_low, c.ci_high, undecided = reach_first_probability(cross[0], cross[1], reps, seed)
    g = exact.gehan([x.lo for x in cross[0]], [x.hi for x in cross[0]], [x.lo for x in cross[1]],
                    [x.hi for x in cross[1]])
    c.test, c.p_value = g.method, g.p_value
    bound = max([x.hi - x.lo for xs in cross for x in xs if np.isfinite(x.hi)] or [0.0])

    def fmt(xs: list[Crossing]) -> str:
        return "/".join(f"never (censored at {x.lo:,.0f})" if not np.isfinite(x.hi) else f"{x.estimate:,.0f}"
                        for x in xs)

    stat = (f"P({a.title} first) {c.value:.2f} [{c.ci_low:.2f}, {c.ci_high:.2f}], Gehan p = {c.p_value:.3g}, "
            f"{undecided} of {len(cross[0]) * len(cross[1])} pairs undecided; steps to reach, every run read on "
            f"one grid of {step:,.0f} env steps (the coarsest evaluation interval) and interpolated between grid "
            f"points, read-out error <= {bound:,.0f} env steps: {a.title} {fmt(cross[0])}, {b.title} "
            f"{fmt(cross[1])}")
    excl = c.ci_low > 0.5 or c.ci_high < 0.5
    if gaps:
        c.reason = _join(*gaps, stops) + f" ({stat})"
    elif excl and c.p_value < ALPHA:
        first = c.ci_low > 0.5
        c.verdict = REPRODUCED if first else NOT_REPRODUCED
        c.reason = _join(f"{stat}: {a.title if first else b.title} reaches first", stops)
    else:
        why = "the CI contains 0.5" if not excl else f"Gehan p >= {ALPHA}"
        c.reason = _join(f"{stat}: undecided, {why}", stops)
    return c


# -- final returns ----------------------------------------------------------------------------
def _beats(spec: ClaimSpec, tables: Tables, reps: int, seed: int, budgets: Mapping[str, float] | None) -> Claim:
    a, b = spec.sides
    c = _new(spec, f"P({a.title} > {b.title}) of normalised final return on {spec.task.split('/')[-1]}")
    x, y = (_side(tables, spec.task, s, normalized=True) for s in spec.sides)
    if _no_data(c, [x, y], spec.task, tables):
        return c
    return decide_difference(c, x, y, spec.need_fraction, _budget(budgets, spec.task), reps, seed, margin=spec.margin)


def _alike(spec: ClaimSpec, tables: Tables, reps: int, seed: int, budgets: Mapping[str, float] | None) -> Claim:
    names = ", ".join(s.title for s in spec.sides)
    c = _new(spec, f"max |P(X > Y) - 0.5| over pairs of {names}; TOST p (largest over pairs)")
    sides = [_side(tables, spec.task, s, normalized=True) for s in spec.sides]
    if _no_data(c, sides, spec.task, tables):
        return c
    return decide_alike(c, sides, spec.need_fraction, _budget(budgets, spec.task), reps, seed, margin=spec.margin)


def _no_gain(spec: ClaimSpec, tables: Tables, reps: int, seed: int, budgets: Mapping[str, float] | None) -> Claim:
    """Alike, or the first side decided worse (by the difference rule, or by a CI below -margin)."""
    c = _alike(spec, tables, reps, seed, budgets)
    if c.verdict == NOT_REPRODUCED:
        x, y = (_side(tables, spec.task, s, normalized=True) for s in spec.sides)
        _, d_hi = difference_ci(x.values, y.values)
        if d_hi < -spec.margin:
            c.verdict = REPRODUCED
            c.reason = f"{x.name} is decided worse than {y.name}: it adds nothing; " + c.reason
    elif c.verdict == INCONCLUSIVE and not c.reason.startswith("no finished"):
        sub = _new(spec, c.statistic)
        x, y = (_side(tables, spec.task, s, normalized=True) for s in spec.sides)
        decide_difference(sub, x, y, spec.need_fraction, _budget(budgets, spec.task), reps, seed)
        if sub.verdict == NOT_REPRODUCED:
            c.verdict, c.reason = REPRODUCED, f"{x.name} is decided worse than {y.name}: it adds nothing; " + sub.reason
    if spec.note:
        c.reason = f"{c.reason}. Note: {spec.note}"
    return c


def _beats_all(spec: ClaimSpec, tables: Tables, reps: int, seed: int, budgets: Mapping[str, float] | None,
               task: str | None = None) -> Claim:
    """The first side against each other side on ``task``; reproduced only if it beats every one."""
    task = task or spec.task
    first, others = spec.sides[0], spec.sides[1:]
    c = _new(spec, f"min over {', '.join(o.title for o in others)} of P({first.title} > X)")
    h = _side(tables, task, first, normalized=True)
    parts, verdicts, seeds = [], [], []
    for o in others:
        sub = _new(spec, c.statistic)
        y = _side(tables, task, o, normalized=True)
        if _no_data(sub, [h, y], task, tables):
            verdicts.append(INCONCLUSIVE)
        else:
            decide_difference(sub, h, y, spec.need_fraction, _budget(budgets, task), reps, seed, margin=spec.margin)
            verdicts.append(sub.verdict)
            if not np.isfinite(c.value) or sub.value < c.value:
                c.value, c.ci_low, c.ci_high, c.p_value, c.test = sub.value, sub.ci_low, sub.ci_high, sub.p_value, sub.test
            if not c.budget_env_steps <= sub.budget_env_steps:
                c.budget_env_steps, c.budget_fraction = sub.budget_env_steps, sub.budget_fraction
            c.budget_needed = sub.budget_needed
        seeds.append(sub.seeds)
        parts.append(f"vs {o.title} on {task.split('/')[-1]}: [{sub.verdict}] {sub.reason}")
    c.seeds = "; ".join(s for s in seeds if s)
    c.verdict = (NOT_REPRODUCED if NOT_REPRODUCED in verdicts else
                 REPRODUCED if verdicts and all(v == REPRODUCED for v in verdicts) else INCONCLUSIVE)
    c.reason = " | ".join(parts) + (f". Note: {spec.note}" if spec.note else "")
    return c


def _beats_everywhere(spec: ClaimSpec, tables: Tables, reps: int, seed: int,
                      budgets: Mapping[str, float] | None) -> Claim:
    tasks = [t for t in THESIS_TASKS if (tables.runs.task == t).any()] or [spec.task]
    c = _new(spec, f"min over tasks of P({spec.sides[0].title} > {spec.sides[1].title})")
    parts, verdicts = [], []
    for t in tasks:
        sub = _beats_all(spec, tables, reps, seed, budgets, task=t)
        verdicts.append(sub.verdict)
        parts.append(sub.reason)
        if np.isfinite(sub.value) and (not np.isfinite(c.value) or sub.value < c.value):
            c.value, c.ci_low, c.ci_high, c.p_value, c.test = sub.value, sub.ci_low, sub.ci_high, sub.p_value, sub.test
        if np.isfinite(sub.budget_fraction) and not (c.budget_fraction <= sub.budget_fraction):
            c.budget_env_steps, c.budget_fraction, c.budget_needed = (sub.budget_env_steps, sub.budget_fraction,
                                                                      sub.budget_needed)
        c.seeds = "; ".join(x for x in (c.seeds, f"{t.split('/')[-1]}: {sub.seeds}") if x)
    c.verdict = (NOT_REPRODUCED if NOT_REPRODUCED in verdicts else
                 REPRODUCED if len(tasks) == len(THESIS_TASKS) and all(v == REPRODUCED for v in verdicts)
                 else INCONCLUSIVE)
    missing = [t for t in THESIS_TASKS if t not in tasks]
    c.reason = " | ".join(parts) + (f" | no runs on {missing}" if missing else "")
    return c


# -- hybrid candidates against plain PPO, best of K against best of K ---------------------------
def _run_validation(run_dir: str) -> float:
    """A run's final validation return (status.json ``final_validation_mean``), NaN when not recorded."""
    try:
        v = json.loads((Path(run_dir) / "status.json").read_text()).get("final_validation_mean")
    except (OSError, ValueError):
        return float("nan")
    return float(v) if v is not None else float("nan")


def _validation_choice(tables: Tables, which: str) -> dict[str, str]:
    """run_id -> candidate curve with the best (or worst) final validation return (extras candidates)."""
    ca = tables.candidates
    if ca is None or ca.empty or "final_validation" not in ca.columns or "curve" not in ca.columns:
        return {}
    ca = ca.assign(v=pd.to_numeric(ca.final_validation, errors="coerce")).dropna(subset=["v"])
    out = {}
    for rid, g in ca.groupby("run_id"):
        row = g.loc[g.v.idxmax()] if which == "best" else g.loc[g.v.idxmin()]
        out[rid] = str(row.curve)
    return out


#: Selection happens at the end of each candidate's PPO phase and of each PPO run (their final
#: validation); reading both at equal PPO steps is like with like only when that point lies within
#: this fraction of every compared run's end.
SELECTION_TOLERANCE = 0.05


def candidate_scores(tables: Tables, task: str, which: str = "best") -> tuple[Side, Side, str]:
    """(per hybrid seed the best/worst candidate's return, per matching group of plain PPO runs the
    best/worst run's return, how they were compared).

    Like with like: each hybrid run's candidate is chosen on its validation episodes (extras
    ``candidates``: ``final_validation``, disjoint from the evaluation seeds) out of its own K
    candidates; for each hybrid run (seed order) the next K plain PPO runs (seed order) form its
    group, and in each group the run is chosen the same way, on its final validation return
    (status.json ``final_validation_mean``). Both are read at the same PPO step count when the
    candidate curves carry ``ppo_steps`` (the largest every candidate and every PPO run reached),
    else at their final returns; since both were chosen at their ends, that step count must lie
    within :data:`SELECTION_TOLERANCE` of every compared run's end. Missing validation numbers, or
    ends too far apart, leave the sides empty (the claim is then inconclusive, and ``how`` says why).
    """
    choose = np.argmax if which == "best" else np.argmin
    chosen = _validation_choice(tables, which)
    ppo_runs = _runs_of(tables, task, pick_label(tables.runs, task, "ppo"))
    hy_runs = _runs_of(tables, task, pick_label(tables.runs, task, "hybrid"))
    cur = tables.curves[tables.curves.run_id.isin(hy_runs.run_id) & tables.curves.curve.str.startswith("candidate-")]
    hy_b, ppo_b = steps_trained(hy_runs), steps_trained(ppo_runs)
    ks = cur.groupby("run_id").curve.nunique() if not cur.empty else pd.Series(dtype=int)
    k_text = "K" if ks.empty or ks.nunique() > 1 else str(int(ks.iloc[0]))
    name, ppo_name = f"hybrid {which} candidate", f"PPO {which} of {k_text} runs"

    def empty(why: str) -> tuple[Side, Side, str]:
        return (Side(name, np.zeros(0), hy_b, wall_stops(hy_runs)),
                Side(ppo_name, np.zeros(0), ppo_b, wall_stops(ppo_runs)), why)

    if cur.empty or ppo_runs.empty:
        return empty("no candidate curves" if cur.empty else "no PPO runs")
    no_val = sorted(set(cur.run_id) - set(chosen))
    if no_val:
        return empty(f"{len(no_val)} of {cur.run_id.nunique()} hybrid runs have no candidate validation numbers: "
                     "the candidate cannot be chosen without seeing the evaluation returns")
    ppo_val = np.array([_run_validation(d) for d in ppo_runs.run_dir], float)
    if not np.isfinite(ppo_val).all():
        return empty(f"{int((~np.isfinite(ppo_val)).sum())} of {len(ppo_runs)} PPO runs have no final validation "
                     f"return: the {which} of K PPO runs cannot be chosen the way the hybrid's candidate is")
    main = tables.curves[tables.curves.run_id.isin(ppo_runs.run_id) & (tables.curves.curve == "main")]
    if "ppo_steps" in cur.columns and cur.ppo_steps.notna().all():
        per_hy, per_ppo, how = _at_equal_ppo_steps(tables, cur, main, chosen, hy_runs)
        if per_hy is None:
            return empty(how)
    else:
        per_hy = {rid: float(g[g.curve == chosen[rid]].sort_values("env_steps").return_mean.iloc[-1])
                  for rid, g in cur.groupby("run_id")}
        per_ppo = dict(zip(ppo_runs.run_id, ppo_runs.final_return_mean.astype(float)))
        how = ("no ppo_steps column on the candidate curves: final returns compared on the env-step meter "
               "(each candidate had a share of the hybrid's budget)")
    xs, ys, sizes = _pair_with_ppo_groups(hy_runs, per_hy, list(ppo_runs.run_id), per_ppo, ppo_val, ks, choose)
    k_list = ", ".join(str(k) for k in sizes) if len(set(sizes)) > 1 else (str(sizes[0]) if sizes else "-")
    how += (f"; per hybrid run the {which} of its K candidates chosen on validation episodes, against the {which} "
            f"of the next K plain PPO runs (seed order) chosen on their validation episodes (K = {k_list}): "
            f"{len(xs)} pair(s) of {len(per_hy)} hybrid runs from {len(ppo_runs)} PPO runs (>= {MIN_SEEDS} hybrid "
            f"runs and {MIN_SEEDS} x K PPO runs are needed)")
    return (Side(name, np.asarray(xs, float), hy_b, wall_stops(hy_runs)),
            Side(ppo_name, np.asarray(ys, float), ppo_b, wall_stops(ppo_runs)), how)


def _at_equal_ppo_steps(tables: Tables, cur: pd.DataFrame, main: pd.DataFrame, chosen: dict[str, str],
                        hy_runs: pd.DataFrame) -> tuple[dict | None, dict | None, str]:
    """(per hybrid run its chosen candidate's return, per PPO run its return, how) read at the largest PPO
    step count every candidate and PPO run reached; ``(None, None, why)`` when the ends lie further apart
    than :data:`SELECTION_TOLERANCE`."""
    cand_end = cur.groupby(["run_id", "curve"]).ppo_steps.max()
    ppo_end = main.groupby("run_id").env_steps.max()
    s_cap = min(float(cand_end.min()), float(ppo_end.min()))
    last = max(float(cand_end.max()), float(ppo_end.max()))
    if s_cap < (1 - SELECTION_TOLERANCE) * last:
        return None, None, (
            f"the candidates ran {cand_end.min():,.0f}-{cand_end.max():,.0f} PPO steps and plain PPO "
            f"{ppo_end.min():,.0f}-{ppo_end.max():,.0f} env steps: both are chosen on validation at "
            f"their ends, so reading them at {s_cap:,.0f} would not compare like with like (every "
            f"end within {SELECTION_TOLERANCE:.0%} of the others is needed; candidate_budget: each "
            "gives every candidate plain PPO's budget)")

    def at_cap(g: pd.DataFrame, x: str) -> float:
        g = g.sort_values(x)
        return float(np.interp(s_cap, g[x], g.return_mean))

    per_hy = {rid: at_cap(g[g.curve == chosen[rid]], "ppo_steps") for rid, g in cur.groupby("run_id")}
    per_ppo = {rid: at_cap(g, "env_steps") for rid, g in main.groupby("run_id")}
    how = f"compared at equal PPO steps ({s_cap:,.0f} since hand-off; PPO at the same env steps)"
    ca = tables.candidates
    if not ca.empty and "ea_steps" in ca.columns:
        ea = pd.to_numeric(ca[ca.run_id.isin(hy_runs.run_id)].groupby("run_id").ea_steps.first(), errors="coerce")
        if ea.notna().any():
            how += f"; the hybrid's EA phase cost a median {ea.median():,.0f} env steps before hand-off"
    return per_hy, per_ppo, how


def _pair_with_ppo_groups(hy_runs: pd.DataFrame, per_hy: dict[str, float], ids: list[str],
                          per_ppo: dict[str, float], ppo_val: np.ndarray, ks: pd.Series,
                          choose: Callable[[np.ndarray], Any]) -> tuple[list[float], list[float], list[int]]:
    """Per hybrid run (seed order) with K candidates, the next K PPO runs of ``ids`` form its group and the
    run ``choose`` picks on validation (``ppo_val``) is its pair: (hybrid returns, PPO returns, group sizes)."""
    xs, ys, sizes, pos = [], [], [], 0
    for rid in [r for r in hy_runs.run_id if r in per_hy]:  # seed order
        k = int(ks[rid])
        if pos + k > len(ids):
            break
        group = list(range(pos, pos + k))
        pos += k
        xs.append(per_hy[rid])
        ys.append(per_ppo[ids[group[int(choose(ppo_val[group]))]]])
        sizes.append(k)
    return xs, ys, sizes


def _best_of_k(spec: ClaimSpec, tables: Tables, reps: int, seed: int, budgets: Mapping[str, float] | None) -> Claim:
    c = _new(spec, f"P(best hybrid candidate > best of K PPO runs) of return on {spec.task.split('/')[-1]}")
    x, y, how = candidate_scores(tables, spec.task, "best")
    if _no_data(c, [x, y], spec.task, tables):
        c.reason += f" ({how})"
        return c
    x, y = (dataclasses.replace(s, values=stats.normalize(s.values, spec.task)) for s in (x, y))
    decide_difference(c, x, y, spec.need_fraction, _budget(budgets, spec.task), reps, seed, margin=spec.margin)
    c.reason += f"; {how}"
    return c


def _far_worse(spec: ClaimSpec, tables: Tables, reps: int, seed: int, budgets: Mapping[str, float] | None) -> Claim:
    c = _new(spec, f"P(worst of K PPO runs > worst hybrid candidate) on {spec.task.split('/')[-1]}; far: median gap "
                   f">= {FAR_MARGIN} normalised")
    x, y, how = candidate_scores(tables, spec.task, "worst")
    if _no_data(c, [x, y], spec.task, tables):
        c.reason += f" ({how})"
        return c
    decide_difference(c, y, x, spec.need_fraction, _budget(budgets, spec.task), reps, seed)
    gap = float(np.median(stats.normalize(y.values, spec.task)) - np.median(stats.normalize(x.values, spec.task)))
    if c.verdict == REPRODUCED and gap < FAR_MARGIN:
        c.verdict = NOT_REPRODUCED
        c.reason += f"; worse, but the median gap {gap:.3f} < {FAR_MARGIN} normalised is not 'far'"
    else:
        c.reason += f"; median gap {gap:.3f} normalised"
    c.reason += f"; {how}"
    return c


KINDS: dict[str, Callable[..., Claim]] = {
    "reach": _reach, "faster": _faster, "beats": _beats, "best_of_k": _best_of_k, "far_worse": _far_worse,
    "alike": _alike, "no_gain": _no_gain, "beats_all": _beats_all, "beats_everywhere": _beats_everywhere,
}

EA, PPO, HYBRID = SideSpec("ea", name="EA"), SideSpec("ppo", name="PPO"), SideSpec("hybrid", name="hybrid")
EA_FFNN = SideSpec("ea", "ffnn", name="EA")

#: The eleven claims of chapters 5-6, in the thesis's order.
CLAIMS: list[ClaimSpec] = [
    ClaimSpec("EA and PPO both reach the double pendulum's theoretical maximum", "5.1, fig 5.2",
              "Both methods solve the problem well, reaching the theoretical maximum.", "reach", DP, (EA, PPO),
              need_fraction=0.0, margin=None),
    ClaimSpec("EA needs fewer env steps than PPO to solve the double pendulum", "5.1, fig 5.2 caption",
              "EA can solve the problem in a few iterations while PPO will always require a couple hundred "
              "iterations to converge even on easy problems.", "faster", DP, (EA, PPO), need_fraction=0.0,
              margin=None),
    ClaimSpec("PPO beats EA on walker2d in the long run", "5.2, fig 5.4",
              "The resulting agents from EA optimization were outclassed in the long run by the PPO optimized "
              "agents", "beats", WALKER, (PPO, EA_FFNN)),
    ClaimSpec("The best hybrid candidate beats PPO on walker2d", "5.2, fig 5.5",
              "Even better were the results from the hybrid optimization ..., although this depends on which EA "
              "niche one uses as seed.", "best_of_k", WALKER, (HYBRID, PPO)),
    ClaimSpec("One walker2d niche ends far worse than plain PPO", "5.2 text on fig 5.5",
              "there is one niche which ends up being far worse than the normal PPO optimization as the engraved "
              "behaviour is too strong.", "far_worse", WALKER, (HYBRID, PPO), margin=None),
    ClaimSpec("EA, PPO and the hybrid are alike on the quadruped", "5.3",
              "All three methods achieved similar results on this task.", "alike", QUAD,
              (SideSpec("ea", name="ea"), SideSpec("ppo", name="ppo"), SideSpec("hybrid", name="hybrid"))),
    ClaimSpec("EA and PPO are even on the humanoid", "5.4",
              "The results of the EA optimization ... and the RL optimization ... were even in terms of performance.",
              "alike", HUMANOID, (SideSpec("ea", name="ea"), SideSpec("ppo", name="ppo"))),
    ClaimSpec("The hybrid adds nothing over PPO on the humanoid", "fig 5.10 caption, 6.3",
              "On this problem the hybrid method does not appear to grant any extra performance over normal PPO.",
              "no_gain", HUMANOID, (SideSpec("hybrid", name="hybrid"), SideSpec("ppo", name="ppo")),
              note=HUMANOID_CONTRADICTION),
    ClaimSpec("The hybrid achieves the best results on the humanoid", "5.4, 6.1",
              "Once again the hybrid method ... achieved the best results", "beats_all", HUMANOID,
              (SideSpec("hybrid", name="hybrid"), SideSpec("ppo", name="ppo"), SideSpec("ea", "ffnn", name="ea")),
              note=HUMANOID_CONTRADICTION),
    ClaimSpec("The hybrid beats the EA on every task", "6.1",
              "The hybrid method ... ended up out-performing both the other methods across all environments",
              "beats_everywhere", WALKER, (SideSpec("hybrid", name="hybrid"), SideSpec("ea", "ffnn", name="ea"))),
    ClaimSpec("An RNN beats an FFNN with EA on walker2d", "6.5, fig 6.2",
              "By adding a recurrent layer with 16-tanh nodes, the same algorithm was able to produce better "
              "controllers.", "beats", WALKER, (SideSpec("ea", "rnn", name="EA rnn"), SideSpec("ea", "ffnn",
                                                                                                  name="EA ffnn"))),
]
COLUMNS = [f.name for f in dataclasses.fields(Claim)]


def evaluate(spec: ClaimSpec, tables: Tables, reps: int = stats.DEFAULT_REPS, seed: int = stats.DEFAULT_SEED,
             thesis_budgets: Mapping[str, float] | None = None) -> Claim:
    """One claim's row, decided by its kind's rule."""
    return KINDS[spec.kind](spec, tables, reps, seed, thesis_budgets)


def check_claims(tables: Tables, reps: int = stats.DEFAULT_REPS, seed: int = stats.DEFAULT_SEED,
                 thesis_budgets: Mapping[str, float] | None = None) -> pd.DataFrame:
    """One row per thesis claim (columns :data:`COLUMNS`). ``thesis_budgets`` replaces appendix B's
    budgets (tests judge small synthetic runs as if at full budget). A claim whose code raises gets
    the verdict ``error`` with the exception, and the others still run."""
    rows = []
    for spec in CLAIMS:
        try:
            c = evaluate(spec, tables, reps, seed, thesis_budgets)
        except Exception as e:  # noqa: BLE001 -- shown as an error on the claims page; report exits non-zero
            c = Claim(spec.claim, spec.source, spec.kind, quote=spec.quote, verdict=ERROR,
                      reason=f"error: {type(e).__name__}: {e}")
        rows.append(dataclasses.asdict(c))
    return pd.DataFrame(rows, columns=COLUMNS)


def claims_json(tables: Tables, profile: str, df: pd.DataFrame) -> str:
    """The text ``locobench claims --json`` prints (and a reference folder's claims.json holds): the
    spec's run counts and every claim row, NaN as null."""
    import math

    rows = [{k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in r.items()}
            for r in df.to_dict(orient="records")]
    return json.dumps({"experiment": tables.experiment, "profile": profile,
                       "binding": getattr(tables, "binding", ""), "runs_scored": len(tables.runs),
                       "runs_not_scored": len(tables.excluded), "not_in_current_spec": list(tables.stale.run_id),
                       "claims": rows}, indent=2)


def claim_lines(df) -> list[str]:
    """The claims as text: verdict, claim, source; statistic with CI, test and p; seeds, budget trained
    and needed, rule, reason."""
    lines = []
    for r in df.itertuples():
        val = "-" if not np.isfinite(r.value) else (
            f"{r.value:.3f}" + (f" [{r.ci_low:.3f}, {r.ci_high:.3f}]" if np.isfinite(r.ci_low) else ""))
        budget = "-" if not np.isfinite(r.budget_env_steps) else (
            f"{r.budget_env_steps:,.0f} env steps per run (the fewest any compared run trained)"
            + (f" = {100 * r.budget_fraction:.3g}% of the thesis budget" if np.isfinite(r.budget_fraction) else ""))
        needed = getattr(r, "budget_needed", float("nan"))
        need = f"{needed:,.0f} env steps per run" if np.isfinite(needed) else "any budget"
        test = f"{r.test}, p = {r.p_value:.3g}" if r.test and np.isfinite(r.p_value) else (r.test or "-")
        lines += [f"[{r.verdict.upper()}] {r.claim}  ({r.source})",
                  f"    statistic: {r.statistic} = {val}", f"    test: {test}",
                  f"    seeds per side: {r.seeds or '-'}    budget trained: {budget}    needed: {need}",
                  *textwrap.wrap(f"evidence rule: {r.rule or '-'}", 150, initial_indent="    ",
                                 subsequent_indent="      "),
                  *textwrap.wrap(f"reason: {r.reason}", 150, initial_indent="    ", subsequent_indent="      "), ""]
    return lines
