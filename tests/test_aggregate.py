"""Tidy tables from synthetic results in the CONTRACTS.md layout."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from synthetic import SynthRun, make_thesis_results, write_runs

from bench.analysis import aggregate


@pytest.fixture(scope="module")
def tables(tmp_path_factory):
    root = tmp_path_factory.mktemp("results")
    return aggregate.load_tables(make_thesis_results(root, seeds=3))


def test_runs_table_has_every_done_run_and_excludes_bad_ones(tables):
    # 12 (task, label) cells x 3 seeds; one failed and one corrupt run are excluded, with reasons
    assert len(tables.runs) == 36
    assert set(aggregate.RUN_COLUMNS) <= set(tables.runs.columns)
    assert len(tables.excluded) == 2
    reasons = " ".join(tables.excluded.reason)
    assert "state='failed'" in reasons and "curve.parquet" in reasons
    row = tables.runs[(tables.runs.task == "thesis/walker2d") & (tables.runs.label == "ea_rnn")]
    assert set(row.variant) == {"rnn"} and set(row.method) == {"ea"} and sorted(row.seed) == [0, 1, 2]
    # the final return is the last 'main' evaluation, not a candidate curve
    hyb = tables.runs[(tables.runs.task == "thesis/walker2d") & (tables.runs.label == "hybrid")].iloc[0]
    c = tables.curves[(tables.curves.run_id == hyb.run_id) & (tables.curves.curve == "main")]
    assert hyb.final_return_mean == pytest.approx(c.sort_values("env_steps").return_mean.iloc[-1])


def test_curves_carry_run_keys_and_extras_load(tables):
    assert set(aggregate.RUN_KEYS) <= set(tables.curves.columns)
    assert tables.curves.groupby("run_id").size().min() >= 10
    assert set(tables.candidates.curve.unique()) == {"candidate-0", "candidate-1", "candidate-2"}
    assert not tables.niches.empty and {"generation", "niche_id", "best"} <= set(tables.niches.columns)


def test_interpolation_onto_common_grid():
    curves = pd.DataFrame({"run_id": ["a"] * 3 + ["b"] * 2, "curve": "main",
                           "env_steps": [0, 10, 20, 0, 40], "return_mean": [0.0, 10.0, 20.0, 0.0, 4.0]})
    grid = np.array([0.0, 5.0, 20.0, 30.0])
    m = aggregate.interpolate(curves, grid)
    np.testing.assert_allclose(m.loc["a"].to_numpy(float)[:3], [0, 5, 20])
    assert np.isnan(m.loc["a"].to_numpy(float)[3])  # past a's last evaluation
    np.testing.assert_allclose(m.loc["b"].to_numpy(float), [0, 0.5, 2.0, 3.0])
    mean, std, n = aggregate.mean_std_curve(curves, ["a", "b"], grid[:3])
    np.testing.assert_allclose(mean, [0, 2.75, 11.0])
    np.testing.assert_allclose(std, [0, 2.25, 9.0])
    assert n == 2


def test_steps_to_reach_and_completeness(tmp_path):
    path = write_runs(tmp_path, [SynthRun("t", "ea", 0, 100.0, tau=1e3, noise=0.0, budget=20_000, eval_every=1000),
                                 SynthRun("t", "ea", 1, 100.0, corrupt="no-status"),
                                 SynthRun("t", "ppo", 0, 100.0)])
    t = aggregate.load_tables(path)
    rid = t.runs[t.runs.label == "ea"].run_id.iloc[0]
    # 100 (1 - exp(-s/1000)) >= 95 first at s >= 2996 -> the evaluation at 3000
    assert aggregate.steps_to_reach(t.curves, rid, 95.0) == 3000
    assert aggregate.steps_to_reach(t.curves, rid, 1e9) == float("inf")
    comp = aggregate.completeness(t).set_index("label")
    assert comp.loc["ea", "done"] == 1 and comp.loc["ea", "excluded"] == 1 and comp.loc["ea", "missing_seeds"] == [1]
    assert comp.loc["ppo", "missing_seeds"] == [1]


def test_empty_results_dir_gives_empty_tables(tmp_path):
    t = aggregate.load_tables(tmp_path / "nothing")
    assert t.empty and t.curves.empty and t.excluded.empty
    assert aggregate.completeness(t).empty
