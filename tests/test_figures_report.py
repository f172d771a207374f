"""The report's figures checked with numbers: IQM curves and bands, matched checkpoints, legends that fit,
integer ticks, no offset text, real budgets in titles, one aggregate rule, 200-dpi PNG and SVG.

``quick_like`` mimics the shipped quick reference: rows with budgets from 2,250 to 20M env steps on one
task, a plugin row, 100 EA niches, 5 hybrid candidates per seed, a quadruped EA evaluated at one step.
"""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from PIL import Image
from synthetic import SynthRun, make_thesis_results, write_runs

from bench.analysis import aggregate, stats
from bench.report import figures

DP, W, Q, H = "thesis/double_pendulum", "thesis/walker2d", "thesis/quadruped", "thesis/humanoid"


def quick_like_runs(seeds: int = 3) -> list[SynthRun]:
    out = []
    for s in range(seeds):
        j = 0.02 * (s - 1)
        out += [
            SynthRun(DP, "ea", s, 7195 * (1 + j / 100), tau=1e6, budget=8_000_000, eval_every=250_000,
                     step_jitter=20_000, niches=6),
            SynthRun(DP, "ppo", s, 7199.6 + 0.1 * s, tau=3e6, budget=20_000_000, eval_every=250_000, noise=0.001),
            SynthRun(DP, "hybrid", s, 728 * (1 + j), tau=3e5, budget=1_875_000, eval_every=125_000,
                     candidates=[(3 + s, 700.0), (40, 500.0)]),
            SynthRun(DP, "sb3_sac", s, 80 * (1 + j), tau=1e3, budget=2_250, eval_every=750),
            SynthRun(DP, "sb3_ppo", s, 190 * (1 + j), tau=1e4, budget=37_500, eval_every=12_500),
            SynthRun(DP, "cem", s, 900 * (1 + j), tau=5e4, budget=300_000, eval_every=20_000),
            SynthRun(W, "ea", s, 230 * (1 + j), tau=5e4, budget=150_000, eval_every=25_000, step_jitter=2_000,
                     niches=100),
            SynthRun(W, "ea", s, 165 * (1 + j), label="ea_rnn", variant="rnn", tau=5e4, budget=150_000,
                     eval_every=25_000, step_jitter=2_000),
            SynthRun(W, "ppo", s, -10 + 20 * j, tau=5e4, budget=150_000, eval_every=50_000, noise=0.5),
            SynthRun(W, "hybrid", s, 220 * (1 + j), tau=2e5, budget=1_875_000, eval_every=62_500,
                     candidates=[(11 + 7 * s, 212.0), (18, 190.0), (128, 128.0), (4 + s, 80.0), (72, 15.0)]),
            SynthRun(Q, "ea", s, 34 * (1 + 5 * j), budget=120_000, eval_every=120_000, niches=3),
            SynthRun(Q, "ppo", s, 8 * (1 + 5 * j), budget=120_000, eval_every=40_000),
            SynthRun(Q, "hybrid", s, 43 * (1 + j), budget=1_500_000, eval_every=150_000, candidates=[(0, 43), (1, 30)]),
            SynthRun(H, "ea", s, 65 * (1 + j), budget=90_000, eval_every=15_000, step_jitter=1_000, niches=6),
            SynthRun(H, "ppo", s, 12 * (1 + 5 * j), budget=90_000, eval_every=30_000),
            SynthRun(H, "hybrid", s, 61 * (1 - 5 * j), budget=1_125_000, eval_every=125_000,
                     candidates=[(0, 61), (1, 50)]),
        ]
    return out


@pytest.fixture(scope="module")
def quick_like(tmp_path_factory):
    t = aggregate.load_tables(write_runs(tmp_path_factory.mktemp("quick"), quick_like_runs()))
    # `make reproduce` (quick): one EA generation spent the quadruped's budget, one evaluation at its end
    c = t.curves
    t.curves = c[~((c.task == Q) & (c.method == "ea") & (c.env_steps == 0))].reset_index(drop=True)
    return t


@pytest.fixture(scope="module")
def plugin_tables(tmp_path_factory):
    runs = [SynthRun(DP, m, s, f * (1 + 0.01 * s), budget=20_000, eval_every=5_000)
            for s in range(3) for m, f in (("ea", 700.0), ("cem", 900.0))]
    return aggregate.load_tables(write_runs(tmp_path_factory.mktemp("plugin"), runs, "cem-vs-ea"))


def _drawn(fig) -> None:
    fig.canvas.draw()


def _tables(runs: list[dict]) -> aggregate.Tables:
    """Tables from hand-written runs: each {task, label, method, seed, steps, returns, budget}."""
    rows, curves = [], []
    for i, r in enumerate(runs):
        rid = f"r{i}"
        rows.append({"run_id": rid, "task": r["task"], "label": r["label"], "method": r["method"], "variant": "ffnn",
                     "seed": r["seed"], "state": "done", "env_steps": r["steps"][-1], "steps_used": r["steps"][-1],
                     "stopped_by": "env_steps", "budget_env_steps": r["budget"], "budget_wall_s": None,
                     "eval_every": None, "wall_s": 1.0, "final_return_mean": r["returns"][-1],
                     "final_return_std": 0.0, "n_eval_points": len(r["steps"]), "run_dir": ""})
        curves.append(pd.DataFrame({"run_id": rid, "task": r["task"], "label": r["label"], "method": r["method"],
                                    "variant": "ffnn", "seed": r["seed"], "curve": "main",
                                    "env_steps": r["steps"], "return_mean": r["returns"]}))
    empty = pd.DataFrame(columns=aggregate.RUN_KEYS)
    return aggregate.Tables(runs=pd.DataFrame(rows), curves=pd.concat(curves, ignore_index=True),
                            excluded=pd.DataFrame(columns=aggregate.EXCLUDED_COLUMNS), niches=empty,
                            candidates=empty, provenance=[])


# -- learning curves of every row ---------------------------------------------------------
def test_iqm_curve_equals_a_hand_computed_iqm():
    finals = [0, 1, 2, 3, 4, 5, 6, 100]  # IQM of 8: mean of the middle four, (2+3+4+5)/4 = 3.5; mean 15.125
    t = _tables([{"task": DP, "label": "x", "method": "x", "seed": s, "steps": [0, 500, 1000],
                  "returns": [0.0, v / 2, float(v)], "budget": 1000} for s, v in enumerate(finals)])
    fig = figures.draw_curves(t, DP, reps=200)
    line = next(ln for ln in fig.axes[0].lines if ln.get_label().startswith("x "))
    x, y = line.get_xdata(), line.get_ydata()
    assert x[-1] == 1000 and y[-1] == pytest.approx(3.5)
    k = int(np.argmin(abs(x - 500)))  # a grid point between evaluations: IQM of the interpolated values
    assert y[k] == pytest.approx(3.5 * x[k] / 1000)
    plt.close(fig)


def test_every_row_of_the_task_is_a_curve_plugins_included(quick_like):
    labels = set(quick_like.runs[quick_like.runs.task == DP].label)
    assert {"cem", "sb3_sac", "hybrid"} <= labels
    fig = figures.draw_curves(quick_like, DP, reps=100)
    ax = fig.axes[0]
    drawn = {t.get_text().split(" ")[0] for t in ax.get_legend().get_texts()}
    assert labels <= drawn
    # budgets from 2,250 to 20M: a log env-step axis, each row to its own last evaluation
    assert ax.get_xscale() == "log"
    ends = {ln.get_label().split(" ")[0]: ln.get_xdata()[-1] for ln in ax.lines}
    assert ends["ppo"] == 20_000_000 and ends["sb3_sac"] == 2_250
    plt.close(fig)


def test_band_is_seeded():
    mat = np.random.default_rng(3).normal(size=(6, 20))
    a, b = figures.iqm_band(mat, reps=300, seed=0), figures.iqm_band(mat, reps=300, seed=0)
    for u, v in zip(a, b):
        assert np.array_equal(u, v)
    assert not np.array_equal(a[1], figures.iqm_band(mat, reps=300, seed=1)[1])
    assert np.all(a[1] <= a[0] + 1e-12) and np.all(a[0] <= a[2] + 1e-12)


def test_drawn_band_is_the_same_twice(quick_like):
    f1, f2 = figures.draw_curves(quick_like, W, reps=200), figures.draw_curves(quick_like, W, reps=200)
    p1 = [c.get_paths()[0].vertices for c in f1.axes[0].collections]
    p2 = [c.get_paths()[0].vertices for c in f2.axes[0].collections]
    assert len(p1) >= 4 and all(np.array_equal(u, v) for u, v in zip(p1, p2))
    plt.close(f1), plt.close(f2)


def test_sample_efficiency_at_matched_checkpoints_by_hand():
    # runs reach 1000 and 2000: checkpoints 250/500/750/1000 of the smaller; the value is the latest
    # evaluation at or before the checkpoint (normalised on the double pendulum)
    t = _tables([{"task": DP, "label": "a", "method": "a", "seed": s, "steps": [0, 400, 1000],
                  "returns": [100.0, 200.0 + s, 300.0 + s], "budget": 1000} for s in range(3)]
                + [{"task": DP, "label": "b", "method": "b", "seed": s, "steps": [600, 2000],
                    "returns": [1000.0, 2000.0], "budget": 2000} for s in range(3)])
    tab = figures.efficiency_table(t, DP, reps=100)
    a = tab[tab.label == "a"].set_index("tag")
    assert list(a.env_steps) == [250, 500, 750, 1000]  # a did not train to 2000: no entry there
    norm = stats.load_normalization()
    assert a.loc["25%", "iqm"] == pytest.approx(stats.normalize(100.0, DP, norm))
    assert a.loc["50%", "iqm"] == pytest.approx(stats.normalize(201.0, DP, norm))  # mean of 200, 201, 202
    b = tab[tab.label == "b"].set_index("tag")
    assert b.loc["50%", "n"] == 0 and np.isnan(b.loc["50%", "iqm"])  # not evaluated before 600: no value, not 0
    assert b.loc["75%", "iqm"] == pytest.approx(stats.normalize(1000.0, DP, norm))
    assert "2000" not in set(tab.env_steps.astype(str))  # only b reached 2000: nothing to compare there
    fig = figures.draw_efficiency(t, DP, reps=100)
    assert "b at 250" in fig.axes[0].get_title() and "1k" in fig.axes[0].get_xticklabels()[3].get_text()
    plt.close(fig)


def test_sample_efficiency_compares_larger_budgets_among_the_rows_that_reached_them(quick_like):
    cps = figures.checkpoints(quick_like, DP)
    assert cps[:4] == [(562, "25%"), (1125, "50%"), (1688, "75%"), (2250, "100%")]
    assert [t for _, t in cps[4:]] == ["5 rows", "4 rows", "3 rows", "2 rows"]  # 37.5k, 300k, 1.88M, ~8M
    assert 7_900_000 < cps[-1][0] <= 8_000_000
    tab = figures.efficiency_table(quick_like, DP, reps=50)
    at8m = tab[tab.tag == "2 rows"]
    assert set(at8m.label) == {"ea", "ppo"}  # the 8M comparison of EA and PPO


# -- figures repaired ------------------------------------------------------------------
def test_niche_legend_fits_a_100_niche_run(quick_like):
    assert quick_like.niches[quick_like.niches.task == W].niche_id.nunique() == 100
    fig = figures.draw_niches(quick_like, W)
    for ax in fig.axes:
        if ax.get_legend() is not None:
            assert len(ax.get_legend().get_texts()) <= 12
    texts = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert texts[0] == "92 other niches" and sum(t.startswith("niche ") for t in texts) == figures.TOP_NICHES
    # hybrid candidates labelled by niche with their own return, not their run's final return
    notes = {t.get_text() for t in fig.axes[2].texts}
    assert "niche 128: 128" in notes and "niche 72: 15" in notes
    plt.close(fig)


def test_fig_5_5_names_candidates_by_niche_with_their_own_return_and_real_budgets(quick_like):
    fig = figures.draw_5_5(quick_like)
    ax = fig.axes[0]
    title = ax.get_title()
    assert "PPO: budget 150,000, 3 seeds" in title and "hybrid: budget 1,875,000, 3 seeds" in title
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    ca = quick_like.candidates[quick_like.candidates.task == W]
    own = {f"s{r.seed} niche {r.niche_id}: {r.final_return:,.0f}" for r in ca.itertuples()}
    assert own == {t for t in texts if t.startswith("s")} and "s0 niche 72: 15" in texts and "s2 niche 25: 213" in texts
    # the candidates trained past plain PPO's last evaluation (150k): where PPO ends is marked
    assert texts[:2] == ["PPO (n=3)", "PPO's last evaluation (150k)"] and len(texts) == 17
    _drawn(fig)  # the legend lies below the axes, not over the curves
    leg, box = ax.get_legend().get_window_extent(), ax.get_window_extent()
    assert leg.y1 <= box.y0
    plt.close(fig)


def test_integer_generation_and_iteration_ticks(quick_like):
    fig = figures.draw_5_7(quick_like)
    _drawn(fig)
    secs = [c for ax in fig.axes for c in ax.child_axes]
    assert secs, "the PPO panel has an iteration axis"
    for sec in secs:
        ticks = sec.get_xticks()
        assert np.allclose(ticks, np.round(ticks))
    plt.close(fig)
    fig = figures.draw_niches(quick_like, W)
    _drawn(fig)
    for ax in fig.axes[:2]:
        assert np.allclose(ax.get_xticks(), np.round(ax.get_xticks()))
    plt.close(fig)


@pytest.mark.parametrize("name", list(figures.FIGURES))
def test_no_offset_text(quick_like, name):
    fig = figures.FIGURES[name][0](quick_like, reps=100) if name == "aggregates" else figures.FIGURES[name][0](quick_like)
    _drawn(fig)
    for ax in fig.axes:
        assert ax.xaxis.get_offset_text().get_text() == "", (name, ax.get_title())
        assert ax.yaxis.get_offset_text().get_text() == "", (name, ax.get_title())
    plt.close(fig)


def test_curve_figures_have_no_offset_text_and_step_labels(quick_like):
    for fig in (figures.draw_curves(quick_like, DP, reps=50), figures.draw_efficiency(quick_like, DP, reps=50)):
        _drawn(fig)
        ax = fig.axes[0]
        assert ax.xaxis.get_offset_text().get_text() == "" and ax.yaxis.get_offset_text().get_text() == ""
        plt.close(fig)
    assert [figures.steps_text(v) for v in (0, 500, 2250, 150_000, 1_500_000, 20_000_000)] == \
        ["0", "500", "2.25k", "150k", "1.5M", "20M"]


def test_speed_claim_panels_share_the_x_range(quick_like):
    fig = figures.draw_5_2(quick_like)
    a, b = fig.axes[:2]
    assert a.get_xlim() == b.get_xlim() and a.get_xlim()[1] >= 20_000_000
    plt.close(fig)
    fig = figures.draw_5_7(quick_like)
    a, b = fig.axes[:2]
    assert a.get_xlim() == b.get_xlim() and a.get_xlim()[0] < 0 and a.get_xlim()[1] > 120_000
    assert len(a.lines) >= 1  # the EA's one evaluation step: a point with an error bar and its seeds
    plt.close(fig)


def test_fig_5_10_compares_different_budgets_only_where_both_reached(quick_like):
    fig = figures.draw_5_10(quick_like)
    matched, own = fig.axes[:2]
    assert matched.get_xlim()[1] == pytest.approx(90_000 * 1.02)
    assert "90,000" in matched.get_title()
    assert "PPO: budget 90,000" in own.get_title() and "hybrid: budget 1,125,000" in own.get_title()
    plt.close(fig)


def test_aggregate_panels_use_one_rule(quick_like):
    fig = figures.draw_aggregates(quick_like, reps=200)
    right = fig.axes[2]
    runs, tasks, labels, notes, norm = figures._agg_inputs(quick_like)
    assert "cem" not in labels and any(n.startswith("cem") for n in notes)  # on one task only: left out
    ends = {}
    for ln in right.lines:
        if ln.get_label() in labels:
            assert np.isfinite(ln.get_ydata()).all()
            ends[ln.get_label()] = (ln.get_xdata()[-1], ln.get_ydata()[-1])
    for lab in labels:  # every row on every panel; the right panel at 1.0 is the left panel's value
        per = [stats.normalize(runs[(runs.task == t) & (runs.label == lab)].final_return_mean.to_numpy(float), t,
                               norm) for t in tasks]
        v = stats.stratified_aggregate(per, "iqm", reps=10)[0]
        x, y = ends.get(lab, (None, None))
        if x is None:  # a row with one point is an error bar (a Line2D with no label)
            pts = [ln for ln in right.lines if len(ln.get_xdata()) == 1 and ln.get_xdata()[0] == 1.0]
            assert any(p.get_ydata()[0] == pytest.approx(v) for p in pts), lab
        else:
            assert x == 1.0 and y == pytest.approx(v, abs=1e-12), lab
    legend = {t.get_text().split(" ")[0] for t in right.get_legend().get_texts()}
    assert legend == set(labels)
    plt.close(fig)


def test_weighted_iqm_columns_is_stats_weighted_trimmed_mean():
    rng = np.random.default_rng(0)
    per = [rng.normal(size=(3, 5)), rng.normal(size=(10, 5)), rng.normal(size=(4, 5))]
    x = np.concatenate(per)
    _, w = stats.task_weights([p[:, 0] for p in per])
    got = figures.weighted_iqm_columns(x, w)
    assert np.allclose(got, [stats.weighted_trimmed_mean(x[:, j], w) for j in range(5)])
    m, lo, hi = figures.stratified_iqm_curve(per, reps=100, seed=0)
    assert np.allclose(m, got) and np.all(lo <= m) and np.all(m <= hi)
    assert m[0] == pytest.approx(stats.stratified_aggregate([p[:, 0] for p in per], reps=10)[0])


# -- the report's list and the files ----------------------------------------------------
def test_report_figures_for_a_thesis_experiment(quick_like):
    specs = figures.report_figures(quick_like, thesis=True, reps=50)
    sections = [s.section for s in specs]
    assert sections == sorted(sections, key=figures.SECTIONS.index)  # curves, thesis, niches, aggregates
    assert [s.name for s in specs[:2]] == ["curves-thesis-double_pendulum", "efficiency-thesis-double_pendulum"]
    assert sum(s.section == "curves" for s in specs) == 8
    assert {s.name for s in specs if s.section == "thesis"} == set(figures.FIGURES) - {"niches", "aggregates"}
    assert len({s.name for s in specs}) == len(specs)
    for s in specs:
        assert "n=" in s.caption and ("band" in s.caption or "standard deviation" in s.caption or "bars" in s.caption), s.name
    assert "cem n=3 (budget 300,000)" in specs[0].caption


def test_report_figures_for_another_experiment_has_no_thesis_section(plugin_tables):
    specs = figures.report_figures(plugin_tables, thesis=False, reps=50)
    assert "thesis" not in {s.section for s in specs} and "niches" not in {s.section for s in specs}
    assert [s.section for s in specs] == ["curves", "curves", "aggregates"]
    fig = specs[0].draw()
    texts = {t.get_text().split(" ")[0] for t in fig.axes[0].get_legend().get_texts()}
    assert {"cem", "ea"} <= texts
    plt.close(fig)


def test_png_at_200_dpi_and_svg(quick_like, tmp_path):
    png = figures.save_figure("fig5_2", quick_like, tmp_path / "a.png")
    dpi = Image.open(png).info["dpi"]
    assert min(dpi) >= 199.5
    svg = figures.save_figure("curves-thesis-walker2d", quick_like, tmp_path / "b.svg", reps=50)
    assert svg.read_text().lstrip().startswith("<?xml") and "<svg" in svg.read_text()[:2000]
    spec = figures.report_figures(quick_like, thesis=True, reps=50)[1]
    assert min(Image.open(spec.save(tmp_path / "c.png")).info["dpi"]) >= 199.5


def test_synthetic_thesis_matrix_renders_every_spec_without_warnings(tmp_path):
    import warnings
    t = aggregate.load_tables(make_thesis_results(tmp_path / "r", seeds=3))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for s in figures.report_figures(t, thesis=True, reps=50):
            assert s.save(tmp_path / f"{s.name}.png").stat().st_size > 5000


def test_a_row_whose_seeds_were_each_evaluated_once_at_different_steps_is_drawn(tmp_path):
    # the EA on a smoke budget: one generation each, so one evaluation per seed, each at its own env step
    runs = [SynthRun("thesis/double_pendulum", "ea", s, 600.0 + 10 * s, budget=10_000, eval_every=20_000)
            for s in range(3)]
    t = aggregate.load_tables(write_runs(tmp_path, runs, "once-each", "smoke"), bind=False)
    t.curves = t.curves.assign(env_steps=t.curves.seed.map({0: 9_000, 1: 9_200, 2: 9_400}))
    t.runs = t.runs.assign(env_steps=[9_000, 9_200, 9_400])
    fig = figures.draw_curves(t, "thesis/double_pendulum", reps=50)
    ys = [y for c in fig.axes[0].containers if c.get_label().startswith("ea")
          for y in np.atleast_1d(c.lines[0].get_ydata())]
    assert ys and np.isfinite(ys).all() and 590 < ys[0] < 630  # the IQM of the three final returns


def test_efficiency_figure_says_when_an_entry_is_of_another_task_version(monkeypatch):
    """A normalisation entry for another version of the task is not used, and the figure says so (a
    warning and its y label); it used to fall back to raw returns without a word."""
    good = stats.load_normalization()
    bad = {**good, DP: {**good[DP], "task_version": f"{DP}@9"}}
    monkeypatch.setattr(stats, "load_normalization", lambda version=stats.DEFAULT_VERSION: bad)
    with pytest.warns(UserWarning, match=r"returns not normalised: .*computed for 'thesis/double_pendulum@9'"):
        f, label = figures._normalizer(DP)
    assert "another task version" in label and f(np.array([5.0]))[0] == 5.0
    monkeypatch.setattr(stats, "load_normalization", lambda version=stats.DEFAULT_VERSION: good)
    f, label = figures._normalizer(DP)
    assert label.startswith("normalised") and f(np.array([5.0]))[0] == pytest.approx(stats.normalize(5.0, DP, good))


def test_a_missing_normalisation_file_is_an_error_not_raw_returns(monkeypatch, tmp_path):
    monkeypatch.setattr(stats, "NORMALIZATION_DIR", tmp_path)
    with pytest.raises(FileNotFoundError, match="normalization version 'v1' not found"):
        figures._normalizer(DP)
