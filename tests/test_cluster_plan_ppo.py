"""The cluster planner's PPO model: thesis runs spread their rollouts over up to traj_per_batch actors,
the learner serial; reference-task PPO runs stay serial."""
from __future__ import annotations

from types import SimpleNamespace

import pytest

from bench.run.cluster import LayoutTable, model_run
from bench.run.plan import RateTable
from tasks.registry import get_task

TASK = "thesis/walker2d"
LAY = LayoutTable(ea_serial_share={}, ea_steps_per_generation={}, ea_population={},
                  ppo_learner_share={TASK: 0.25}, rtt_s=0.01, bandwidth_bytes_s=1e9, actor_start_s=1.0, ea_call_s=0.02,
                  ppo_call_s=0.03)


def _spec(task: str, config: dict) -> SimpleNamespace:
    return SimpleNamespace(run_id="p", task=task, label="ppo", method="ppo", budget={"env_steps": 12_000_000},
                           config=config)


def test_a_thesis_ppo_run_spreads_its_rollouts_with_the_learner_serial(monkeypatch):
    import bench.run.cluster as cl

    monkeypatch.setattr(cl, "_n_params", lambda task: 1000)
    rates = RateTable(rates={TASK: {"ppo": 1000.0}}, machine={}, jobs=1)
    m = model_run(_spec(TASK, {"traj_per_batch": 32, "max_iterations": 1000}), rates, LAY)
    # serial: the learner's measured share, and the last 32 x 2000 steps (collected locally) of the rest
    local = 32 * 2000 / 12_000_000
    assert m.single_s == 12_000.0 and m.serial_s == pytest.approx(3000.0 + 9000.0 * local)
    # the budget pays for 12M / (32 x 2000) = 187.5 iterations of horizon-long episodes, fewer than 1000
    assert m.cap == 32 and m.syncs == pytest.approx(187.5 * (1 - local))
    task = get_task(TASK)
    row = (task.obs_dim + task.act_dim + 3) * 8   # obs, action, reward, flags; next obs only at episode ends
    # the call and the rows back once, the weights (8 bytes x 1000 parameters) out to every actor
    assert m.sync_s == pytest.approx(0.03 + 12_000_000 / 187.5 * row / 1e9) and m.sync_per_core_s == pytest.approx(8000 / 1e9)
    per_iter = 12_000_000 / 187.5
    assert m.seconds(32) == pytest.approx(m.serial_s + (12_000 - m.serial_s) / 32
                                          + m.syncs * (0.03 + (per_iter * row + 32 * 8000) / 1e9) + 1.0)
    # episodes of the EA's measured mean length (20,000 steps / 100 individuals = 200): max_iterations binds
    short = LayoutTable(**{**LAY.__dict__, "ea_steps_per_generation": {TASK: 20_000.0}, "ea_population": {TASK: 100.0}})
    assert model_run(_spec(TASK, {"traj_per_batch": 32, "max_iterations": 1000}), rates, short).syncs == \
        pytest.approx(1000 * (1 - local))
    assert m.seconds(1) == 12_000.0
    # without max_iterations: the fewest iterations the budget allows (every episode at the horizon, 2000)
    fewest = model_run(_spec(TASK, {"traj_per_batch": 32}), rates, LAY)
    assert fewest.syncs == pytest.approx(12_000_000 / (32 * 2000) * (1 - local))


def test_unmeasured_or_reference_ppo_runs_stay_serial():
    rates = RateTable(rates={TASK: {"ppo": 1000.0}, "gym/Hopper-v5": {"ppo": 1000.0}}, machine={}, jobs=1)
    lay = LayoutTable(**{**LAY.__dict__, "ppo_learner_share": {}})
    assert model_run(_spec(TASK, {"traj_per_batch": 32}), rates, lay).cap == 1
    assert model_run(_spec("gym/Hopper-v5", {"traj_per_batch": 32}), rates, LAY).cap == 1
