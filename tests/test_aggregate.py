"""Tidy tables from synthetic results in the CONTRACTS.md layout."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from synthetic import SynthRun, make_thesis_results, write_run, write_runs, write_spec_runs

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


# -- issue 21: budgets read from the steps used; one (task, label, seed) never pooled twice ----------
HUGE = 960_000_000


def test_steps_used_and_stopped_by_come_from_the_record_not_the_declared_budget(tmp_path):
    # the attack: a profile with env_steps 960M and wall_s 3 gave a "done" run after 3,384 env steps
    runs = [SynthRun("t", "ea", 0, 10.0, budget=HUGE, steps_used=3384, stopped_by="wall_s", wall_limit=3.0,
                     wall_s=3.0),
            # an older record (no env_steps_used/stopped_by in status.json): provenance env_steps, and
            # wall_s inferred from the spec's limit and the wall time
            SynthRun("t", "ea", 1, 10.0, budget=HUGE, steps_used=3384, wall_limit=3.0, wall_s=3.2, legacy=True),
            # an older record without a wall limit: steps from provenance, stopped by unknown
            SynthRun("t", "ea", 2, 10.0, budget=20_000, eval_every=5_000, steps_used=17_000, legacy=True),
            # nothing recorded at all: the final evaluation's step, unknown
            SynthRun("t", "ppo", 0, 10.0, budget=20_000, eval_every=5_000),
            SynthRun("t", "ppo", 1, 10.0, budget=20_000, eval_every=5_000, steps_used=20_000, stopped_by="env_steps")]
    t = aggregate.load_tables(write_runs(tmp_path, runs))
    assert {"steps_used", "stopped_by"} <= set(aggregate.RUN_COLUMNS)
    r = t.runs.set_index(["label", "seed"])
    assert r.loc[("ea", 0), "steps_used"] == 3384 and r.loc[("ea", 0), "stopped_by"] == "wall_s"
    assert r.loc[("ea", 1), "steps_used"] == 3384 and r.loc[("ea", 1), "stopped_by"] == "wall_s"
    assert r.loc[("ea", 2), "steps_used"] == 17_000 and r.loc[("ea", 2), "stopped_by"] == "unknown"
    assert r.loc[("ppo", 0), "steps_used"] == 20_000 and r.loc[("ppo", 0), "stopped_by"] == "unknown"
    assert r.loc[("ppo", 1), "stopped_by"] == "env_steps"
    ea = t.runs[t.runs.label == "ea"]
    assert aggregate.budget_used(ea) == 3384  # not 960,000,000: the fewest steps any compared run trained
    assert aggregate.budget_used(t.runs[t.runs.label == "ppo"]) == 20_000
    assert np.isnan(aggregate.budget_used(t.runs.iloc[0:0]))
    assert sorted(aggregate.short_stops(t.runs).seed) == [0, 1] and set(aggregate.short_stops(t.runs).label) == {"ea"}
    assert aggregate.short_stops(t.runs[t.runs.label == "ppo"]).empty
    assert "3,384 of 960,000,000 env steps" in aggregate.short_stop_text(ea)


def test_metered_steps_past_the_budget_are_not_scored(tmp_path):
    t = aggregate.load_tables(write_runs(tmp_path, [SynthRun("t", "ea", 0, 10.0, budget=20_000, eval_every=5_000),
                                                    SynthRun("t", "ea", 1, 10.0, budget=20_000, eval_every=5_000)]))
    assert len(t.runs) == 2
    # the meter says 25,000 while the curve's last evaluation is within the budget
    d = next(p for p in (tmp_path / "synthetic" / "smoke" / "runs").iterdir() if p.is_dir()
             and t.runs.set_index("run_id").loc[p.name, "seed"] == 1)
    import json
    st = json.loads((d / "status.json").read_text())
    st["env_steps_used"] = 25_000
    (d / "status.json").write_text(json.dumps(st))
    t = aggregate.load_tables(tmp_path / "synthetic" / "smoke")
    assert list(t.runs.seed) == [0]
    assert t.excluded.reason.iloc[0].startswith(aggregate.OVER_BUDGET) and "25,000" in t.excluded.reason.iloc[0]


def test_one_seed_written_twice_counts_for_neither_without_a_spec(tmp_path):
    # the attack: seed 0 written twice (another run id), the second one better
    runs = [SynthRun("t", "ea", 0, 100.0), SynthRun("t", "ea", 0, 900.0, run_id="copyofseed00"),
            SynthRun("t", "ea", 1, 100.0)]
    t = aggregate.load_tables(write_runs(tmp_path, runs))
    assert list(t.runs.seed) == [1]  # before: three rows for two seeds
    dup = t.excluded[t.excluded.reason.str.startswith(aggregate.DUPLICATE)]
    assert len(dup) == 2 and set(dup.seed) == {0}
    a, b = sorted(dup.run_id)
    assert b in dup.set_index("run_id").loc[a, "reason"] and a in dup.set_index("run_id").loc[b, "reason"]
    assert t.expected is None and "every folder read" in t.binding
    comp = aggregate.completeness(t).set_index("label")
    assert comp.loc["ea", "done"] == 1 and comp.loc["ea", "missing_seeds"] == [0]


def test_load_tables_binds_to_the_spec_read_from_the_path(tmp_path):
    # real run ids of the "smoke" experiment at profile smoke, under results/smoke/smoke
    path, specs = write_spec_runs(tmp_path, "smoke", "smoke", {("thesis/double_pendulum", "ea"): 100.0})
    # a stale folder (another config/budget) for seed 0, far better: through load_tables it counted
    write_run(tmp_path, SynthRun("thesis/double_pendulum", "ea", 0, 7000.0, budget=10_000, eval_every=5_000),
              "smoke", "smoke")
    t = aggregate.load_tables(path)  # no experiment/profile given: read from the path
    assert t.expected is not None and "current expansion of 'smoke' at 'smoke'" in t.binding
    ea = t.runs[t.runs.label == "ea"]
    assert sorted(ea.seed) == [0, 1] and ea.final_return_mean.max() < 200  # the stale 7000 is not pooled
    assert len(t.stale) == 1 and t.stale.seed.iloc[0] == 0
    assert set(ea.run_id) == {s.run_id for s in specs if s.label == "ea"}
    # the same through explicit names
    assert list(aggregate.load_tables(path, "smoke", "smoke").runs.run_id) == list(t.runs.run_id)
    # the explicit way to read every folder: bind=False; seed 0 is then claimed twice and neither counts
    every = aggregate.load_tables(path, bind=False)
    assert every.expected is None and "bind=False" in every.binding
    assert sorted(every.runs.seed) == [1] and (every.excluded.reason.str.startswith(aggregate.DUPLICATE)).sum() == 2


def test_a_folder_under_a_current_id_claiming_another_seed_is_not_pooled(tmp_path):
    path, specs = write_spec_runs(tmp_path, "smoke", "smoke", {("thesis/double_pendulum", "ea"): 100.0})
    ids = {s.seed: s.run_id for s in specs if s.label == "ea"}
    import shutil
    shutil.rmtree(path / "runs" / ids[1])  # seed 1 missing; its id filled with a second copy of seed 0
    write_run(tmp_path, SynthRun("thesis/double_pendulum", "ea", 0, 7000.0, budget=10_000, eval_every=5_000,
                                 run_id=ids[1]), "smoke", "smoke")
    t = aggregate.load_for_spec(tmp_path, "smoke", "smoke")
    ea = t.runs[t.runs.label == "ea"]
    assert list(ea.seed) == [0] and list(ea.run_id) == [ids[0]]
    why = t.excluded.set_index("run_id").loc[ids[1], "reason"]
    assert why.startswith(aggregate.DUPLICATE) and ids[0] in why
    assert aggregate.completeness(t, t.expected).set_index("label").loc["ea", "missing_seeds"] == [1]


CMP_SPEC = ("name: cmp\ndescription: {desc}\ntasks: [thesis/double_pendulum]\nmethods:\n  - {{method: ea, label: ea}}\n"
            "seeds: 2\nprofiles:\n  smoke:\n    budget: {{env_steps: 40_000, eval_every: 10_000, eval_episodes: 2}}\n")


def test_an_experiment_named_by_path_is_not_remembered_across_calls(tmp_path):
    """The source file travels on the Tables (``source``), not in a process-wide registry: after
    ``load_for_spec`` of ``a/cmp.yaml``, another ``cmp`` results folder read by path alone is not bound to
    a/cmp.yaml's expansion (with the registry it was, so the result depended on the order of calls)."""
    (tmp_path / "a").mkdir()
    spec_a = tmp_path / "a" / "cmp.yaml"
    spec_a.write_text(CMP_SPEC.format(desc="from a"))
    write_spec_runs(tmp_path / "ra", spec_a, "smoke", {("thesis/double_pendulum", "ea"): 7000.0})
    t_a = aggregate.load_for_spec(tmp_path / "ra", str(spec_a), "smoke")
    assert t_a.source == str(spec_a) and len(t_a.runs) == 2 and t_a.expected is not None
    other, _ = write_spec_runs(tmp_path / "rb", spec_a, "smoke", {("thesis/double_pendulum", "ea"): 5000.0})
    t_b = aggregate.load_tables(other)  # "cmp" by name: no bench/experiments/cmp.yaml
    assert t_b.expected is None and t_b.binding.startswith("not bound to a spec") and t_b.source == "cmp"
    # the path still binds when it is given, and readers get it from the tables
    t_c = aggregate.load_tables(other, str(spec_a), "smoke")
    assert t_c.expected is not None and t_c.source == str(spec_a)
    from bench.report import content

    assert content.experiment_description(t_c.experiment, t_c.source) == "from a"
    assert content.experiment_description(t_b.experiment, t_b.source) == ""
