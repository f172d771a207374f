"""The claims check: each evidence rule on a table of synthetic evidence, and end to end on tables."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from synthetic import SynthRun, make_thesis_results, write_runs

from bench.analysis import aggregate, claims

REPS = 200
DP, W, Q, H = "thesis/double_pendulum", "thesis/walker2d", "thesis/quadruped", "thesis/humanoid"
FULL = {t: 100_000 for t in (DP, W, Q, H)}  # synthetic runs have 100k steps: judge them as the full budget

SEP5 = (np.array([1.0, 1.1, 1.2, 1.3, 1.4]), np.array([0.0, 0.1, 0.2, 0.3, 0.4]))
#: (case, x, y, budget fraction, verdict of "x beats y", verdict of "x and y are alike", text in the reason)
TABLE = [
    ("1 vs 1", [1.0], [0.0], 1.0, claims.INCONCLUSIVE, claims.INCONCLUSIVE, "needs >= 5"),
    ("3 vs 3 fully separated", [1.0, 1.1, 1.2], [0.0, 0.1, 0.2], 1.0, claims.INCONCLUSIVE, claims.INCONCLUSIVE,
     "has 3 finished in-budget seed(s), needs >= 5"),
    ("5 vs 5 separated, full budget", *SEP5, 1.0, claims.REPRODUCED, claims.NOT_REPRODUCED, "MWU p = 0.00794"),
    ("5 vs 5 separated, reversed", SEP5[1], SEP5[0], 1.0, claims.NOT_REPRODUCED, claims.NOT_REPRODUCED, "worse"),
    ("equivalent within the margin", [0.50, 0.51, 0.52, 0.53, 0.54], [0.51, 0.52, 0.53, 0.50, 0.52], 1.0,
     claims.NOT_REPRODUCED, claims.REPRODUCED, "equivalent within 0.1"),
    ("overlapping, wide", [0.0, 0.6, 0.2, 0.9, 0.4], [0.5, 0.1, 0.8, 0.3, 0.7], 1.0, claims.INCONCLUSIVE,
     claims.INCONCLUSIVE, "undecided"),
    ("5 vs 5 separated, below budget", *SEP5, 0.01, claims.INCONCLUSIVE, claims.INCONCLUSIVE,
     "this claim needs >= 50%"),
]


@pytest.mark.parametrize("case,x,y,frac,beats,alike,text", TABLE, ids=[r[0] for r in TABLE])
def test_evidence_table(case, x, y, frac, beats, alike, text):
    budget = 1000.0
    xs, ys = claims.Side("x", np.asarray(x, float), frac * budget), claims.Side("y", np.asarray(y, float), frac * budget)
    d = claims.decide_difference(claims.Claim("x beats y", "", ""), xs, ys, claims.LONG_RUN_FRACTION, budget,
                                 REPS, 0, margin=claims.EQUIV_MARGIN)
    a = claims.decide_alike(claims.Claim("x and y alike", "", ""), [xs, ys], claims.LONG_RUN_FRACTION, budget, REPS, 0)
    assert (d.verdict, a.verdict) == (beats, alike), (d.reason, a.reason)
    assert text in d.reason + " " + a.reason
    assert d.seeds == f"x {len(x)}, y {len(y)}" and d.budget_fraction == pytest.approx(frac)


def test_the_bootstrap_ci_alone_would_decide_3_vs_3():
    # the reason the exact test is required: the CI collapses to [1, 1] without overlap at any n
    p, lo, hi = claims.stats.probability_of_improvement([1.0, 1.1, 1.2], [0.0, 0.1, 0.2], reps=REPS)
    assert (p, lo, hi) == (1.0, 1.0, 1.0)
    assert claims.mann_whitney([1.0, 1.1, 1.2], [0.0, 0.1, 0.2]) == pytest.approx(0.1)  # 2 / C(6, 3)
    assert claims.mann_whitney(*SEP5) == pytest.approx(2 / 252)


def test_tost_hand_computed():
    # zero spread: inside the margin -> p 0, outside -> 1
    assert claims.tost(np.full(5, 0.5), np.full(5, 0.55), 0.1) == 0.0
    assert claims.tost(np.full(5, 0.5), np.full(5, 0.7), 0.1) == 1.0
    # symmetric case: d = 0, se = sqrt(2 * var / 5); p = 1 - T_df(margin / se)
    from scipy.stats import t
    x, y = np.array([0.0, 0.1, 0.2, 0.3, 0.4]), np.array([0.0, 0.1, 0.2, 0.3, 0.4])
    se = np.sqrt(2 * x.var(ddof=1) / 5)
    assert claims.tost(x, y, 0.1) == pytest.approx(1 - t.cdf(0.1 / se, 8))


def _check(tmp_path, runs, budgets=FULL):
    return claims.check_claims(aggregate.load_tables(write_runs(tmp_path, runs)), reps=REPS,
                               thesis_budgets=budgets).set_index("claim")


@pytest.fixture(scope="module")
def thesis_like(tmp_path_factory):
    t = aggregate.load_tables(make_thesis_results(tmp_path_factory.mktemp("r"), seeds=5))
    return claims.check_claims(t, reps=REPS, thesis_budgets=FULL).set_index("claim")


EXPECTED = {  # thesis-like data (tests/synthetic.py) at the full budget, 5 seeds
    "EA and PPO both reach the double pendulum's theoretical maximum": claims.REPRODUCED,
    "EA needs fewer env steps than PPO to solve the double pendulum": claims.REPRODUCED,
    "PPO beats EA on walker2d in the long run": claims.REPRODUCED,
    "The best hybrid candidate beats PPO on walker2d": claims.REPRODUCED,
    "One walker2d niche ends far worse than plain PPO": claims.REPRODUCED,
    "EA, PPO and the hybrid are alike on the quadruped": claims.REPRODUCED,
    "EA and PPO are even on the humanoid": claims.REPRODUCED,
    "The hybrid adds nothing over PPO on the humanoid": claims.REPRODUCED,
    # the other side of the thesis's humanoid contradiction: hybrid == PPO refutes "best"
    "The hybrid achieves the best results on the humanoid": claims.NOT_REPRODUCED,
    # 6.1 against 5.3/5.4: on the quadruped and the humanoid the hybrid is equivalent to the EA
    "The hybrid beats the EA on every task": claims.NOT_REPRODUCED,
    "An RNN beats an FFNN with EA on walker2d": claims.REPRODUCED,
}


def test_thesis_like_data_verdicts(thesis_like):
    assert set(thesis_like.index) == set(EXPECTED)
    got = thesis_like.verdict.to_dict()
    assert got == EXPECTED, thesis_like.loc[[k for k in EXPECTED if got[k] != EXPECTED[k]], "reason"].to_dict()
    assert thesis_like.loc["PPO beats EA on walker2d in the long run", "p_value"] == pytest.approx(2 / 252)
    hb = thesis_like.loc["The best hybrid candidate beats PPO on walker2d"]
    assert "equal PPO steps" in hb.reason and "EA phase cost a median 30,000 env steps" in hb.reason
    for name in ("The hybrid adds nothing over PPO on the humanoid", "The hybrid achieves the best results on the humanoid"):
        assert "fig 5.10" in thesis_like.loc[name, "reason"] and "6.1" in thesis_like.loc[name, "reason"]
    assert (thesis_like.budget_fraction.dropna() == 1.0).all()


def test_smoke_like_data_is_inconclusive_with_the_missing_evidence_named(tmp_path):
    # 2 seeds at 20k steps on the real thesis budgets, as the smoke profile
    runs = []
    for s in range(2):
        runs += [SynthRun(DP, "ea", s, 7200.0, budget=20_000, eval_every=10_000),
                 SynthRun(DP, "ppo", s, 500.0 + s, budget=20_000, eval_every=10_000),
                 SynthRun(W, "ea", s, 50.0 + s, budget=20_000, eval_every=10_000),
                 SynthRun(W, "ppo", s, 10.0 + s, budget=20_000, eval_every=10_000),
                 SynthRun(W, "hybrid", s, 30.0, budget=20_000, eval_every=10_000, candidates=[(0, 90.0 + s), (1, 5.0)])]
    df = _check(tmp_path, runs, budgets=None)
    assert set(df.verdict) == {claims.INCONCLUSIVE}, df.verdict
    for name, r in df.iterrows():
        assert "needs >= 5" in r.reason or "no finished in-budget" in r.reason, (name, r.reason)
    assert "needs >= 5" in df.loc["PPO beats EA on walker2d in the long run", "reason"]
    assert "this claim needs >= 50%" in df.loc["PPO beats EA on walker2d in the long run", "reason"]


def test_reach_is_positive_at_any_budget_negative_only_at_full(tmp_path):
    reached = [SynthRun(DP, m, s, 7200.0, tau=1e3) for s in range(5) for m in ("ea", "ppo")]
    small = {DP: 1e9}
    df = _check(tmp_path / "a", reached, budgets=small)
    assert df.loc["EA and PPO both reach the double pendulum's theoretical maximum", "verdict"] == claims.REPRODUCED
    short = [SynthRun(DP, m, s, 3000.0 + s) for s in range(5) for m in ("ea", "ppo")]
    r = _check(tmp_path / "b", short, budgets=small).loc["EA and PPO both reach the double pendulum's theoretical maximum"]
    assert r.verdict == claims.INCONCLUSIVE and "needs the full budget" in r.reason
    r = _check(tmp_path / "c", short).loc["EA and PPO both reach the double pendulum's theoretical maximum"]
    assert r.verdict == claims.NOT_REPRODUCED


def test_a_claim_that_raises_is_an_error_and_the_others_still_run(tmp_path, monkeypatch):
    def boom(*a, **k):
        raise RuntimeError("synthetic bug")
    monkeypatch.setattr(claims, "CLAIMS", [boom, claims.claim_rnn_beats_ffnn])
    df = claims.check_claims(aggregate.load_tables(tmp_path / "none"), reps=REPS)
    assert list(df.verdict) == [claims.ERROR, claims.INCONCLUSIVE]
    assert "RuntimeError: synthetic bug" in df.reason.iloc[0]


def test_candidates_fall_back_to_the_env_step_meter_and_say_so(tmp_path):
    runs = [SynthRun(W, "ppo", s, 7000.0 + s) for s in range(5)]
    runs += [SynthRun(W, "hybrid", s, 8000.0, candidates=[(0, 8000.0 + s), (1, 7500.0)]) for s in range(5)]
    t = aggregate.load_tables(write_runs(tmp_path, runs))
    t.curves = t.curves.drop(columns=["ppo_steps"])
    x, y, how = claims.candidate_scores(t, W, "best")
    assert "no ppo_steps column" in how and x.values.size == 5
    assert np.allclose(np.sort(x.values), np.sort(t.candidates.groupby("run_id").final_return.max().to_numpy()))


def test_hybrid_candidate_is_chosen_on_validation_not_on_the_evaluation_returns():
    """The 'best' candidate compared with PPO is the one best on validation episodes (extras
    candidates.final_validation), even when another candidate scores higher on the evaluation seeds."""
    from bench.analysis.aggregate import Tables
    from bench.analysis.claims import candidate_scores

    w = "thesis/walker2d"
    runs = pd.DataFrame({"run_id": ["h0", "p0"], "task": [w, w], "label": ["hybrid", "ppo"],
                         "method": ["hybrid", "ppo"], "variant": ["ffnn", "ffnn"], "seed": [0, 0],
                         "budget_env_steps": [5000, 1000], "final_return_mean": [0.0, 50.0]})
    rows = []
    for k, final in enumerate([300.0, 100.0]):   # candidate-0 is best on the evaluation seeds
        for ps, r in [(0, 10.0), (1000, final)]:
            rows.append({"run_id": "h0", "curve": f"candidate-{k}", "env_steps": 1000 + k * 2000 + ps,
                         "ppo_steps": ps, "return_mean": r})
    rows += [{"run_id": "p0", "curve": "main", "env_steps": s, "ppo_steps": np.nan, "return_mean": r}
             for s, r in [(0, 0.0), (1000, 50.0)]]
    curves = pd.DataFrame(rows)
    curves_ps = curves.copy()
    cand = pd.DataFrame({"run_id": ["h0", "h0"], "candidate": [0, 1], "curve": ["candidate-0", "candidate-1"],
                         "final_validation": [20.0, 80.0], "ea_steps": [1000, 1000]})  # candidate-1 wins validation
    empty = pd.DataFrame()
    # ppo_steps on candidate curves only (PPO's main curve has none): the reader checks the candidates'
    curves_ps.loc[curves_ps.curve == "main", "ppo_steps"] = np.nan
    t = Tables(runs=runs, curves=curves_ps, excluded=empty, niches=empty, candidates=cand, provenance=[])
    best, ppo, how = candidate_scores(t, w, "best")
    assert best.values.tolist() == [100.0] and ppo.values.tolist() == [50.0]
    assert "chosen on validation episodes" in how
    worst, _, _ = candidate_scores(t, w, "worst")
    assert worst.values.tolist() == [300.0]          # worst on validation is candidate-0
    # without validation numbers it falls back to the evaluation returns, and says so
    t2 = Tables(runs=runs, curves=curves_ps, excluded=empty, niches=empty, candidates=cand.drop(columns="final_validation"),
                provenance=[])
    best2, _, how2 = candidate_scores(t2, w, "best")
    assert best2.values.tolist() == [300.0] and "no validation numbers" in how2
