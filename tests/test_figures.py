"""Every figure function draws from synthetic results, and placeholders when data is missing."""
from __future__ import annotations

import pytest
from matplotlib.image import imread
from synthetic import make_thesis_results

from bench.analysis import aggregate
from bench.report import figures

NAMES = ["fig5_2", "fig5_4", "fig5_5", "fig5_7", "fig5_9", "fig5_10", "fig6_2", "niches"]


@pytest.fixture(scope="module")
def tables(tmp_path_factory):
    return aggregate.load_tables(make_thesis_results(tmp_path_factory.mktemp("results"), seeds=3))


def _ink(path) -> float:
    img = imread(path)[..., :3]
    return float((img.mean(axis=-1) < 0.95).mean())  # fraction of non-white pixels


def test_every_thesis_figure_is_tested():
    assert set(NAMES) | {"aggregates"} == set(figures.FIGURES)
    with pytest.raises(KeyError, match="allowed values"):
        figures.save_figure("fig9_9", None, "x.png")


@pytest.mark.parametrize("name", NAMES)
def test_figure_writes_a_nonempty_image(tables, tmp_path, name):
    out = figures.save_figure(name, tables, tmp_path / f"{name}.png")
    assert out.stat().st_size > 5000
    assert _ink(out) > 0.02


@pytest.mark.parametrize("name", NAMES)
def test_figure_on_empty_results_is_a_placeholder(tmp_path, name):
    empty = aggregate.load_tables(tmp_path / "none")
    out = figures.save_figure(name, empty, tmp_path / "empty.png")
    assert out.stat().st_size > 1000


def test_aggregate_figure(tables, tmp_path):
    out = figures.save_figure("aggregates", tables, tmp_path / "agg.png", reps=100)
    assert out.stat().st_size > 5000 and _ink(out) > 0.02


def test_mean_std_panel_draws_seed_mean(tables):
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots()
    n = figures.mean_std_panel(ax, tables, figures.WALKER, "ppo", "PPO", "b")
    assert n == 3
    y = ax.lines[0].get_ydata()
    final = tables.runs[(tables.runs.task == figures.WALKER) & (tables.runs.label == "ppo")].final_return_mean
    # the grid ends at the shortest run's last step, where every seed's final evaluation sits
    assert y[-1] == pytest.approx(final.mean(), rel=0.01)
    plt.close(fig)


def test_max_return_from_task_registry(tables):
    assert figures.max_return_of(tables, figures.DP) == pytest.approx(7200.0)


def test_fig_5_7_with_every_evaluation_at_one_step(tmp_path):
    # `make reproduce` (quick): one EA generation spent the quadruped's budget, so every evaluation of
    # every seed sat at one env step; the grid repeated that step and pandas raised InvalidIndexError
    from synthetic import SynthRun, write_runs
    t = aggregate.load_tables(write_runs(tmp_path, [SynthRun("thesis/quadruped", m, s, 100.0 + s)
                                                    for s in range(3) for m in ("ea", "ppo")]))
    ea = t.curves.method == "ea"
    t.curves.loc[ea, "env_steps"] = 25_679
    fig = figures.draw_5_7(t)
    line = fig.axes[0].get_lines()[0]
    assert list(line.get_xdata()) == [25_679.0]
    assert line.get_ydata()[0] == pytest.approx(t.curves[ea & (t.curves.curve == "main")]
                                                .groupby("run_id").return_mean.last().mean())
