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


# -- matched budget (issue 22, point 3) -------------------------------------------------------------
TAU = 4e6


def _dp_runs(extra=()):
    """EA at 8M env steps (evaluated every 1M), PPO at 20M (every 3M: 0, 3M, ..., 18M, 20M); no noise,
    so a curve is exactly final x (1 - exp(-steps / TAU)) and its last point exactly final."""
    runs = [SynthRun(DP, "ea", s, 3000.0 + 10 * s, tau=TAU, budget=8_000_000, eval_every=1_000_000, noise=0.0)
            for s in range(5)]
    runs += [SynthRun(DP, "ppo", s, 5000.0 + 100 * s, tau=TAU, budget=20_000_000, eval_every=3_000_000, noise=0.0,
                      steps_used=20_000_000) for s in range(5)]
    return runs + list(extra)


def _iqm5(v):  # IQM of 5 scores: scipy's 25% trim cuts int(1.25) = 1 from each end
    v = sorted(v)
    return sum(v[1:4]) / 3


def test_ea_at_8m_and_ppo_at_20m_are_compared_at_8m(tmp_path):
    import math

    t = aggregate.load_tables(write_runs(tmp_path, _dp_runs()), bind=False)
    df, _ = leaderboard.leaderboard_table(t, reps=REPS)
    assert leaderboard.matched_budget(t, DP) == 8_000_000
    tt = leaderboard.task_tables(t, reps=REPS)
    assert list(tt) == [DP] and list(tt[DP].columns) == leaderboard.TASK_COLUMNS
    d = tt[DP].set_index("label")
    assert (d.matched_steps == 8_000_000).all()
    # PPO at 8M: its last evaluation at or before 8M is the 6M one (interpolating 6M..9M would read
    # 6M + 2/3 of the way to the 9M evaluation, partly a policy trained past 8M)
    ppo_at_6m = [(5000.0 + 100 * s) * (1 - math.exp(-6e6 / TAU)) for s in range(5)]
    assert d.loc["ppo", "matched_iqm"] == pytest.approx(_iqm5(ppo_at_6m), rel=1e-12)
    assert d.loc["ppo", "matched_iqm"] == pytest.approx(5200 * (1 - math.exp(-1.5)), rel=1e-12)  # 4039.72
    # EA's budget is 8M: read at its final evaluation, equal to its final return at its own budget
    assert d.loc["ea", "matched_iqm"] == pytest.approx(3020.0, rel=1e-12) == d.loc["ea", "final_iqm"]
    assert d.loc["ppo", "final_iqm"] == pytest.approx(5200.0, rel=1e-12)
    # both ranked side by side (in their budget blocks each is alone, as before)
    assert d.loc["ppo", "rank"] == 1 and d.loc["ea", "rank"] == 2
    assert d.loc["ppo", "vs_leader"] == leaderboard.LEADER and d.loc["ea", "vs_leader"] == leaderboard.BEHIND
    assert d.loc["ppo", "matched_lo"] <= d.loc["ppo", "matched_iqm"] <= d.loc["ppo", "matched_hi"]
    assert d.loc["ea", "matched_hi"] < d.loc["ppo", "matched_lo"]
    assert d.loc["ppo", "block_rank"] == 1 and d.loc["ea", "block_rank"] == 1
    assert d.loc["ppo", "block"] != d.loc["ea", "block"]
    # the wide table carries the same numbers, and the old columns are unchanged
    w = df.set_index("label")
    assert w.loc["ppo", f"{DP} matched_iqm"] == d.loc["ppo", "matched_iqm"] and w.loc["ppo", f"{DP} IQM"] == 5200.0
    # both columns labelled
    disp = leaderboard.display_task_table(tt[DP])
    assert leaderboard.FINAL_HEADER == "final @ own budget: IQM [95% CI] n" and leaderboard.FINAL_HEADER in disp
    assert "@ matched 8.0M env steps: IQM [95% CI] n" in disp.columns
    md = leaderboard.render(df, "md", [])
    assert f"### {DP}: final @ own budget, ranked @ matched 8.0M env steps" in md
    rows = md.split("ranked @ matched 8.0M env steps")[1].splitlines()[4:6]
    assert rows[0].startswith("| 1 | ppo | ppo | 5200.0 [") and "| 20,000,000 / 20,000,000 | 4039.7 [" in rows[0]
    assert rows[0].endswith("n=5 | leader |")
    assert rows[1].startswith("| 2 | ea | ea | 3020.0 [") and rows[1].endswith(f"| {leaderboard.BEHIND} |")
    assert leaderboard.MATCHED_RULE in md
    csv = pd.read_csv(__import__("io").StringIO(leaderboard.render(df, "csv")))
    assert f"{DP} matched_iqm" in csv.columns


def test_a_run_that_trained_fewer_steps_sets_the_matched_budget_and_wall_s_rows_do_not(tmp_path):
    import math

    extra = [SynthRun(DP, "sb3_ppo", s, 5100.0 + 100 * s, tau=TAU, budget=20_000_000, eval_every=1_000_000,
                      noise=0.0, steps_used=5_500_000 if s == 2 else 20_000_000,
                      stopped_by="method" if s == 2 else "env_steps") for s in range(5)]
    # a wall_s stop after 3,384 steps: never sets the matched budget, never ranked
    extra += [SynthRun(DP, "hybrid", s, 9000.0, budget=20_000_000, steps_used=3384, stopped_by="wall_s",
                       wall_limit=3.0, wall_s=3.0) for s in range(3)]
    t = aggregate.load_tables(write_runs(tmp_path, _dp_runs(extra)), bind=False)
    assert leaderboard.matched_budget(t, DP) == 5_500_000
    d = leaderboard.task_tables(t, reps=REPS)[DP].set_index("label")
    assert (d.matched_steps == 5_500_000).all()
    # at 5.5M: EA and sb3_ppo read their 5M evaluation, PPO its 3M one
    e5, e3 = 1 - math.exp(-5e6 / TAU), 1 - math.exp(-3e6 / TAU)
    assert d.loc["ea", "matched_iqm"] == pytest.approx(3020.0 * e5, rel=1e-12)
    # (seed 2 ended at 5.5M: read at its final evaluation there, exactly its final return 5300)
    sb3 = [(5100.0 + 100 * s) * e5 if s != 2 else 5300.0 for s in range(5)]
    assert d.loc["sb3_ppo", "matched_iqm"] == pytest.approx(_iqm5(sb3), rel=1e-12)
    assert d.loc["ppo", "matched_iqm"] == pytest.approx(5200.0 * e3, rel=1e-12)
    assert list(d.index[:3]) == ["sb3_ppo", "ppo", "ea"] and list(d["rank"].iloc[:3]) == [1, 2, 3]
    assert pd.isna(d.loc["hybrid", "rank"]) and d.loc["hybrid", "vs_leader"] == leaderboard.WALL_S
    assert d.index[-1] == "hybrid" and d.loc["hybrid", "matched_n"] == 0
    # sb3_ppo 3784..4248 at 5.5M, ppo 2898..3121: disjoint; a row within the leader's CI is marked
    assert d.loc["ppo", "vs_leader"] == leaderboard.BEHIND


def test_a_row_whose_ci_overlaps_the_leaders_is_marked(tmp_path):
    runs = [SynthRun(W, "ea", s, 3000.0 + 100 * s, budget=100_000, eval_every=25_000, noise=0.0) for s in range(5)]
    runs += [SynthRun(W, "ppo", s, 3050.0 + 100 * s, budget=200_000, eval_every=25_000, noise=0.0, tau=1e3)
             for s in range(5)]
    d = leaderboard.task_tables(aggregate.load_tables(write_runs(tmp_path, runs), bind=False), reps=REPS)[W]
    d = d.set_index("label")
    assert d.loc["ea", "matched_steps"] == 100_000
    assert d.loc["ppo", "rank"] == 1 and d.loc["ea", "rank"] == 2
    assert d.loc["ea", "vs_leader"] == leaderboard.OVERLAP and d.loc["ea", "matched_hi"] >= d.loc["ppo", "matched_lo"]


def test_html_is_a_styled_standalone_page_with_a_sortable_table_per_task(tmp_path):
    runs = _dp_runs() + [SynthRun(W, m, s, f, budget=100_000, eval_every=25_000) for s in range(3)
                         for m, f in (("ea", 3000.0), ("ppo", 5000.0))]
    df, notes = leaderboard.leaderboard_table(aggregate.load_tables(write_runs(tmp_path, runs), bind=False),
                                              reps=REPS)
    html = leaderboard.render(df, "html", notes, title="a <test> page")
    assert html.startswith("<!DOCTYPE html>") and html.rstrip().endswith("</html>")
    assert "<style>" in html and "<script>" in html and "http" not in html.split("<body>")[1]  # nothing fetched
    assert "<title>a &lt;test&gt; page</title>" in html
    for task, steps in ((DP, "8.0M"), (W, "100k")):
        assert f"<h3>{task}: final @ own budget, ranked @ matched {steps} env steps</h3>\n<div class=\"wrap\">" \
               "<table class=\"sortable\">" in html
    n_blocks = df.block.nunique()
    assert html.count("<table") == 2 + n_blocks  # one per task, then one per budget block
    assert "<th>@ matched 8.0M env steps: IQM [95% CI] n</th>" in html and f"<th>{leaderboard.FINAL_HEADER}</th>" in html
    assert '<td class="vs leader">leader</td>' in html


def test_leaderboard_cli_writes_no_file_unless_asked(tmp_path, monkeypatch, capsys):
    from synthetic import write_spec_runs

    from bench.cli import main as cli_main

    spec = tmp_path / "exp.yaml"
    spec.write_text("name: exp\ntasks: [thesis/double_pendulum]\nmethods:\n  - {method: ea, label: ea}\n"
                    "  - {method: ppo, label: ppo}\nseeds: 2\nprofiles:\n  smoke:\n"
                    "    budget: {env_steps: 40_000, eval_every: 10_000, eval_episodes: 2}\n"
                    "    method_scale: {ea: 0.5}\n")
    results = tmp_path / "results"
    write_spec_runs(results, spec, "smoke", {(DP, "ea"): 7000.0, (DP, "ppo"): 6000.0})
    work = tmp_path / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    for fmt in ("md", "html", "csv"):
        assert cli_main(["leaderboard", str(spec), "--profile", "smoke", "--results", str(results),
                         "--format", fmt, "--reps", "20"]) == 0
    out = capsys.readouterr()
    assert "ranked @ matched 20k env steps" in out.out and "<!DOCTYPE html>" in out.out and "written" not in out.err
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before and not list(work.iterdir())
    # asked: --out and --reports
    assert cli_main(["leaderboard", str(spec), "--profile", "smoke", "--results", str(results), "--format", "html",
                     "--reps", "20", "--out", str(tmp_path / "lb.html"), "--reports", str(tmp_path / "rep")]) == 0
    assert (tmp_path / "lb.html").read_text() == (tmp_path / "rep" / "exp-smoke-leaderboard.html").read_text()
    assert not list(work.iterdir())
