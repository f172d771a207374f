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
    assert claims.mann_whitney([1.0, 1.1, 1.2], [0.0, 0.1, 0.2]).p_value == pytest.approx(0.1)  # 2 / C(6, 3)
    assert claims.mann_whitney(*SEP5).p_value == pytest.approx(2 / 252)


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
    # best (worst) of 5 candidates against the best (worst) of 5 PPO runs: 5 PPO seeds are one group
    "The best hybrid candidate beats PPO on walker2d": claims.INCONCLUSIVE,
    "One walker2d niche ends far worse than plain PPO": claims.INCONCLUSIVE,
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
    # the synthetic candidates run 70k PPO steps, plain PPO 100k: both are chosen at their ends, so no
    # like-with-like comparison at equal PPO steps exists
    assert "would not compare like with like" in hb.reason and hb.verdict == claims.INCONCLUSIVE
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
    broken = claims.ClaimSpec("a broken claim", "x", "quote", "no_such_kind", DP, (claims.EA,))
    monkeypatch.setattr(claims, "CLAIMS", [broken, claims.CLAIMS[-1]])
    df = claims.check_claims(aggregate.load_tables(tmp_path / "none"), reps=REPS)
    assert list(df.verdict) == [claims.ERROR, claims.INCONCLUSIVE]
    assert "KeyError" in df.reason.iloc[0] and "no_such_kind" in df.reason.iloc[0]


def test_candidates_fall_back_to_the_env_step_meter_and_say_so(tmp_path):
    runs = [SynthRun(W, "ppo", s, 7000.0 + s) for s in range(10)]
    runs += [SynthRun(W, "hybrid", s, 8000.0, candidates=[(0, 8000.0 + s), (1, 7500.0)]) for s in range(5)]
    t = aggregate.load_tables(write_runs(tmp_path, runs))
    t.curves = t.curves.drop(columns=["ppo_steps"])
    x, _, how = claims.candidate_scores(t, W, "best")
    assert "no ppo_steps column" in how and x.values.size == 5 and "5 pair(s) of 5 hybrid runs" in how
    assert np.allclose(np.sort(x.values), np.sort(t.candidates.groupby("run_id").final_return.max().to_numpy()))


def test_hybrid_candidate_is_chosen_on_validation_not_on_the_evaluation_returns(tmp_path):
    """The best (worst) candidate is the one best (worst) on validation episodes, even when another
    scores higher on the evaluation seeds; PPO's runs, K at a time, are chosen the same way."""
    # candidate 0 is best on evaluation (9000) but worst on validation; candidate 1 wins validation
    hy = [SynthRun(W, "hybrid", s, 8000.0, candidates=[(0, 9000.0), (1, 7000.0)], validation=False) for s in range(2)]
    ppo = [SynthRun(W, "ppo", s, 6000.0 + 100 * s, budget=70_000) for s in range(4)]  # = the candidates' PPO steps
    t = aggregate.load_tables(write_runs(tmp_path, hy + ppo))
    ca = t.candidates.copy()
    ca["final_validation"] = np.where(ca.candidate == 0, 10.0, 20.0)
    t.candidates = ca
    best, ppo_best, how = claims.candidate_scores(t, W, "best")
    assert best.values.size == 2 and np.all(np.abs(best.values - 7000.0) < 500)  # candidate 1, not 0
    worst, ppo_worst, _ = claims.candidate_scores(t, W, "worst")
    assert np.all(np.abs(worst.values - 9000.0) < 500)
    # PPO: seeds (0, 1) and (2, 3) form the groups of K = 2; the validation returns follow the finals
    assert ppo_best.values.size == 2 and ppo_best.values[0] > ppo_worst.values[0]
    assert "the best of its K candidates chosen on validation episodes" in how and "(K = 2)" in how
    assert "2 pair(s) of 2 hybrid runs from 4 PPO runs" in how
    # without candidate validation numbers the side is empty, and the claim says why
    t.candidates = ca.drop(columns="final_validation")
    b2, _, how2 = claims.candidate_scores(t, W, "best")
    assert b2.values.size == 0 and "no candidate validation numbers" in how2


def test_exact_test_is_exact_with_ties():
    # 5 vs 5 small integers with ties: the asymptotic p is < 0.05, the exact permutation p = 20/252 is not
    from scipy.stats import mannwhitneyu
    x, y = np.array([1.0, 1, 1, 2, 2]), np.array([0.0, 0, 0, 1, 1])
    assert mannwhitneyu(x, y, method="asymptotic").pvalue < 0.05
    mw = claims.mann_whitney(x, y)
    assert mw.p_value == pytest.approx(20 / 252) and "exact permutation" in mw.method and "mid-ranks" in mw.method
    c = claims.decide_difference(claims.Claim("x beats y", "", ""), claims.Side("x", x, 1000.0),
                                 claims.Side("y", y, 1000.0), claims.LONG_RUN_FRACTION, 1000.0, REPS, 0)
    assert c.ci_low > 0.5  # the CI alone would decide
    assert c.verdict == claims.INCONCLUSIVE and "exact permutation (252 splits)" in c.test


def _dp(method, seeds, final, tau, budget, every, **kw):
    return [SynthRun(DP, method, s, final, tau=tau, budget=budget, eval_every=every, noise=0.002, **kw) for s in seeds]


def test_steps_to_reach_censors_a_run_at_its_own_budget(tmp_path):
    # PPO given 100k steps never reaches; the EA, given 8M, reaches after ~3M: no evidence that the EA is faster
    runs = _dp("ea", range(5), 7200.0, 1e6, 8_000_000, 250_000) + _dp("ppo", range(5), 3000.0, 1e6, 100_000, 25_000)
    r = _check(tmp_path, runs, budgets={DP: 1e9}).loc["EA needs fewer env steps than PPO to solve the double pendulum"]
    assert r.verdict == claims.INCONCLUSIVE, r.reason
    assert "never (censored at 100,000)" in r.reason and "25 of 25 pairs undecided" in r.reason
    assert "Gehan" in r.test and r.p_value == pytest.approx(1.0)


@pytest.mark.parametrize("fine,coarse", [("ea", "ppo"), ("ppo", "ea")])
def test_steps_to_reach_does_not_depend_on_how_often_each_side_is_evaluated(tmp_path, fine, coarse):
    # the same learning curves, one side evaluated every 10k env steps, the other every 500k
    runs = (_dp(fine, range(10), 7200.0, 1e6, 8_000_000, 10_000)
            + _dp(coarse, range(10), 7200.0, 1e6, 8_000_000, 500_000))
    r = _check(tmp_path, runs, budgets={DP: 1e9}).loc["EA needs fewer env steps than PPO to solve the double pendulum"]
    assert r.verdict == claims.INCONCLUSIVE, r.reason
    assert "read-out error <= 500,000 env steps" in r.reason


def test_steps_to_reach_decides_a_real_difference(tmp_path):
    runs = _dp("ea", range(10), 7200.0, 3e5, 8_000_000, 250_000) + _dp("ppo", range(10), 7200.0, 3e6, 20_000_000,
                                                                       250_000)
    df = _check(tmp_path, runs, budgets={DP: 1e9})
    r = df.loc["EA needs fewer env steps than PPO to solve the double pendulum"]
    assert r.verdict == claims.REPRODUCED and r.ci_low > 0.5 and r.p_value < 1e-4, r.reason
    # the crossing of 95% of 7200 by 7200 (1 - exp(-t / 3e5)) is at t = 3e5 ln 20 = 898,720 (+- the read-out)
    assert "exact permutation (184,756 splits)" in r.test
    back = _check(tmp_path / "b", [dataclasses_replace(x, method="ppo" if x.method == "ea" else "ea") for x in runs],
                  budgets={DP: 1e9}).loc["EA needs fewer env steps than PPO to solve the double pendulum"]
    assert back.verdict == claims.NOT_REPRODUCED, back.reason


def test_crossing_interpolates_between_evaluations():
    g = pd.DataFrame({"env_steps": [0, 100, 200, 300], "return_mean": [0.0, 40.0, 80.0, 100.0]})
    c = claims.crossing(g, 60.0)
    assert (c.lo, c.hi, c.estimate) == (100.0, 200.0, 150.0)
    never = claims.crossing(g, 200.0)
    assert (never.lo, never.hi) == (300.0, float("inf"))
    first = claims.crossing(g, -1.0)
    assert (first.lo, first.hi) == (0.0, 0.0)


def dataclasses_replace(r, **kw):
    import dataclasses
    return dataclasses.replace(r, **kw)


def test_best_of_k_with_no_hybrid_effect_is_not_decided(tmp_path):
    # every candidate and every PPO run from one distribution: 8 hybrid seeds x 5 candidates, 40 PPO runs
    rng = np.random.default_rng(3)
    hy = [SynthRun(W, "hybrid", s, 5000.0, candidates=[(k, float(v)) for k, v in enumerate(rng.normal(5000, 500, 5))],
                   validation_noise=0.02, tau=1e3) for s in range(8)]
    ppo = [SynthRun(W, "ppo", s, float(v), validation_noise=0.02, tau=1e3, budget=70_000)
           for s, v in enumerate(rng.normal(5000, 500, 40))]
    df = _check(tmp_path, hy + ppo)
    r = df.loc["The best hybrid candidate beats PPO on walker2d"]
    assert r.verdict != claims.REPRODUCED, r.reason
    assert r.seeds == "hybrid best candidate 8, PPO best of 5 runs 8"
    assert df.loc["One walker2d niche ends far worse than plain PPO", "verdict"] != claims.REPRODUCED


def test_best_of_k_decides_a_real_hybrid_effect_and_needs_validation(tmp_path):
    rng = np.random.default_rng(4)
    hy = [SynthRun(W, "hybrid", s, 8000.0, candidates=[(k, float(v)) for k, v in enumerate(rng.normal(8000, 300, 5))])
          for s in range(5)]
    ppo = [SynthRun(W, "ppo", s, float(v), budget=70_000) for s, v in enumerate(rng.normal(5000, 300, 25))]
    r = _check(tmp_path / "a", hy + ppo).loc["The best hybrid candidate beats PPO on walker2d"]
    assert r.verdict == claims.REPRODUCED, r.reason
    # the same runs without PPO validation returns: inconclusive, naming why
    ppo_nv = [dataclasses_replace(p, validation=False) for p in ppo]
    r = _check(tmp_path / "b", hy + ppo_nv).loc["The best hybrid candidate beats PPO on walker2d"]
    assert r.verdict == claims.INCONCLUSIVE and "25 of 25 PPO runs have no final validation return" in r.reason


def test_alike_needs_a_performance_floor():
    # both near the random score (normalised ~0.004): TOST alone would call them equivalent
    x = claims.Side("ea", np.array([0.004, 0.0041, 0.0039, 0.004, 0.0042]), 1000.0)
    y = claims.Side("ppo", np.array([0.0041, 0.004, 0.0038, 0.0041, 0.004]), 1000.0)
    assert claims.tost(x.values, y.values, claims.EQUIV_MARGIN) < 1e-6
    c = claims.decide_alike(claims.Claim("alike", "", ""), [x, y], claims.LONG_RUN_FRACTION, 1000.0, REPS, 0)
    assert c.verdict == claims.INCONCLUSIVE and "below the floor 0.1" in c.reason
    # and "beats" is not refuted by an equivalence below the floor either
    d = claims.decide_difference(claims.Claim("x beats y", "", ""), x, y, claims.LONG_RUN_FRACTION, 1000.0, REPS, 0,
                                 margin=claims.EQUIV_MARGIN)
    assert d.verdict == claims.INCONCLUSIVE and "below the floor" in d.reason


def test_alike_is_refuted_only_by_a_difference_outside_the_margin():
    # a negligible but significant gap (0.02 < margin 0.1): equivalent, not refuted
    x = claims.Side("a", 0.50 + 0.001 * np.arange(10), 1000.0)
    y = claims.Side("b", 0.52 + 0.001 * np.arange(10), 1000.0)
    assert claims.mann_whitney(x.values, y.values).p_value < 1e-4
    c = claims.decide_alike(claims.Claim("alike", "", ""), [x, y], claims.LONG_RUN_FRACTION, 1000.0, REPS, 0)
    assert c.verdict == claims.REPRODUCED, c.reason
    lo, hi = claims.difference_ci(x.values, y.values)
    assert lo == pytest.approx(-0.02 - 2.1009 * np.sqrt(2 * x.values.var(ddof=1) / 10), rel=1e-3) and hi < 0
    # a gap whose CI lies outside the margin refutes it
    z = claims.Side("c", 0.80 + 0.001 * np.arange(10), 1000.0)
    c = claims.decide_alike(claims.Claim("alike", "", ""), [x, z], claims.LONG_RUN_FRACTION, 1000.0, REPS, 0)
    assert c.verdict == claims.NOT_REPRODUCED and "outside +-0.1" in c.reason


def test_budget_fraction_reads_the_steps_trained_not_the_declared_budget(tmp_path):
    # declared 960M env steps, stopped by a 3 s wall-clock limit after 3,384
    runs = []
    for s in range(5):
        kw = {"budget": 960_000_000, "eval_every": 1_000, "steps_used": 3_384, "stopped_by": "wall_s", "wall_limit": 3.0}
        runs += [SynthRun(W, "ppo", s, 7000.0 + s, **kw), SynthRun(W, "ea", s, 3000.0 + s, **kw)]
    r = _check(tmp_path, runs, budgets=None).loc["PPO beats EA on walker2d in the long run"]
    assert r.verdict == claims.INCONCLUSIVE
    assert r.budget_env_steps == 3_384 and r.budget_fraction == pytest.approx(3_384 / 960_000_000)
    assert "trained 3,384 env steps" in r.reason and "5 PPO run(s) stopped by their wall-clock limit" in r.reason


def test_claims_are_declarations():
    # one declaration per claim gives its rule, its summary and its decision; budgets from appendix B
    assert len(claims.CLAIMS) == 11 and len({c.claim for c in claims.CLAIMS}) == 11
    for spec in claims.CLAIMS:
        assert spec.kind in claims.KINDS and spec.rule() and spec.quote in spec.summary()
    from algorithms.ppo import appendix_b_budget
    assert claims.THESIS_BUDGETS == {DP: 5000 * 16 * 6000, W: 15000 * 32 * 2000, Q: 12000 * 32 * 2500,
                                     H: 40000 * 32 * 2000}
    assert appendix_b_budget(W) == 960_000_000
    import inspect

    import bench.analysis.claims as mod
    assert "bench.report" not in inspect.getsource(mod)


def test_a_noisy_plateau_near_the_level_does_not_favour_the_side_evaluated_more_often(tmp_path):
    # identical curves levelling off just under 95% of the maximum (noise 1%): the side evaluated every
    # 1,000 steps gets 25x the chances to touch the level; on one common grid both get the same
    for n_seeds, level in ((5, 0.935), (10, 0.94)):
        runs = [SynthRun(DP, m, s, level * 7200, tau=3e3, noise=0.01, eval_every=every)
                for s in range(n_seeds) for m, every in (("ea", 1_000), ("ppo", 25_000))]
        r = _check(tmp_path / str(n_seeds), runs, budgets={DP: 1e9}).loc[
            "EA needs fewer env steps than PPO to solve the double pendulum"]
        assert r.verdict == claims.INCONCLUSIVE, r.reason
        assert "one grid of 25,000 env steps" in r.reason


def test_best_of_k_pairs_each_hybrid_run_with_as_many_ppo_runs_as_it_had_candidates(tmp_path):
    # 9 hybrid runs with 8 candidates, 1 with a single one; everything from one distribution
    rng = np.random.default_rng(5)
    hy = [SynthRun(W, "hybrid", s, 5000.0, tau=1e3, validation_noise=0.02,
                   candidates=[(k, float(v)) for k, v in enumerate(rng.normal(5000, 500, 1 if s == 0 else 8))])
          for s in range(10)]
    ppo = [SynthRun(W, "ppo", s, float(v), tau=1e3, budget=70_000, validation_noise=0.02)
           for s, v in enumerate(rng.normal(5000, 500, 80))]
    t = aggregate.load_tables(write_runs(tmp_path, hy + ppo))
    x, y, how = claims.candidate_scores(t, W, "best")
    assert "K = 1, 8, 8, 8, 8, 8, 8, 8, 8, 8)" in how and x.values.size == y.values.size == 10  # 1 + 9 x 8 <= 80
    r = claims.check_claims(t, reps=REPS, thesis_budgets=FULL).set_index("claim").loc[
        "The best hybrid candidate beats PPO on walker2d"]
    assert r.verdict != claims.REPRODUCED, r.reason


def test_best_of_k_needs_both_sides_chosen_where_they_are_read(tmp_path):
    # PPO chosen on its final validation (100k) but read at the candidates' 70k PPO steps: refused
    hy = [SynthRun(W, "hybrid", s, 8000.0, candidates=[(0, 8000.0), (1, 7000.0)]) for s in range(5)]
    ppo = [SynthRun(W, "ppo", s, 5000.0) for s in range(10)]
    r = _check(tmp_path, hy + ppo).loc["The best hybrid candidate beats PPO on walker2d"]
    assert r.verdict == claims.INCONCLUSIVE and "would not compare like with like" in r.reason


def test_a_wall_clock_stop_blocks_a_decided_verdict(tmp_path):
    # EA cut at 50k of 100k by wall_s, PPO full: the difference is clear, but it depends on the host
    runs = [SynthRun(W, "ppo", s, 7000.0 + s) for s in range(5)]
    runs += [SynthRun(W, "ea", s, 3000.0 + s, steps_used=50_000, stopped_by="wall_s", wall_limit=10.0)
             for s in range(5)]
    r = _check(tmp_path, runs).loc["PPO beats EA on walker2d in the long run"]
    assert r.verdict == claims.INCONCLUSIVE and "depend on the host's speed" in r.reason
    assert r.budget_env_steps == 50_000


def test_not_reached_is_decided_when_a_method_under_spends_by_less_than_a_generation(tmp_path):
    runs = [SynthRun(DP, "ea", s, 3000.0 + s, steps_used=99_500, stopped_by="method") for s in range(5)]
    runs += [SynthRun(DP, "ppo", s, 3000.0 + s) for s in range(5)]
    r = _check(tmp_path, runs).loc["EA and PPO both reach the double pendulum's theoretical maximum"]
    assert r.verdict == claims.NOT_REPRODUCED and r.budget_fraction == pytest.approx(0.995), r.reason
