"""The hybrid's candidates as parallel Ray tasks (algorithms/hybrid_ray.py): the serial run's record bit for bit
(curve rows with their env_steps and ppo_steps, scalars, candidates and validation rows, the main curve, the
returned and the candidates' policies, the meter), wall-clock columns aside; and the serial path where the
parallel one could not give those numbers."""
import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest

from algorithms import hybrid
from algorithms.base import EVAL_SEED_BASE, Budget, Layout, RunLog, evaluate_policy
from algorithms.torch_private import torch_scope
from tasks.registry import TaskSpec, get_task

ray = pytest.importorskip("ray")

ROOT = Path(__file__).resolve().parents[1]
TASK = get_task("thesis/double_pendulum")


@dataclasses.dataclass(frozen=True)
class _ShortTask(TaskSpec):
    """The double pendulum with a 400-step horizon (as tests/test_hybrid.py's), so the run stays short."""

    def make_env(self, seed=None, **kwargs):
        return super().make_env(seed, max_episode_steps=self.horizon, **kwargs)


SHORT = _ShortTask(**{**{f.name: getattr(TASK, f.name) for f in dataclasses.fields(TASK)}, "horizon": 400})
#: 3 candidates from 3 niches (merge_scale 0.5 keeps the pendulum's niches apart, as in tests/test_hybrid.py)
CFG = {"n_candidates": 3, "validation_episodes": 1, "burn_in_iterations": 1, "ea_fraction": 0.6,
       "ea": {"population": 8, "workers": 1, "merge_scale": 0.5}, "ppo": {"n_envs": 1, "traj_per_batch": 2}}
STEPS, EVAL_EVERY = 30_000, 5_000


@pytest.fixture(scope="module")
def local_ray():
    """A new local Ray instance (never a cluster already running here) of 3 CPUs whose workers import this checkout and this test module."""
    ray.init(address="local", num_cpus=3, log_to_driver=False, include_dashboard=False,
             runtime_env={"env_vars": {"PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "tests")]),
                                       "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}})
    try:
        yield
    finally:
        ray.shutdown()


def _run(layout, cfg=CFG, **budget):
    b = Budget(env_steps=STEPS, eval_every=EVAL_EVERY, eval_episodes=1, layout=layout, **budget)
    b.bind(lambda s: SHORT.make_env(s))
    log = RunLog(b, evaluator=lambda p: evaluate_policy(lambda s: SHORT.make_env(s), p, [EVAL_SEED_BASE]))
    with torch_scope(threads=1, seed=3):
        policy, rows = hybrid.run_hybrid(SHORT, b, 3, cfg, log)
    return policy, rows, log, b


def _record(policy, rows, log, b):
    """What the run's record holds, wall-clock columns dropped."""
    def nowall(table):
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in table]
    return {"curve": nowall(log.curve), "scalars": nowall(log.scalar_rows), "extras": log.extras,
            "meta": {k: v for k, v in log.meta.items() if not k.endswith("_s")},   # seconds: when, not what
            "rows": rows, "meter": (b.meter.count, b.meter.closed), "policy": policy.flat.tolist(),
            "policy_meta": {k: v for k, v in policy.meta.items()},
            "candidates": {k: p.flat.tolist() for k, p in policy.extra_policies.items()},
            "state": {k: v for k, v in log.state_dict().items() if k in ("next_eval", "clock")}}


@pytest.fixture
def local_ea(monkeypatch):
    """The EA phase on local processes whatever the layout (the fast tests start no Ray instance)."""
    from algorithms import ea as ea_mod

    local_eval = ea_mod.population_evaluator
    monkeypatch.setattr(ea_mod, "population_evaluator", lambda layout, *a: local_eval(Layout(), *a))


def test_candidates_on_budgets_of_their_own_replay_to_the_serial_record(local_ea, monkeypatch):
    """The fast version (no Ray): each candidate's task run in this process on its own budget (meter at 0),
    replayed in order, gives the serial record bit for bit."""
    from algorithms import hybrid_ray

    serial = _record(*_run(Layout()))

    def in_process(run, cands, cores):
        job = hybrid_ray.make_job(run)
        for c in cands:
            yield hybrid_ray.replay(run, hybrid_ray._run_candidate(job, c), float(run.budget.elapsed()))
    monkeypatch.setattr(hybrid_ray, "run_candidates", in_process)
    replayed = _record(*_run(Layout("ray", cores=3)))
    for key in serial:
        assert replayed[key] == serial[key], key


@pytest.mark.slow
def test_parallel_candidates_give_the_serial_record_bit_for_bit(local_ray, monkeypatch):
    from algorithms import hybrid_ray

    serial = _record(*_run(Layout()))
    assert len(serial["rows"]) == 3 and len({r["niche_id"] for r in serial["rows"]}) == 3
    calls = []
    real = hybrid_ray.run_candidates
    monkeypatch.setattr(hybrid_ray, "run_candidates", lambda *a: calls.append(a[2]) or real(*a))
    parallel = _record(*_run(Layout("ray", cores=3)))
    assert calls == [3], "the spread layout did not run the candidates as Ray tasks"
    for key in serial:
        assert parallel[key] == serial[key], key
    two = _record(*_run(Layout("ray", cores=2)))   # fewer tasks in flight than candidates: the same record
    assert two == serial


def test_shared_budget_and_a_wall_clock_limit_keep_the_serial_path(local_ea, monkeypatch):
    """'shared' allocations read the meter, and a wall-clock limit would cut a task where the serial run is
    not cut: both stay serial (no Ray needed)."""
    from algorithms import hybrid_ray

    def refuse(*a):
        raise AssertionError("ran the candidates in parallel")
    monkeypatch.setattr(hybrid_ray, "run_candidates", refuse)
    small = {**CFG, "n_candidates": 2}
    _run(Layout("ray", cores=2), {**small, "candidate_budget": "shared"})
    _run(Layout("ray", cores=2), small, wall_s=1e6)
    _run(Layout("ray", cores=1), small)   # one core: nothing to spread
