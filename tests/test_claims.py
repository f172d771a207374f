"""The claims check reaches each verdict on synthetic data built to produce it."""
from __future__ import annotations

import pytest
from synthetic import SynthRun, make_thesis_results, write_runs

from bench.analysis import aggregate, claims

REPS = 200
DP, W, Q, H = "thesis/double_pendulum", "thesis/walker2d", "thesis/quadruped", "thesis/humanoid"


def _check(tmp_path, runs, min_budget_fraction=0.0):
    """Synthetic runs are tiny; min_budget_fraction=0 judges them as if they had the thesis's budgets."""
    return claims.check_claims(aggregate.load_tables(write_runs(tmp_path, runs)), reps=REPS,
                               min_budget_fraction=min_budget_fraction).set_index("claim")


@pytest.fixture(scope="module")
def thesis_like(tmp_path_factory):
    t = aggregate.load_tables(make_thesis_results(tmp_path_factory.mktemp("r"), seeds=3))
    return claims.check_claims(t, reps=REPS)


def test_thesis_like_data_reproduces_every_claim(thesis_like):
    assert list(thesis_like.verdict) == [claims.REPRODUCED] * len(claims.CLAIMS), thesis_like[["claim", "reason"]]
    dp = thesis_like.iloc[0]
    assert dp.value == pytest.approx(1.0, abs=0.01)  # final / 7200
    assert thesis_like.iloc[2].value == 1.0  # P(PPO > EA) on walker2d, every pair


def test_opposite_data_is_not_reproduced(tmp_path):
    runs = []
    for s in range(3):
        runs += [SynthRun(DP, "ea", s, 3000.0 + s), SynthRun(DP, "ppo", s, 7200.0 + s, tau=1e3),
                 SynthRun(W, "ea", s, 7000.0 + s), SynthRun(W, "ppo", s, 3000.0 + s),
                 SynthRun(W, "ea", s, 2000.0 + s, label="ea_rnn", variant="rnn"),
                 SynthRun(W, "hybrid", s, 1000.0, candidates=[(0, 1000.0 + s), (1, 900.0)]),
                 SynthRun(Q, "ea", s, 100.0 + s), SynthRun(Q, "ppo", s, 2000.0 + s), SynthRun(Q, "hybrid", s, 50.0 + s),
                 SynthRun(H, "ppo", s, 100.0 + s), SynthRun(H, "hybrid", s, 900.0 + s)]
    v = _check(tmp_path, runs).verdict
    assert set(v) == {claims.NOT_REPRODUCED}, v
    # the same data at 100k steps per run (far below appendix B's budgets) refutes nothing
    small = _check(tmp_path / "again", runs, min_budget_fraction=claims.MIN_BUDGET_FRACTION)
    assert set(small.verdict) == {claims.INCONCLUSIVE}, small.verdict
    assert all("inconclusive at this budget" in r and "100,000 env steps" in r for r in small.reason), small.reason


def test_missing_or_overlapping_data_is_inconclusive(tmp_path):
    runs = [SynthRun(W, "ea", s, 3000.0 * (1 + 0.3 * (-1) ** s), noise=0.0) for s in range(4)]
    runs += [SynthRun(W, "ppo", s, 3000.0 * (1 + 0.3 * (-1) ** (s + 1)), noise=0.0) for s in range(4)]
    runs += [SynthRun(Q, "ea", 0, 1.0), SynthRun(Q, "ppo", 0, 1.0), SynthRun(Q, "hybrid", 0, 1.0)]
    df = _check(tmp_path, runs)
    assert set(df.verdict) == {claims.INCONCLUSIVE}
    walker = df.loc["PPO beats EA on walker2d in the long run"]
    assert walker.ci_low < 0.5 < walker.ci_high and "contains 0.5" in walker.reason
    assert "no finished ea runs on thesis/double_pendulum" in df.iloc[0].reason
    assert "need >= 3" in df.loc["EA, PPO and the hybrid are alike on the quadruped"].reason
