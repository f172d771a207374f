"""The thesis-claims check: each claim of chapters 5-6 as a statistic on the data, with a verdict
reached only under the evidence rule the claim states.

Verdicts are computed, never written in: ``reproduced``, ``not reproduced``,
``inconclusive`` (the reason names the missing evidence) or ``error`` (the claim's
code raised; ``locobench report`` then exits non-zero). The rules every claim applies:

- **Seeds.** A decided verdict needs at least :data:`MIN_SEEDS` (5) finished, in-budget
  seeds per side; the thesis averages 5 runs.
- **Budget.** Each claim's docstring states its budget rule, matching its wording:
  "reaches the maximum" is decided positively once reached, at any budget, but
  negatively only at the full thesis budget (appendix B, :data:`THESIS_BUDGETS`);
  "in the long run" / "after training" claims need :data:`LONG_RUN_FRACTION` of the
  thesis budget either way.
- **Difference.** "X beats Y" is decided when the 95% stratified-bootstrap CI of
  rliable's P(X > Y) excludes 0.5 *and* the exact two-sided Mann-Whitney U test agrees
  (p < :data:`ALPHA`; with 5 vs 5 seeds the smallest p is 2/252 = 0.008). The bootstrap CI
  alone collapses to [1, 1] whenever the samples do not overlap, whatever their size.
- **Alike.** "X and Y are alike" is decided by equivalence (TOST, two one-sided Welch
  t-tests, p < :data:`ALPHA`) within :data:`EQUIV_MARGIN` on normalised scores, never by
  a failure to find a difference; a decided difference refutes it.
"""
from __future__ import annotations

import dataclasses
import textwrap
from typing import Callable, Mapping

import numpy as np
import pandas as pd

from bench.analysis import stats
from bench.analysis.aggregate import Tables, final_returns, pick_label, steps_to_reach
from bench.report.figures import DP, HUMANOID, QUAD, WALKER, max_return_of

REPRODUCED, NOT_REPRODUCED, INCONCLUSIVE, ERROR = "reproduced", "not reproduced", "inconclusive", "error"
VERDICTS = (REPRODUCED, NOT_REPRODUCED, INCONCLUSIVE, ERROR)
#: Seeds per side for any decided verdict (the thesis averages 5 runs).
MIN_SEEDS = 5
#: Significance level of the exact test (difference) and of TOST (equivalence).
ALPHA = 0.05
#: Equivalence margin on normalised scores ((score - random) / (reference - random), bench/normalization).
EQUIV_MARGIN = 0.1
#: "Far worse" (5.5): at least this gap in median normalised score, on top of a decided difference.
FAR_MARGIN = 0.2
#: Fraction of the theoretical maximum that counts as "reaching" it.
REACH_FRACTION = 0.95
#: Appendix B's step budget per task (PPO iterations x trajectories per batch x horizon; thesis.yaml).
THESIS_BUDGETS = {DP: 5000 * 16 * 6000, WALKER: 15000 * 32 * 2000, QUAD: 12000 * 32 * 2500,
                  HUMANOID: 40000 * 32 * 2000}
#: "In the long run" / "after training" claims need this fraction of the thesis budget, either way.
LONG_RUN_FRACTION = 0.5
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
    budget_env_steps: float = float("nan")
    budget_fraction: float = float("nan")
    verdict: str = INCONCLUSIVE
    reason: str = ""


@dataclasses.dataclass
class Side:
    """One side of a comparison: its label, per-seed values and the runs' smallest budget."""

    name: str
    values: np.ndarray
    budget: float = float("nan")


# -- decisions (pure functions of the evidence; the test table drives these) ------------------
def mann_whitney(x: np.ndarray, y: np.ndarray) -> float:
    """Two-sided Mann-Whitney U p-value: exact without ties, asymptotic with them."""
    from scipy.stats import mannwhitneyu

    x, y = np.asarray(x, float), np.asarray(y, float)
    ties = np.unique(np.concatenate([x, y])).size < x.size + y.size
    return float(mannwhitneyu(x, y, alternative="two-sided", method="asymptotic" if ties else "exact").pvalue)


def tost(x: np.ndarray, y: np.ndarray, margin: float) -> float:
    """TOST p-value for |mean(x) - mean(y)| < ``margin`` (two one-sided Welch t-tests; the larger p)."""
    from scipy.stats import t as t_dist

    x, y = np.asarray(x, float), np.asarray(y, float)
    d = x.mean() - y.mean()
    vx, vy = x.var(ddof=1) / x.size, y.var(ddof=1) / y.size
    se = float(np.sqrt(vx + vy))
    if se == 0.0:
        return 0.0 if abs(d) < margin else 1.0
    df = (vx + vy) ** 2 / (vx ** 2 / (x.size - 1) + vy ** 2 / (y.size - 1))
    p_low = 1.0 - t_dist.cdf((d + margin) / se, df)  # H0: d <= -margin
    p_high = t_dist.cdf((d - margin) / se, df)  # H0: d >= +margin
    return float(max(p_low, p_high))


def _evidence_gaps(c: Claim, sides: list[Side], need_fraction: float, thesis_budget: float | None,
                   for_negative_only: bool = False) -> list[str]:
    """Missing seeds and budget, as reasons (empty: enough evidence); fills ``c.seeds`` and budgets."""
    c.seeds = ", ".join(f"{s.name} {s.values.size}" for s in sides)
    gaps = [f"{s.name} has {s.values.size} finished in-budget seed(s), needs >= {MIN_SEEDS}"
            for s in sides if s.values.size < MIN_SEEDS]
    budgets = [s.budget for s in sides if np.isfinite(s.budget)]
    if budgets:
        c.budget_env_steps = float(min(budgets))
        if thesis_budget:
            c.budget_fraction = c.budget_env_steps / thesis_budget
    if need_fraction > 0 and not for_negative_only:
        if not np.isfinite(c.budget_fraction):
            gaps.append("no thesis budget known for this task")
        elif c.budget_fraction < need_fraction:
            gaps.append(f"budget {c.budget_env_steps:,.0f} env steps = {100 * c.budget_fraction:.3g}% of the "
                        f"thesis's {thesis_budget:,.0f}; this claim needs >= {100 * need_fraction:.0f}% "
                        f"({need_fraction * thesis_budget:,.0f} env steps per run: the 'thesis' profile, "
                        "`locobench plan thesis --profile thesis` for its cost)")
    return gaps


def decide_difference(c: Claim, x: Side, y: Side, need_fraction: float, thesis_budget: float | None,
                      reps: int, seed: int, margin: float | None = None) -> Claim:
    """Verdict of "x beats y": CI of P(x > y) excludes 0.5 and Mann-Whitney agrees -> decided;
    otherwise, with ``margin``, TOST equivalence refutes it; else inconclusive."""
    gaps = _evidence_gaps(c, [x, y], need_fraction, thesis_budget)
    if x.values.size == 0 or y.values.size == 0:
        c.reason = "; ".join(gaps)
        return c
    c.value, c.ci_low, c.ci_high = stats.probability_of_improvement(x.values, y.values, reps=reps, seed=seed)
    if min(x.values.size, y.values.size) < 2:  # no CI from one seed a side
        c.ci_low = c.ci_high = float("nan")
    c.test = "Mann-Whitney U, exact, two-sided"
    c.p_value = mann_whitney(x.values, y.values) if min(x.values.size, y.values.size) >= 1 else float("nan")
    excl = c.ci_low > 0.5 or c.ci_high < 0.5
    stat = f"P({x.name} > {y.name}) {c.value:.2f} [{c.ci_low:.2f}, {c.ci_high:.2f}], MWU p = {c.p_value:.3g}"
    if gaps:
        c.reason = "; ".join(gaps) + f" ({stat})"
        return c
    if excl and c.p_value < ALPHA:
        better = c.ci_low > 0.5
        c.verdict = REPRODUCED if better else NOT_REPRODUCED
        c.reason = f"{stat}: {x.name} {'better' if better else 'worse'}"
        return c
    why = "the CI contains 0.5" if not excl else f"the CI excludes 0.5 but MWU p >= {ALPHA}"
    if margin is not None:
        p_eq = tost(x.values, y.values, margin)
        if p_eq < ALPHA:
            c.verdict = NOT_REPRODUCED
            c.reason = f"{stat}; equivalent within {margin} (TOST p = {p_eq:.3g}): no advantage"
            return c
        why += f", and not equivalent within {margin} (TOST p = {p_eq:.3g})"
    c.reason = f"{stat}: undecided, {why}"
    return c


def decide_alike(c: Claim, sides: list[Side], need_fraction: float, thesis_budget: float | None,
                 reps: int, seed: int, margin: float = EQUIV_MARGIN) -> Claim:
    """Verdict of "these are alike" on normalised scores: every pair TOST-equivalent within ``margin``
    -> reproduced; any pair with a decided difference -> not reproduced; else inconclusive."""
    gaps = _evidence_gaps(c, sides, need_fraction, thesis_budget)
    if any(s.values.size == 0 for s in sides):
        c.reason = "; ".join(gaps)
        return c
    c.test = f"TOST (Welch), margin {margin} normalised; difference: bootstrap CI + Mann-Whitney U"
    notes, p_eq_all, differ = [], [], []
    for i, a in enumerate(sides):
        for b in sides[i + 1:]:
            p, lo, hi = stats.probability_of_improvement(a.values, b.values, reps=reps, seed=seed)
            p_mw = mann_whitney(a.values, b.values)
            p_eq = tost(a.values, b.values, margin) if min(a.values.size, b.values.size) >= 2 else 1.0
            p_eq_all.append(p_eq)
            if (lo > 0.5 or hi < 0.5) and p_mw < ALPHA:
                differ.append(f"{a.name} vs {b.name}")
            notes.append(f"{a.name}-{b.name}: mean diff {a.values.mean() - b.values.mean():+.3f}, "
                         f"TOST p {p_eq:.3g}, P(>) {p:.2f} [{lo:.2f}, {hi:.2f}], MWU p {p_mw:.3g}")
            if not np.isfinite(c.value) or abs(p - 0.5) > abs(c.value - 0.5):
                c.value, c.ci_low, c.ci_high = p, lo, hi
    c.p_value = max(p_eq_all)
    if gaps:
        c.reason = "; ".join(gaps) + " (" + "; ".join(notes) + ")"
    elif differ:
        c.verdict, c.reason = NOT_REPRODUCED, "difference decided for " + ", ".join(differ) + "; " + "; ".join(notes)
    elif c.p_value < ALPHA:
        c.verdict, c.reason = REPRODUCED, f"every pair equivalent within {margin}; " + "; ".join(notes)
    else:
        c.reason = f"undecided: not shown equivalent within {margin} and no difference decided; " + "; ".join(notes)
    return c


# -- data -------------------------------------------------------------------------------------
def _side(tables: Tables, task: str, method: str, variant: str | None = None, name: str | None = None,
          normalized: bool = False) -> Side:
    """The finished, in-budget seeds of ``method`` on ``task`` (final returns; normalised if asked)."""
    label = pick_label(tables.runs, task, method, variant)
    nm = name or method + (f" {variant}" if variant else "")
    if label is None:
        return Side(nm, np.zeros(0))
    v = final_returns(tables.runs, task, label)
    if normalized:
        v = stats.normalize(v, task)
    b = pd.to_numeric(tables.runs[(tables.runs.task == task) & (tables.runs.label == label)].budget_env_steps,
                      errors="coerce").min()
    return Side(nm, v, float(b) if pd.notna(b) else float("nan"))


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


# -- the claims ------------------------------------------------------------------------------
def _dp_sides(c: Claim, tables: Tables) -> tuple[list[Side], float] | None:
    """EA and PPO on the double pendulum and its max_return, or None with ``c.reason`` set."""
    sides = [_side(tables, DP, "ea", name="EA"), _side(tables, DP, "ppo", name="PPO")]
    if _no_data(c, sides, DP, tables):
        return None
    mr = max_return_of(tables, DP)
    if mr is None:
        c.reason = f"no max_return known for {DP}"
        return None
    return sides, mr


def claim_dp_max(tables: Tables, reps: int, seed: int, budgets: Mapping[str, float] | None = None) -> Claim:
    """5.1: EA and PPO both reach the double pendulum's maximum. Evidence: >= 5 seeds each; reproduced
    when each method's 95% CI of mean final/max_return lies at or above 0.95, at any budget; not
    reproduced when a CI lies below 0.95 at the full thesis budget (a short run cannot refute "reaches")."""
    c = Claim("EA and PPO both reach the double pendulum's theoretical maximum", "5.1, fig 5.2",
              f"min over EA, PPO of mean final return / max_return (reached: CI >= {REACH_FRACTION})",
              rule=f">= {MIN_SEEDS} seeds each; reached at any budget; not reached only at the full thesis budget")
    got = _dp_sides(c, tables)
    if got is None:
        return c
    sides, mr = got
    gaps = _evidence_gaps(c, sides, 0.0, _budget(budgets, DP))
    est = {s.name: stats.interval_estimates({s.name: (s.values / mr)[:, None]}, ("mean",), reps=reps,
                                            seed=seed).iloc[0] for s in sides}
    worst = min(est.values(), key=lambda e: e.value)
    c.value, c.ci_low, c.ci_high = worst.value, worst.ci_low, worst.ci_high
    detail = ", ".join(f"{m} {e.value:.3f} [{e.ci_low:.3f}, {e.ci_high:.3f}]" for m, e in est.items())
    full = np.isfinite(c.budget_fraction) and c.budget_fraction >= 1.0
    if gaps:
        c.reason = "; ".join(gaps) + f" ({detail})"
    elif all(e.ci_low >= REACH_FRACTION for e in est.values()):
        c.verdict, c.reason = REPRODUCED, f"both reached: {detail}"
    elif any(e.ci_high < REACH_FRACTION for e in est.values()):
        if full:
            c.verdict, c.reason = NOT_REPRODUCED, f"not reached at the full budget: {detail}"
        else:
            c.reason = (f"not reached yet ({detail}), but at {100 * c.budget_fraction:.3g}% of the thesis budget; "
                        "'not reached' needs the full budget")
    else:
        c.reason = f"undecided: a CI straddles {REACH_FRACTION}: {detail}"
    return c


def claim_dp_ea_faster(tables: Tables, reps: int, seed: int, budgets: Mapping[str, float] | None = None) -> Claim:
    """5.1, fig 5.2 caption: the EA solves the double pendulum in fewer env steps than PPO. Evidence:
    >= 5 seeds each; steps to reach 95% of max_return (a run that never reaches it counts as slower
    than any that does); decided by the difference rule; "EA faster" at any budget (the faster side
    reached), "not faster" only at the full budget or when every run of both reached."""
    c = Claim("EA needs fewer env steps than PPO to solve the double pendulum", "5.1, fig 5.2 caption",
              f"P(EA reaches {REACH_FRACTION:.0%} of max_return in fewer env steps than PPO)",
              rule=f">= {MIN_SEEDS} seeds each; CI excludes 0.5 and MWU p < {ALPHA}; 'faster' at any budget, "
                   "'not faster' only at the full budget or when every run reached")
    got = _dp_sides(c, tables)
    if got is None:
        return c
    sides, mr = got
    steps = {}
    for s, m in zip(sides, ("ea", "ppo")):
        label = pick_label(tables.runs, DP, m)
        ids = tables.runs[(tables.runs.task == DP) & (tables.runs.label == label)].sort_values("seed").run_id
        steps[s.name] = np.array([steps_to_reach(tables.curves, r, REACH_FRACTION * mr) for r in ids])
    never = 1e18
    ea, ppo = (Side(s.name, -np.where(np.isfinite(steps[s.name]), steps[s.name], never), s.budget) for s in sides)
    decide_difference(c, ea, ppo, 0.0, _budget(budgets, DP), reps, seed)
    fmt = lambda s: "/".join("never" if not np.isfinite(x) else f"{x:,.0f}" for x in s)  # noqa: E731
    c.reason += f"; steps EA {fmt(steps['EA'])}, PPO {fmt(steps['PPO'])}"
    all_reached = all(np.isfinite(v).all() for v in steps.values())
    if c.verdict == NOT_REPRODUCED and not all_reached and not c.budget_fraction >= 1.0:
        c.verdict = INCONCLUSIVE
        c.reason = ("not faster so far, but some runs never reached the level below the full budget; " + c.reason)
    return c


def claim_walker_ppo_beats_ea(tables: Tables, reps: int, seed: int, budgets: Mapping[str, float] | None = None
                              ) -> Claim:
    """5.2, fig 5.4: PPO beats the EA on walker2d in the long run. Evidence: >= 5 seeds each, >= 50%
    of the thesis budget, final returns; decided by the difference rule (equivalence refutes it)."""
    c = Claim("PPO beats EA on walker2d in the long run", "5.2, fig 5.4", "P(PPO > EA) of final return on walker2d",
              rule=_rule_long())
    x = _side(tables, WALKER, "ppo", name="PPO", normalized=True)
    y = _side(tables, WALKER, "ea", "ffnn", name="EA", normalized=True)
    if _no_data(c, [x, y], WALKER, tables):
        return c
    return decide_difference(c, x, y, LONG_RUN_FRACTION, _budget(budgets, WALKER), reps, seed, margin=EQUIV_MARGIN)


def _rule_long() -> str:
    return (f">= {MIN_SEEDS} seeds per side; >= {100 * LONG_RUN_FRACTION:.0f}% of the thesis budget; bootstrap CI "
            f"of P(X > Y) excludes 0.5 and Mann-Whitney U p < {ALPHA}")


def candidate_scores(tables: Tables, task: str, which: str = "best") -> tuple[Side, Side, str]:
    """(hybrid candidates' per-seed best/worst return, plain PPO's, how they were compared).

    With a ``ppo_steps`` column on the candidate curves (PPO env steps since hand-off), both are
    read at the same PPO step count: the largest every candidate and every PPO run reached. Without
    it, the candidates' final returns are compared with PPO's final returns on the env-step meter.
    Which candidate is "best" / "worst" is decided on the hybrid's validation episodes (extras
    ``candidates``: ``final_validation``, disjoint from the evaluation seeds), never on the
    evaluation returns being compared; runs without validation numbers fall back to the
    evaluation returns and the comparison says so.
    """
    pick = np.max if which == "best" else np.min
    chosen = _validation_choice(tables, which)
    ppo_label = pick_label(tables.runs, task, "ppo")
    hy_label = pick_label(tables.runs, task, "hybrid")
    ppo_runs = tables.runs[(tables.runs.task == task) & (tables.runs.label == ppo_label)].sort_values("seed")
    hy_runs = tables.runs[(tables.runs.task == task) & (tables.runs.label == hy_label)].sort_values("seed")
    cur = tables.curves[tables.curves.run_id.isin(hy_runs.run_id) & tables.curves.curve.str.startswith("candidate-")]
    ppo_b = pd.to_numeric(ppo_runs.budget_env_steps, errors="coerce").min()
    hy_b = pd.to_numeric(hy_runs.budget_env_steps, errors="coerce").min()
    name = f"hybrid {which} candidate"
    if cur.empty or ppo_runs.empty:
        return (Side(name, np.zeros(0), float(hy_b) if pd.notna(hy_b) else np.nan),
                Side("PPO", ppo_runs.final_return_mean.to_numpy(float), float(ppo_b) if pd.notna(ppo_b) else np.nan),
                "no candidate curves" if cur.empty else "no PPO runs")
    main = tables.curves[(tables.curves.run_id.isin(ppo_runs.run_id)) & (tables.curves.curve == "main")]
    if "ppo_steps" in cur.columns and cur.ppo_steps.notna().all():
        s_cap = min(float(cur.groupby(["run_id", "curve"]).ppo_steps.max().min()),
                    float(main.groupby("run_id").env_steps.max().min()))
        xs = []
        for rid, g in cur.groupby("run_id", sort=False):
            per = {c: np.interp(s_cap, gg.sort_values("ppo_steps").ppo_steps, gg.sort_values("ppo_steps").return_mean)
                   for c, gg in g.groupby("curve")}
            xs.append(per[chosen[rid]] if chosen.get(rid) in per else pick(list(per.values())))
        ys = [np.interp(s_cap, g.sort_values("env_steps").env_steps, g.sort_values("env_steps").return_mean)
              for _, g in main.groupby("run_id")]
        how = f"compared at equal PPO steps ({s_cap:,.0f} since hand-off; PPO at the same env steps)"
        ca = tables.candidates
        if not ca.empty and "ea_steps" in ca.columns:
            ea = pd.to_numeric(ca[ca.run_id.isin(hy_runs.run_id)].groupby("run_id").ea_steps.first(), errors="coerce")
            if ea.notna().any():
                how += f"; the hybrid's EA phase cost a median {ea.median():,.0f} env steps before hand-off"
    else:
        xs = []
        for rid, g in cur.groupby("run_id"):
            last = g.sort_values("env_steps").groupby("curve").return_mean.last()
            xs.append(float(last[chosen[rid]]) if chosen.get(rid) in last.index else float(pick(last.to_numpy(float))))
        ys = list(ppo_runs.final_return_mean.to_numpy(float))
        how = ("no ppo_steps column on the candidate curves: final returns compared on the env-step meter "
               "(each candidate had a share of the hybrid's budget)")
    n_val = sum(rid in chosen for rid in cur.run_id.unique())
    how += (f"; the {which} candidate chosen on validation episodes" if n_val == cur.run_id.nunique() else
            f"; the {which} candidate chosen on validation episodes in {n_val} of {cur.run_id.nunique()} runs, "
            "on the evaluation returns in the rest (no validation numbers)")
    return (Side(name, np.asarray(xs, float), float(hy_b) if pd.notna(hy_b) else np.nan),
            Side("PPO", np.asarray(ys, float), float(ppo_b) if pd.notna(ppo_b) else np.nan), how)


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


def claim_walker_hybrid_beats_ppo(tables: Tables, reps: int, seed: int, budgets: Mapping[str, float] | None = None
                                  ) -> Claim:
    """5.2, fig 5.5: the best hybrid candidate beats plain PPO on walker2d after training. Evidence:
    >= 5 seeds each, >= 50% of the thesis budget; candidates and PPO at equal PPO steps when the
    candidate curves carry ``ppo_steps`` (else final returns, said so); the difference rule."""
    c = Claim("The best hybrid candidate beats PPO on walker2d", "5.2, fig 5.5",
              "P(best hybrid candidate > PPO) of return on walker2d", rule=_rule_long())
    x, y, how = candidate_scores(tables, WALKER, "best")
    if _no_data(c, [x, y], WALKER, tables):
        c.reason += f" ({how})"
        return c
    x, y = (dataclasses.replace(s, values=stats.normalize(s.values, WALKER)) for s in (x, y))
    decide_difference(c, x, y, LONG_RUN_FRACTION, _budget(budgets, WALKER), reps, seed, margin=EQUIV_MARGIN)
    c.reason += f"; {how}"
    return c


def claim_walker_niche_far_worse(tables: Tables, reps: int, seed: int, budgets: Mapping[str, float] | None = None
                                 ) -> Claim:
    """5.5: one walker2d niche ends far worse than plain PPO ("the engraved behaviour is too strong").
    Evidence: >= 5 seeds each, >= 50% of the thesis budget; per hybrid seed the worst candidate against
    PPO (equal PPO steps when available); PPO better by the difference rule and by >= FAR_MARGIN in
    median normalised score."""
    c = Claim("One walker2d niche ends far worse than plain PPO", "5.2 text on fig 5.5",
              f"P(PPO > worst hybrid candidate) on walker2d; far: median gap >= {FAR_MARGIN} normalised",
              rule=_rule_long() + f"; gap >= {FAR_MARGIN} normalised")
    x, y, how = candidate_scores(tables, WALKER, "worst")
    if _no_data(c, [x, y], WALKER, tables):
        c.reason += f" ({how})"
        return c
    decide_difference(c, y, x, LONG_RUN_FRACTION, _budget(budgets, WALKER), reps, seed)
    gap = float(np.median(stats.normalize(y.values, WALKER)) - np.median(stats.normalize(x.values, WALKER)))
    if c.verdict == REPRODUCED and gap < FAR_MARGIN:
        c.verdict = NOT_REPRODUCED
        c.reason += f"; worse, but the median gap {gap:.3f} < {FAR_MARGIN} normalised is not 'far'"
    else:
        c.reason += f"; median gap {gap:.3f} normalised"
    c.reason += f"; {how}"
    return c


def claim_quadruped_alike(tables: Tables, reps: int, seed: int, budgets: Mapping[str, float] | None = None) -> Claim:
    """5.3: EA, PPO and the hybrid reach similar results on the quadruped after training. Evidence:
    >= 5 seeds each, >= 50% of the thesis budget; every pair TOST-equivalent within EQUIV_MARGIN
    normalised (a decided difference refutes it)."""
    c = Claim("EA, PPO and the hybrid are alike on the quadruped", "5.3",
              "max |P(X > Y) - 0.5| over pairs; TOST p (largest over pairs)", rule=_rule_alike())
    sides = [_side(tables, QUAD, m, name=m, normalized=True) for m in ("ea", "ppo", "hybrid")]
    if _no_data(c, sides, QUAD, tables):
        return c
    return decide_alike(c, sides, LONG_RUN_FRACTION, _budget(budgets, QUAD), reps, seed)


def _rule_alike() -> str:
    return (f">= {MIN_SEEDS} seeds per side; >= {100 * LONG_RUN_FRACTION:.0f}% of the thesis budget; TOST "
            f"equivalence within {EQUIV_MARGIN} normalised, p < {ALPHA}; a decided difference refutes it")


def claim_humanoid_ea_ppo_even(tables: Tables, reps: int, seed: int, budgets: Mapping[str, float] | None = None
                               ) -> Claim:
    """5.4: EA and PPO were even on the humanoid. Evidence: >= 5 seeds each, >= 50% of the thesis
    budget; TOST equivalence within EQUIV_MARGIN normalised."""
    c = Claim("EA and PPO are even on the humanoid", "5.4", "P(EA > PPO); TOST p", rule=_rule_alike())
    sides = [_side(tables, HUMANOID, m, name=m, normalized=True) for m in ("ea", "ppo")]
    if _no_data(c, sides, HUMANOID, tables):
        return c
    return decide_alike(c, sides, LONG_RUN_FRACTION, _budget(budgets, HUMANOID), reps, seed)


def claim_humanoid_hybrid_nothing(tables: Tables, reps: int, seed: int, budgets: Mapping[str, float] | None = None
                                  ) -> Claim:
    """Fig 5.10 caption (and 6.3): the hybrid adds nothing over PPO on the humanoid. Evidence: >= 5
    seeds each, >= 50% of the thesis budget; TOST equivalence within EQUIV_MARGIN normalised (the
    hybrid being decided worse also means it adds nothing). Contradicts 5.4 / 6.1 (next claim)."""
    c = Claim("The hybrid adds nothing over PPO on the humanoid", "fig 5.10 caption, 6.3",
              "P(hybrid > PPO); TOST p", rule=_rule_alike() + "; hybrid worse also counts")
    x = _side(tables, HUMANOID, "hybrid", name="hybrid", normalized=True)
    y = _side(tables, HUMANOID, "ppo", name="ppo", normalized=True)
    if not _no_data(c, [x, y], HUMANOID, tables):
        decide_alike(c, [x, y], LONG_RUN_FRACTION, _budget(budgets, HUMANOID), reps, seed)
        if c.verdict == NOT_REPRODUCED and c.ci_high < 0.5:
            c.verdict, c.reason = REPRODUCED, "the hybrid is decided worse than PPO: it adds nothing; " + c.reason
    c.reason = f"{c.reason}. Note: {HUMANOID_CONTRADICTION}"
    return c


def claim_humanoid_hybrid_best(tables: Tables, reps: int, seed: int, budgets: Mapping[str, float] | None = None
                               ) -> Claim:
    """5.4 / 6.1: the hybrid achieved the best results on the humanoid (beats PPO and the EA). Evidence:
    >= 5 seeds each, >= 50% of the thesis budget; the difference rule against each; reproduced when
    it beats both, not reproduced when either is decided not worse (better or equivalent)."""
    c = Claim("The hybrid achieves the best results on the humanoid", "5.4, 6.1",
              "min over PPO, EA of P(hybrid > X)", rule=_rule_long())
    return _beats_all(c, tables, HUMANOID, ["ppo", "ea"], reps, seed, budgets, note=HUMANOID_CONTRADICTION)


def _beats_all(c: Claim, tables: Tables, task: str, others: list[str], reps: int, seed: int,
               budgets: Mapping[str, float] | None, note: str = "") -> Claim:
    """The hybrid against each of ``others`` on ``task``; reproduced only if it beats every one."""
    h = _side(tables, task, "hybrid", name="hybrid", normalized=True)
    parts, verdicts, seeds = [], [], []
    for m in others:
        sub = Claim(c.claim, c.source, c.statistic)
        y = _side(tables, task, m, "ffnn" if m == "ea" else None, name=m, normalized=True)
        if _no_data(sub, [h, y], task, tables):
            verdicts.append(INCONCLUSIVE)
        else:
            decide_difference(sub, h, y, LONG_RUN_FRACTION, _budget(budgets, task), reps, seed, margin=EQUIV_MARGIN)
            verdicts.append(sub.verdict)
            if not np.isfinite(c.value) or sub.value < c.value:
                c.value, c.ci_low, c.ci_high, c.p_value, c.test = sub.value, sub.ci_low, sub.ci_high, sub.p_value, sub.test
            c.budget_env_steps, c.budget_fraction = sub.budget_env_steps, sub.budget_fraction
        seeds.append(sub.seeds)
        parts.append(f"vs {m} on {task.split('/')[-1]}: [{sub.verdict}] {sub.reason}")
    c.seeds = "; ".join(s for s in seeds if s)
    c.verdict = (NOT_REPRODUCED if NOT_REPRODUCED in verdicts else
                 REPRODUCED if verdicts and all(v == REPRODUCED for v in verdicts) else INCONCLUSIVE)
    c.reason = " | ".join(parts) + (f". Note: {note}" if note else "")
    return c


def claim_hybrid_beats_ea(tables: Tables, reps: int, seed: int, budgets: Mapping[str, float] | None = None) -> Claim:
    """6.1: the hybrid out-performs the EA across all environments. Evidence per task: >= 5 seeds each,
    >= 50% of the thesis budget, the difference rule; reproduced when it beats the EA on every thesis
    task of the spec, not reproduced when the EA is decided not worse on any."""
    tasks = [t for t in (DP, WALKER, QUAD, HUMANOID) if (tables.runs.task == t).any()] or [WALKER]
    c = Claim("The hybrid beats the EA on every task", "6.1", "min over tasks of P(hybrid > EA)", rule=_rule_long())
    parts, verdicts = [], []
    for t in tasks:
        sub = Claim(c.claim, c.source, c.statistic)
        _beats_all(sub, tables, t, ["ea"], reps, seed, budgets)
        verdicts.append(sub.verdict)
        parts.append(sub.reason)
        if np.isfinite(sub.value) and (not np.isfinite(c.value) or sub.value < c.value):
            c.value, c.ci_low, c.ci_high, c.p_value, c.test = sub.value, sub.ci_low, sub.ci_high, sub.p_value, sub.test
        if np.isfinite(sub.budget_fraction) and not (c.budget_fraction <= sub.budget_fraction):
            c.budget_env_steps, c.budget_fraction = sub.budget_env_steps, sub.budget_fraction
        c.seeds = "; ".join(x for x in (c.seeds, f"{t.split('/')[-1]}: {sub.seeds}") if x)
    c.verdict = (NOT_REPRODUCED if NOT_REPRODUCED in verdicts else
                 REPRODUCED if len(tasks) == 4 and all(v == REPRODUCED for v in verdicts) else INCONCLUSIVE)
    missing = [t for t in (DP, WALKER, QUAD, HUMANOID) if t not in tasks]
    c.reason = " | ".join(parts) + (f" | no runs on {missing}" if missing else "")
    return c


def claim_rnn_beats_ffnn(tables: Tables, reps: int, seed: int, budgets: Mapping[str, float] | None = None) -> Claim:
    """6.5, fig 6.2: with the EA, an RNN policy beats an FFNN on walker2d after training. Evidence:
    >= 5 seeds each, >= 50% of the thesis budget; the difference rule."""
    c = Claim("An RNN beats an FFNN with EA on walker2d", "6.5, fig 6.2", "P(EA rnn > EA ffnn) of final return",
              rule=_rule_long())
    x = _side(tables, WALKER, "ea", "rnn", name="EA rnn", normalized=True)
    y = _side(tables, WALKER, "ea", "ffnn", name="EA ffnn", normalized=True)
    if _no_data(c, [x, y], WALKER, tables):
        return c
    return decide_difference(c, x, y, LONG_RUN_FRACTION, _budget(budgets, WALKER), reps, seed, margin=EQUIV_MARGIN)


ClaimFn = Callable[..., Claim]
CLAIMS: list[ClaimFn] = [
    claim_dp_max, claim_dp_ea_faster, claim_walker_ppo_beats_ea, claim_walker_hybrid_beats_ppo,
    claim_walker_niche_far_worse, claim_quadruped_alike, claim_humanoid_ea_ppo_even,
    claim_humanoid_hybrid_nothing, claim_humanoid_hybrid_best, claim_hybrid_beats_ea, claim_rnn_beats_ffnn,
]
COLUMNS = [f.name for f in dataclasses.fields(Claim)]


def check_claims(tables: Tables, reps: int = stats.DEFAULT_REPS, seed: int = stats.DEFAULT_SEED,
                 thesis_budgets: Mapping[str, float] | None = None) -> pd.DataFrame:
    """One row per thesis claim (columns :data:`COLUMNS`). ``thesis_budgets`` replaces appendix B's
    budgets (tests judge small synthetic runs as if at full budget). A claim whose code raises gets
    the verdict ``error`` with the exception, and the others still run."""
    rows = []
    for fn in CLAIMS:
        try:
            c = fn(tables, reps, seed, thesis_budgets)
        except Exception as e:  # shown as an error on the claims page; report exits non-zero
            c = Claim((fn.__doc__ or fn.__name__).split("\n")[0], "", fn.__name__, verdict=ERROR,
                      reason=f"error: {type(e).__name__}: {e}")
        rows.append(dataclasses.asdict(c))
    return pd.DataFrame(rows, columns=COLUMNS)


def claims_json(tables: Tables, profile: str, df: pd.DataFrame) -> str:
    """The text ``locobench claims --json`` prints (and a reference folder's claims.json holds): the
    spec's run counts and every claim row, NaN as null."""
    import json
    import math

    rows = [{k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in r.items()}
            for r in df.to_dict(orient="records")]
    return json.dumps({"experiment": tables.experiment, "profile": profile, "runs_scored": len(tables.runs),
                       "runs_not_scored": len(tables.excluded), "not_in_current_spec": list(tables.stale.run_id),
                       "claims": rows}, indent=2)


def claim_lines(df) -> list[str]:
    """The claims as text: verdict, claim, source; statistic with CI, test and p; seeds, budget, rule, reason."""
    lines = []
    for r in df.itertuples():
        val = "-" if not np.isfinite(r.value) else (
            f"{r.value:.3f}" + (f" [{r.ci_low:.3f}, {r.ci_high:.3f}]" if np.isfinite(r.ci_low) else ""))
        budget = "-" if not np.isfinite(r.budget_env_steps) else (
            f"{r.budget_env_steps:,.0f} env steps per run"
            + (f" = {100 * r.budget_fraction:.3g}% of the thesis budget" if np.isfinite(r.budget_fraction) else ""))
        test = f"{r.test}, p = {r.p_value:.3g}" if r.test and np.isfinite(r.p_value) else (r.test or "-")
        lines += [f"[{r.verdict.upper()}] {r.claim}  ({r.source})",
                  f"    statistic: {r.statistic} = {val}", f"    test: {test}",
                  f"    seeds per side: {r.seeds or '-'}    budget used: {budget}",
                  *textwrap.wrap(f"evidence rule: {r.rule or '-'}", 150, initial_indent="    ",
                                 subsequent_indent="      "),
                  *textwrap.wrap(f"reason: {r.reason}", 150, initial_indent="    ", subsequent_indent="      "), ""]
    return lines
