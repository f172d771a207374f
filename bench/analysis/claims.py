"""The thesis-claims check: each claim of chapters 5-6 as a statistic on the data with a verdict.

Verdicts are computed, never written in: ``reproduced``, ``not reproduced`` or
``inconclusive`` (at this budget / with these seeds; the reason says why).
Comparisons use rliable's probability of improvement P(X > Y) with a 95%
stratified-bootstrap CI: CI above 0.5 -> X better, below -> worse, containing
0.5 -> no difference detected.
"""
from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np
import pandas as pd

from bench.analysis import stats
from bench.analysis.aggregate import Tables, final_returns, pick_label, steps_to_reach
from bench.report.figures import DP, HUMANOID, QUAD, WALKER, max_return_of

REPRODUCED, NOT_REPRODUCED, INCONCLUSIVE = "reproduced", "not reproduced", "inconclusive"
#: Fraction of the theoretical maximum that counts as "reaching" it.
REACH_FRACTION = 0.95
#: A "no difference" claim needs at least this many seeds per method to mean anything.
MIN_SEEDS_FOR_NULL = 3
#: Appendix B's step budget per task (PPO iterations x trajectories per batch x horizon; thesis.yaml).
THESIS_BUDGETS = {DP: 5000 * 16 * 6000, WALKER: 15000 * 32 * 2000, QUAD: 12000 * 32 * 2500, HUMANOID: 40000 * 32 * 2000}
#: Below this fraction of the thesis budget a negative result only says "inconclusive at this budget".
MIN_BUDGET_FRACTION = 0.5


@dataclasses.dataclass
class Claim:
    claim: str
    source: str
    statistic: str
    value: float = float("nan")
    ci_low: float = float("nan")
    ci_high: float = float("nan")
    verdict: str = INCONCLUSIVE
    reason: str = ""


def _pi_verdict(p: float, lo: float, hi: float, expect_better: bool = True) -> tuple[str, str]:
    if lo > 0.5:
        better = True
    elif hi < 0.5:
        better = False
    else:
        return INCONCLUSIVE, "the 95% CI contains 0.5: no difference detected with these seeds at this budget"
    ok = better == expect_better
    return (REPRODUCED if ok else NOT_REPRODUCED), ("CI above 0.5" if better else "CI below 0.5")


def _need(tables: Tables, task: str, method: str, variant: str | None = None, n: int = 1
          ) -> tuple[str | None, np.ndarray, str]:
    label = pick_label(tables.runs, task, method, variant)
    what = method + (f" ({variant})" if variant else "")
    if label is None:
        return None, np.zeros(0), f"no finished {what} runs on {task}"
    v = final_returns(tables.runs, task, label)
    if v.size < n:
        return label, v, f"{what} on {task} has {v.size} finished seed(s), need >= {n}"
    return label, v, ""


def _ea_and_ppo_on_dp(c: Claim, tables: Tables) -> tuple[float, dict[str, tuple[str, np.ndarray]]] | None:
    """(max_return, {"ea"/"ppo": (label, final returns)}) on the double pendulum, or None with ``c.reason`` set."""
    mr = max_return_of(tables, DP)
    if mr is None:
        c.reason = f"no max_return known for {DP}"
        return None
    runs = {}
    for m in ("ea", "ppo"):
        label, v, why = _need(tables, DP, m)
        if why:
            c.reason = why
            return None
        runs[m] = (label, v)
    return mr, runs


def claim_dp_max(tables: Tables, reps: int, seed: int) -> Claim:
    c = Claim("EA and PPO both reach the double pendulum's theoretical maximum", "5.1, fig 5.2",
              f"min over EA, PPO of mean final return / max_return (reached: >= {REACH_FRACTION})")
    got = _ea_and_ppo_on_dp(c, tables)
    if got is None:
        return c
    mr, runs = got
    ratios = {m: stats.interval_estimates({m: (v / mr)[:, None]}, ("mean",), reps=reps, seed=seed).iloc[0]
              for m, (_, v) in runs.items()}
    worst = min(ratios.values(), key=lambda e: e.value)
    c.value, c.ci_low, c.ci_high = worst.value, worst.ci_low, worst.ci_high
    detail = ", ".join(f"{m.upper()} {e.value:.3f} [{e.ci_low:.3f}, {e.ci_high:.3f}]" for m, e in ratios.items())
    if all(e.value >= REACH_FRACTION for e in ratios.values()):
        c.verdict = REPRODUCED
    elif any(e.ci_high < REACH_FRACTION for e in ratios.values()):
        c.verdict = NOT_REPRODUCED
    else:
        c.verdict = INCONCLUSIVE
    c.reason = detail
    return c


def claim_dp_ea_faster(tables: Tables, reps: int, seed: int) -> Claim:
    c = Claim("EA needs fewer env steps than PPO to solve the double pendulum", "5.1, fig 5.2 caption",
              f"P(EA reaches {REACH_FRACTION:.0%} of max_return in fewer env steps than PPO)")
    got = _ea_and_ppo_on_dp(c, tables)
    if got is None:
        return c
    mr, runs = got
    steps = {}
    for m, (label, _) in runs.items():
        ids = tables.runs[(tables.runs.task == DP) & (tables.runs.label == label)].sort_values("seed").run_id
        steps[m] = np.array([steps_to_reach(tables.curves, r, REACH_FRACTION * mr) for r in ids])
    if not any(np.isfinite(s).any() for s in steps.values()):
        c.reason = f"neither method reached {REACH_FRACTION:.0%} of the maximum within the budget"
        return c
    never = 1e18  # a run that never reaches the level is slower than any that does
    ea, ppo = (np.where(np.isfinite(s), s, never) for s in (steps["ea"], steps["ppo"]))
    c.value, c.ci_low, c.ci_high = stats.probability_of_improvement(-ea, -ppo, reps=reps, seed=seed)
    c.verdict, why = _pi_verdict(c.value, c.ci_low, c.ci_high)
    fmt = lambda s: "/".join("never" if not np.isfinite(x) else f"{x:,.0f}" for x in s)  # noqa: E731
    c.reason = f"{why}; steps EA {fmt(steps['ea'])}, PPO {fmt(steps['ppo'])}"
    return c


def _pi_claim(tables: Tables, task: str, x: tuple[str, str | None], y: tuple[str, str | None], text: str,
              source: str, reps: int, seed: int, xs: np.ndarray | None = None) -> Claim:
    xn = x[0] + (f" {x[1]}" if x[1] else "")
    yn = y[0] + (f" {y[1]}" if y[1] else "")
    c = Claim(text, source, f"P({xn} > {yn}) of final return on {task.split('/')[-1]}")
    if xs is None:
        _, xs, why = _need(tables, task, *x)
        if why:
            c.reason = why
            return c
    _, ys, why = _need(tables, task, *y)
    if why:
        c.reason = why
        return c
    if xs.size == 0:
        c.reason = f"no {xn} scores on {task}"
        return c
    c.value, c.ci_low, c.ci_high = stats.probability_of_improvement(xs, ys, reps=reps, seed=seed)
    c.verdict, why = _pi_verdict(c.value, c.ci_low, c.ci_high)
    c.reason = f"{why}; {xs.size} vs {ys.size} seeds"
    return c


def claim_walker_ppo_beats_ea(tables: Tables, reps: int, seed: int) -> Claim:
    return _pi_claim(tables, WALKER, ("ppo", None), ("ea", "ffnn"), "PPO beats EA on walker2d in the long run",
                     "5.2, fig 5.4", reps, seed)


def best_candidate_returns(tables: Tables, task: str) -> np.ndarray:
    """Per hybrid seed, the best candidate's final return (extras/candidates, else candidate curves)."""
    label = pick_label(tables.runs, task, "hybrid")
    if label is None:
        return np.zeros(0)
    runs = tables.runs[(tables.runs.task == task) & (tables.runs.label == label)]
    ca = tables.candidates
    out = []
    for r in runs.sort_values("seed").itertuples():
        sel = ca[ca.run_id == r.run_id] if not ca.empty else ca
        if len(sel) and "final_return" in sel.columns:
            out.append(float(sel.final_return.max()))
            continue
        cur = tables.curves[(tables.curves.run_id == r.run_id) & tables.curves.curve.str.startswith("candidate-")]
        if len(cur):
            out.append(float(cur.sort_values("env_steps").groupby("curve").return_mean.last().max()))
    return np.asarray(out)


def claim_walker_hybrid_beats_ppo(tables: Tables, reps: int, seed: int) -> Claim:
    best = best_candidate_returns(tables, WALKER)
    c = _pi_claim(tables, WALKER, ("hybrid best candidate", None), ("ppo", None),
                  "The best hybrid candidate beats PPO on walker2d", "5.2, fig 5.5", reps, seed, xs=best)
    if best.size == 0 and not c.reason.startswith("no finished ppo"):
        c.reason = f"no finished hybrid runs with candidates on {WALKER}"
    return c


def _alike_claim(tables: Tables, task: str, methods: list[str], text: str, source: str, reps: int,
                 seed: int, allow_worse: str | None = None) -> Claim:
    """Claim of no difference: every pairwise P(improvement) CI contains 0.5 (``allow_worse``: that
    method may also be significantly worse, e.g. 'the hybrid adds nothing')."""
    c = Claim(text, source, "max |P(X > Y) - 0.5| over pairs " + ", ".join(methods))
    vals = {}
    for m in methods:
        _, v, why = _need(tables, task, m, n=MIN_SEEDS_FOR_NULL)
        if why:
            c.reason = why + " (a no-difference claim needs enough seeds to be able to see one)"
            return c
        vals[m] = v
    worst, verdict, notes = None, REPRODUCED, []
    for i, a in enumerate(methods):
        for b in methods[i + 1:]:
            p, lo, hi = stats.probability_of_improvement(vals[a], vals[b], reps=reps, seed=seed)
            notes.append(f"P({a}>{b}) {p:.2f} [{lo:.2f}, {hi:.2f}]")
            if worst is None or abs(p - 0.5) > abs(worst[0] - 0.5):
                worst = (p, lo, hi)
            if lo > 0.5 or hi < 0.5:
                worse = b if lo > 0.5 else a
                if worse != allow_worse:
                    verdict = NOT_REPRODUCED
    c.value, c.ci_low, c.ci_high = worst
    c.verdict = verdict
    c.reason = "; ".join(notes)
    return c


def claim_quadruped_alike(tables: Tables, reps: int, seed: int) -> Claim:
    return _alike_claim(tables, QUAD, ["ea", "ppo", "hybrid"], "EA, PPO and the hybrid are alike on the quadruped",
                        "5.3", reps, seed)


def claim_humanoid_hybrid_nothing(tables: Tables, reps: int, seed: int) -> Claim:
    return _alike_claim(tables, HUMANOID, ["hybrid", "ppo"], "The hybrid adds nothing over PPO on the humanoid",
                        "5.4, fig 5.10", reps, seed, allow_worse="hybrid")


def claim_rnn_beats_ffnn(tables: Tables, reps: int, seed: int) -> Claim:
    return _pi_claim(tables, WALKER, ("ea", "rnn"), ("ea", "ffnn"), "An RNN beats an FFNN with EA on walker2d",
                     "6.5, fig 6.2", reps, seed)


CLAIMS: list[Callable[[Tables, int, int], Claim]] = [
    claim_dp_max, claim_dp_ea_faster, claim_walker_ppo_beats_ea, claim_walker_hybrid_beats_ppo,
    claim_quadruped_alike, claim_humanoid_hybrid_nothing, claim_rnn_beats_ffnn,
]


CLAIM_TASKS = {claim_dp_max: DP, claim_dp_ea_faster: DP, claim_walker_ppo_beats_ea: WALKER,
               claim_walker_hybrid_beats_ppo: WALKER, claim_quadruped_alike: QUAD,
               claim_humanoid_hybrid_nothing: HUMANOID, claim_rnn_beats_ffnn: WALKER}


def check_claims(tables: Tables, reps: int = stats.DEFAULT_REPS, seed: int = stats.DEFAULT_SEED,
                 min_budget_fraction: float = MIN_BUDGET_FRACTION) -> pd.DataFrame:
    """One row per thesis claim: claim, source, statistic, value, ci_low, ci_high, verdict, reason.

    A "not reproduced" from runs with less than ``min_budget_fraction`` of the thesis's
    step budget on the claim's task becomes "inconclusive" (at this budget), with the reason.
    """
    rows = []
    for fn in CLAIMS:
        try:
            c = fn(tables, reps, seed)
        except Exception as e:  # one claim's bad data must not hide the others
            c = Claim(fn.__doc__ or fn.__name__, "", fn.__name__, reason=f"error: {type(e).__name__}: {e}")
        if c.verdict == NOT_REPRODUCED:
            _budget_check(c, tables, CLAIM_TASKS.get(fn), min_budget_fraction)
        rows.append(dataclasses.asdict(c))
    return pd.DataFrame(rows)


def _budget_check(c: Claim, tables: Tables, task: str | None, min_fraction: float) -> None:
    """A claim about the thesis's budgets cannot be refuted far below them: downgrade to inconclusive."""
    if task is None or task not in THESIS_BUDGETS or tables.runs.empty or min_fraction <= 0:
        return
    b = pd.to_numeric(tables.runs.loc[tables.runs.task == task, "budget_env_steps"], errors="coerce").max()
    if pd.notna(b) and b < min_fraction * THESIS_BUDGETS[task]:
        c.verdict = INCONCLUSIVE
        c.reason = (f"not reproduced at {int(b):,} env steps per run = {100 * b / THESIS_BUDGETS[task]:.3g}% of "
                    f"the thesis budget ({THESIS_BUDGETS[task]:,}): inconclusive at this budget; " + c.reason)
