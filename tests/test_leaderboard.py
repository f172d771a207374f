"""Leaderboard: budgets from the steps used, wall_s stops never ranked, tasks weighted equally (issue 21)."""
from __future__ import annotations

import pandas as pd
import pytest
from synthetic import SynthRun, write_runs

from bench.analysis import aggregate, leaderboard, stats

REPS = 50
W, DP, Q = "thesis/walker2d", "thesis/double_pendulum", "thesis/quadruped"


def test_a_run_stopped_by_wall_s_is_never_ranked_as_a_full_budget_run(tmp_path):
    runs = [SynthRun(W, m, s, f, budget=100_000, eval_every=25_000) for s in range(3)
            for m, f in (("ea", 3000.0), ("ppo", 5000.0))]
    # the attack: a huge declared budget stopped after 3,384 steps by wall_s, and a run at the common
    # budget cut short by wall_s; both score best
    runs += [SynthRun(W, "hybrid", s, 9000.0, budget=960_000_000, steps_used=3384, stopped_by="wall_s",
                      wall_limit=3.0, wall_s=3.0) for s in range(3)]
    runs += [SynthRun(W, "sb3_ppo", s, 8000.0, budget=100_000, eval_every=25_000, wall_limit=3.0, wall_s=3.0,
                      steps_used=50_000 if s == 0 else None, legacy=True) for s in range(3)]
    df, notes = leaderboard.leaderboard_table(aggregate.load_tables(write_runs(tmp_path, runs)), reps=REPS)
    df = df.set_index("label")
    assert df.loc["ppo", "rank"] == 1 and df.loc["ea", "rank"] == 2
    assert df.loc["ppo", "block"].startswith("common budget (walker2d 100,000")
    for lab, k in (("hybrid", 3), ("sb3_ppo", 1)):  # sb3_ppo seed 0: an older record, wall_s inferred
        assert df.loc[lab, "block"] == leaderboard.SHORT_BLOCK and df.loc[lab, "short"] == k
        assert pd.isna(df.loc[lab, "rank"]) and not bool(df.loc[lab, "full"])
    assert df["rank"].isna().sum() == 2
    assert df.loc["hybrid", f"{W} used"] == 3384 and df.loc["sb3_ppo", f"{W} used"] == 50_000
    text = " ".join(notes)
    assert "hybrid: 3 run(s) stopped by the wall-clock limit" in text and "3,384 of 960,000,000 env steps" in text
    assert "sb3_ppo: 1 run(s)" in text
    md = leaderboard.render(df.reset_index(), "md", notes)
    assert "3,384 / 960,000,000 (wall_s stop: 3)" in md and "50,000 / 100,000 (wall_s stop: 1)" in md
    assert f"### {leaderboard.SHORT_BLOCK}" in md and "100,000 / 100,000" in md
    assert md.index("### common budget") < md.index(f"### {leaderboard.SHORT_BLOCK}")


def _norm_final(task: str, v: float) -> float:
    e = stats.load_normalization()[task]
    return e["random"] + v * (e["reference"] - e["random"])


@pytest.mark.parametrize("dp_seeds", [10, 3])
def test_the_aggregate_weighs_tasks_equally(tmp_path, dp_seeds):
    # normalised 1.0 on the double pendulum (10 or 3 seeds), 0.0 on walker2d and quadruped (3 seeds)
    runs = [SynthRun(DP, "ea", s, _norm_final(DP, 1.0), noise=0.0) for s in range(dp_seeds)]
    runs += [SynthRun(t, "ea", s, _norm_final(t, 0.0), noise=0.0) for t in (W, Q) for s in range(3)]
    df, _ = leaderboard.leaderboard_table(aggregate.load_tables(write_runs(tmp_path, runs)), reps=REPS)
    r = df.iloc[0]
    # 1.0 holds mass 1/3 at the top: [2/3, 1] overlaps [1/4, 3/4] by 1/12 -> IQM (1/12) / (1/2) = 1/6,
    # whatever its seed count (pooled: 0.75 with 10 seeds, 0.2 with 3)
    assert r.aggregate_iqm == pytest.approx(1 / 6, abs=1e-9) and r.aggregate_n == dp_seeds + 6
    assert "weighted equally" in leaderboard.LEGEND and "weighted equally" in leaderboard.AGGREGATE_HEADER
    assert leaderboard.AGGREGATE_HEADER in leaderboard.display_table(df).columns
