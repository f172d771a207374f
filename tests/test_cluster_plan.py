"""The cluster planner: a run's time on c cores, the malleable schedule, the floor and the CLI."""
from __future__ import annotations

import subprocess
import sys
from types import SimpleNamespace

import pytest

from bench.run.cluster import LayoutTable, RunModel, list_schedule, model_from_run, model_run, plan_cluster, tail_calls
from bench.run.plan import RateTable

LAY = LayoutTable(ea_serial_share={"t": 0.1}, ea_steps_per_generation={"t": 1000.0}, ea_population={"t": 480.0},
                  ppo_learner_share={"t": 0.25}, rtt_s=0.01, bandwidth_bytes_s=1e9, actor_start_s=1.0, ea_call_s=0.02,
                  ppo_call_s=0.03)


def _model(**kw) -> RunModel:
    base = dict(run_id="r", task="t", label="ea", method="ea", single_s=100.0, serial_s=10.0, cap=8, syncs=10,
                sync_s=0.1)
    return RunModel(**{**base, **kw})


def test_run_time_on_c_cores_by_hand():
    m = _model()
    assert m.seconds(1) == 100.0                       # one core: the measured single-slot time
    assert m.seconds(4) == pytest.approx(10 + 90 / 4 + 10 * 0.1)
    assert m.seconds(100) == m.seconds(8) == pytest.approx(10 + 90 / 8 + 1)   # capped
    assert m.floor_s == pytest.approx(22.25)
    assert m.cores_for(34.0) == 4 and m.cores_for(100.0) == 1 and m.cores_for(20.0) is None
    assert _model(cap=1).seconds(64) == 100.0          # not spread
    assert _model(start_s=2.5).seconds(4) == pytest.approx(10 + 90 / 4 + 10 * 0.1 + 2.5)   # the actors' start
    # what goes out to every actor: 10 syncs x 4 actors x 0.05 s more
    assert _model(sync_per_core_s=0.05).seconds(4) == pytest.approx(10 + 90 / 4 + 10 * (0.1 + 4 * 0.05))


def test_tail_calls_by_hand():
    # 4 individuals, worst case 10 steps, 5 taken: 40 left -> 4 fit (20 taken), 20 -> 2 (10), 10 -> 1 (5), 5: none
    assert tail_calls(4, 10, 5.0) == 3
    assert tail_calls(4, 10, 10.0) == 1                # every episode at its worst case: the one call of a generation
    assert tail_calls(1, 10, 1.0) == 1


def test_list_schedule_by_hand():
    runs = [_model(run_id=str(i), cap=1, serial_s=10.0, single_s=10.0) for i in range(3)]
    assert list_schedule(runs, {r.run_id: 1 for r in runs}, 2) == 20.0
    assert list_schedule(runs, {r.run_id: 1 for r in runs}, 3) == 10.0
    two = [_model(run_id="a"), _model(run_id="b", cap=1, serial_s=30.0, single_s=30.0)]
    # a on 4 cores (33.5 s) and b on 1 (30 s) side by side on 5 cores
    assert list_schedule(two, {"a": 4, "b": 1}, 5) == pytest.approx(33.5)
    # on 4 cores b must wait for a
    assert list_schedule(two, {"a": 4, "b": 1}, 4) == pytest.approx(63.5)


def _spec(rid: str, method: str, steps: int, label: str | None = None) -> SimpleNamespace:
    return SimpleNamespace(run_id=rid, task="t", label=label or method, method=method, budget={"env_steps": steps},
                           config={"population": 128, "lockstep_batch": 48})


def test_ea_model_from_the_layout_numbers(monkeypatch):
    import bench.run.cluster as cl

    monkeypatch.setattr(cl, "_n_params", lambda task: 1000)
    rates = RateTable(rates={"t": {"ea": 1000.0}}, machine={}, jobs=1)
    monkeypatch.setattr(cl, "_horizon", lambda task: 100)
    m = model_run(_spec("e", "ea", 1_000_000), rates, LAY)
    assert m.single_s == 1000.0 and m.serial_s == pytest.approx(100.0)
    assert m.cap == 10                                 # population 480 / lockstep batch 48
    # 1M steps / 1000 steps per generation, plus the budget's last rounds (480 x 100 worst, 1000 / 480 each)
    assert m.syncs == pytest.approx(1000.0 + tail_calls(480, 100, 1000 / 480))
    # results back once (16 bytes each), the genomes (8 bytes x 1000 parameters each) out to every actor
    assert m.sync_s == pytest.approx(0.02 + 480 * 16 / 1e9) and m.sync_per_core_s == pytest.approx(480 * 8000 / 1e9)
    assert m.start_s == 1.0


def test_the_floor_is_the_longest_run_at_its_cap_and_unspread_methods_keep_their_time(monkeypatch):
    import bench.run.cluster as cl

    monkeypatch.setattr(cl, "_n_params", lambda task: 1000)
    monkeypatch.setattr(cl, "_horizon", lambda task: 100)
    rates = RateTable(rates={"t": {"ea": 1000.0, "sb3_ppo": 100.0}}, machine={}, jobs=1)
    specs = [_spec(f"e{i}", "ea", 2_000_000) for i in range(4)] + [_spec("s", "sb3_ppo", 10_000)]
    cp = plan_cluster(specs, rates, LAY, nodes=4, cores_per_node=10)
    ea = next(m for m in cp.runs if m.method == "ea")
    assert cp.floor_s == pytest.approx(ea.seconds(10))  # the EA at 10 cores is still longer than SB3's 100 s
    assert cp.critical.method == "ea" and cp.wall_s >= cp.floor_s
    assert cp.cores["s"] == 1                          # SB3 is not spread
    assert sum(cp.cores[f"e{i}"] for i in range(4)) <= 40
    one = plan_cluster(specs, rates, LAY, nodes=1, cores_per_node=1)
    assert one.wall_s == pytest.approx(4 * 2000.0 + 100.0)   # one core: everything in a row


def test_plan_cli_prints_estimate_critical_path_and_floor():
    out = subprocess.run([sys.executable, "-m", "bench.cli", "plan", "thesis", "--profile", "thesis", "--backend", "ray",
                          "--nodes", "16", "--cores-per-node", "16"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    for want in ("cluster: 16 nodes x 16 cores = 256 cores; expected wall time", "critical path:", "floor:",
                 "slowest run of each method"):
        assert want in out.stdout
    bad = subprocess.run([sys.executable, "-m", "bench.cli", "plan", "thesis", "--profile", "thesis", "--nodes", "4"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "--cores-per-node" in bad.stderr


def test_the_model_of_a_spread_run_from_its_one_core_numbers_by_hand(monkeypatch):
    """What `locobench perf cluster` checks: the spread run predicted from the one-core run's provenance."""
    import bench.run.cluster as cl

    monkeypatch.setattr(cl, "_n_params", lambda task: 1000)
    ea = SimpleNamespace(run_id="e", task="thesis/walker2d", label="ea", method="ea", config={})
    prov = {"wall_s": 10.0, "env_steps": 100_000,
            "method": {"population_eval_s": 8.0, "population_eval_calls": 50, "population_eval_rows": 2000}}
    m = model_from_run(ea, prov, 2, LAY)
    # serial 2 s + 8 s / 2 + 50 x (20 ms + 40 rows x (16 bytes back + 2 actors x 8000 out) / 1 GB/s) + 1 s start
    assert m.seconds(2) == pytest.approx(2 + 4 + 50 * (0.02 + 40 * (16 + 2 * 8000) / 1e9) + 1.0)
    # two checkpoints of 0.5 GB go to the head node once more: 1 s at 1 GB/s
    saved = model_from_run(ea, {**prov, "checkpoint": {"checkpoints_saved": 2, "checkpoint_bytes": 500_000_000}}, 2, LAY)
    assert saved.seconds(2) == pytest.approx(m.seconds(2) + 1.0)
    ppo = SimpleNamespace(run_id="p", task="thesis/walker2d", label="ppo", method="ppo", config={})
    prov = {"wall_s": 20.0, "env_steps": 120_000, "method": {"ppo_rollout_local": {
        "batches": 30, "seconds": 9.0, "spreadable_batches": 12, "spreadable_s": 6.0}}}
    from tasks.registry import get_task
    task = get_task("thesis/walker2d")
    row = (task.obs_dim + task.act_dim + 3) * 8
    m = model_from_run(ppo, prov, 2, LAY)
    # serial 14 s + 6 s / 2 + 12 x (30 ms + (4000 rows x row + 2 x 8000 weights) / 1 GB/s) + 1 s start
    assert m.seconds(2) == pytest.approx(14 + 3 + 12 * (0.03 + (4000 * row + 2 * 8000) / 1e9) + 1.0)
    with pytest.raises(ValueError, match="sb3_ppo"):
        model_from_run(SimpleNamespace(**{**ppo.__dict__, "method": "sb3_ppo"}), prov, 2, LAY)


def test_real_runs_write_the_counters_the_check_reads(tmp_path, monkeypatch):
    """model_from_run reads what a run writes: an EA run's evaluate calls and individuals (counted here by
    wrapping the evaluator), a PPO run's local batches (one per iteration) and which of them a spread run
    would hand to actors (those the budget surely pays for: all but the last traj_per_batch x horizon steps)."""
    import json

    from algorithms import population_ray
    from bench.run import runner, store

    calls, rows = [], []
    real = population_ray.TimedEvaluator.evaluate
    monkeypatch.setattr(population_ray.TimedEvaluator, "evaluate",
                        lambda self, flats, *a, **k: calls.append(1) or rows.append(len(flats)) or real(self, flats, *a, **k))
    exp = tmp_path / "counters.yaml"
    exp.write_text("name: counters\ntasks: [thesis/double_pendulum]\nmethods:\n  - method: ea\n    config: {population: 4}\n"
                   "  - method: ppo\n    config: {traj_per_batch: 2}\nseeds: [0]\nprofiles:\n  smoke:\n"
                   "    budget: {env_steps: 16000, eval_every: 16000, eval_episodes: 1}\n")
    metas = {}
    for spec in runner.expand(exp, "smoke"):
        rec = runner.compute_record(spec.to_dict())
        assert rec["status"]["state"] == "done", rec["status"].get("error")
        metas[spec.method] = json.loads(rec["files"]["provenance.json"])["method"]
        if spec.method == "ppo":
            import io

            import pandas as pd
            iterations = len(pd.read_parquet(io.BytesIO(rec["files"]["scalars.parquet"])))
    ea = metas["ea"]
    assert ea["population_eval_calls"] == len(calls) > ea["generations"] and ea["population_eval_rows"] == sum(rows)
    loc = metas["ppo"]["ppo_rollout_local"]
    assert loc["batches"] == iterations > loc["spreadable_batches"] > 0
    assert "ppo_rollout" not in metas["ppo"]   # not spread: nothing ran on actors
