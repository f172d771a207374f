"""The meter enforces every budget (issue 21, point 10): a metered env ends its episodes when the budget
runs out and refuses a step past it, so a method written from the README's contract alone is scored.

Hand-computed numbers: a single env with a 10-step budget, a 4-env vector env with a 10-step budget
(4 + 4 + 2: the third step runs out mid-batch), an SB3 VecEnv of 3 envs with a 10-step budget (3 + 3 + 3,
then 1 step left: no step of all 3 fits), and a (1+1) hill climber through the real runner.
"""
from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from algorithms.base import (
    BUDGET_EXHAUSTED,
    BUDGET_TRUNCATED,
    Budget,
    BudgetError,
    Method,
    StepMeter,
)
from algorithms.metering import strip_budget_ends
from algorithms.policies import NetworkPolicy, PolicySpec
from tasks.registry import get_task


class Countdown(gym.Env):
    """Observation = steps taken; terminates at step ``ends_at`` (None: never); reward 1 per step."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float64)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, ends_at: int | None = None) -> None:
        self.ends_at, self.t = ends_at, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.array([0.0]), {}

    def step(self, action):
        self.t += 1
        return np.array([float(self.t)]), 1.0, self.ends_at is not None and self.t >= self.ends_at, False, {}


# -- the single metered env ---------------------------------------------------------------------------
def test_metered_env_ends_the_episode_at_the_budget_and_refuses_the_11th_step():
    b = Budget(env_steps=10).bind(lambda s: Countdown())
    env = b.make_env(0)
    env.reset(seed=0)
    for t in range(1, 10):
        obs, r, term, trunc, info = env.step(np.zeros(1))
        assert (obs[0], term, trunc, info) == (t, False, False, {}) and not b.spent()
    assert b.stopped_by is None
    obs, r, term, trunc, info = env.step(np.zeros(1))   # step 10: the budget runs out
    assert obs[0] == 10 and r == 1.0 and not term and trunc
    assert info == {BUDGET_EXHAUSTED: True, BUDGET_TRUNCATED: True}
    assert b.used == 10 and b.spent() and b.remaining == 0 and b.stopped_by == "env_steps"
    with pytest.raises(BudgetError, match=r"budget 'env_steps'=10 is spent \(the meter is at 10\)"):
        env.step(np.zeros(1))                         # step 11
    env.reset(seed=1)   # a reset takes no step: allowed, but the next step is still refused
    with pytest.raises(BudgetError, match="env_steps'=10"):
        env.step(np.zeros(1))
    assert b.used == 10


def test_an_episode_the_env_ends_itself_at_the_budget_is_not_marked_truncated():
    b = Budget(env_steps=3).bind(lambda s: Countdown(ends_at=3))
    env = b.make_env(0)
    env.reset()
    env.step(np.zeros(1)), env.step(np.zeros(1))
    _, _, term, trunc, info = env.step(np.zeros(1))
    assert term and not trunc and info == {BUDGET_EXHAUSTED: True}   # its own end; the budget is out too
    assert b.stopped_by == "env_steps"


def test_the_meter_refuses_to_pass_its_limit_and_a_budget_view_keeps_the_runs_limit():
    b = Budget(env_steps=100)
    assert b.meter.limit == 100
    b.meter.add(60)
    view = dataclasses.replace(b, env_steps=80)   # the hybrid's EA phase: same meter, smaller budget
    assert view.meter is b.meter and b.meter.limit == 100
    b.meter.add(20)
    assert view.spent() and view.stopped_by == "env_steps" and not b.spent() and b.stopped_by is None
    with pytest.raises(BudgetError, match=r"budget 'env_steps'=100 leaves 20 env steps .*StepMeter.add \(21"):
        b.meter.add(21)
    b.meter.add(20)
    assert b.used == 100 and b.stopped_by == "env_steps"
    b.meter.add(0)   # adding nothing is not a step
    with pytest.raises(BudgetError, match="is spent"):
        b.meter.add(1)
    free = StepMeter()   # a meter without a budget counts only
    free.add(10**12)
    assert free.count == 10**12 and not free.exhausted


def test_stopped_by_remembers_the_wall_clock_limit():
    b = Budget(env_steps=10**9, wall_s=0.05).bind(lambda s: Countdown())
    env = b.make_env(0)
    env.reset()
    env.step(np.zeros(1))
    assert not b.spent() and b.stopped_by is None
    time.sleep(0.06)
    assert b.spent() and b.stopped_by == "wall_s" and b.used == 1
    b.meter.add(10**9 - 1)   # the first reason seen stays
    assert b.stopped_by == "wall_s"


# -- the batched thesis vector env --------------------------------------------------------------------
def _singles(task, n: int, seed: int):
    envs = [task.make_env() for _ in range(n)]
    first = [e.reset(seed=seed + i)[0] for i, e in enumerate(envs)]
    return envs, first


@pytest.mark.parametrize("mode", ["same_step", "disabled"])
def test_vector_env_budget_runs_out_mid_batch(mode):
    """4 envs, budget 10: steps 1 and 2 take 4 each (meter 4, 8); step 3 can pay 2: envs 0 and 1 step
    (meter 10), envs 2 and 3 do not (reward 0, same observation), every episode is truncated by the
    budget; step 4 raises."""
    task = get_task("thesis/double_pendulum")
    b = Budget(env_steps=10).bind(lambda s: task.make_env(s))
    venv = b.make_vec_env(4, 0, subprocess=False, autoreset_mode=mode)
    singles, first = _singles(task, 4, 0)
    try:
        obs, _ = venv.reset()
        assert np.array_equal(obs, np.stack(first))
        a = np.full((4, 1), 0.3)
        for used in (4, 8):
            obs, r, term, trunc, info = venv.step(a)
            ref = [e.step(a[i]) for i, e in enumerate(singles)]
            assert b.used == used and not trunc.any() and BUDGET_EXHAUSTED not in info
            assert np.array_equal(obs, np.stack([x[0] for x in ref])) and np.array_equal(r, [x[1] for x in ref])
        before = obs.copy()
        obs, r, term, trunc, info = venv.step(a)
        ref = [singles[i].step(a[i]) for i in (0, 1)]
        assert b.used == 10 and b.spent() and b.stopped_by == "env_steps"
        assert np.array_equal(obs[:2], np.stack([x[0] for x in ref])) and np.array_equal(r[:2], [x[1] for x in ref])
        assert np.array_equal(obs[2:], before[2:]) and r[2:].tolist() == [0.0, 0.0]
        assert not term.any() and trunc.tolist() == [True] * 4
        assert info[BUDGET_EXHAUSTED].tolist() == [True] * 4 and info[BUDGET_TRUNCATED].tolist() == [True] * 4
        if mode == "same_step":   # nobody is reset: the final observation is the observation
            assert all(np.array_equal(f, o) for f, o in zip(info["final_obs"], obs))
        with pytest.raises(BudgetError, match=r"budget 'env_steps'=10 is spent.*a step of this vector env"):
            venv.step(a)
        assert b.used == 10
    finally:
        venv.close()


def test_vector_env_budget_that_fits_whole_steps_truncates_at_the_last_one():
    """3 envs, budget 6: the second step brings the meter to 6 and truncates all three episodes."""
    task = get_task("thesis/double_pendulum")
    b = Budget(env_steps=6).bind(lambda s: task.make_env(s))
    venv = b.make_vec_env(3, 0, subprocess=False)
    try:
        venv.reset()
        assert not venv.step(np.zeros((3, 1)))[3].any()
        _, r, _, trunc, info = venv.step(np.zeros((3, 1)))
        assert b.used == 6 and trunc.tolist() == [True] * 3 and info[BUDGET_TRUNCATED].tolist() == [True] * 3
        assert (r > 0).all()   # every env stepped
    finally:
        venv.close()


# -- SB3 VecEnvs --------------------------------------------------------------------------------------
def test_sb3_vec_env_ends_every_episode_when_no_step_of_all_envs_fits():
    """3 envs, budget 10: steps at meter 3, 6, 9; 1 step is left, fewer than one step of all 3 envs, so the
    third step ends every episode and the budget is spent at 9 (the meter never passes 10)."""
    b = Budget(env_steps=10).bind(lambda s: Countdown())
    venv = b.make_vec_env(3, 0, subprocess=False)
    venv.reset()
    for _ in range(2):
        _, _, dones, infos = venv.step(np.zeros((3, 1), np.float32))
        assert not dones.any() and not any(BUDGET_EXHAUSTED in i for i in infos)
    obs, _, dones, infos = venv.step(np.zeros((3, 1), np.float32))
    assert b.used == 9 and dones.tolist() == [True] * 3 and b.spent() and b.stopped_by == "env_steps"
    assert all(i[BUDGET_TRUNCATED] and i["TimeLimit.truncated"] for i in infos)
    assert [float(i["terminal_observation"][0]) for i in infos] == [3.0] * 3 and obs[:, 0].tolist() == [3.0] * 3
    kept, raw = strip_budget_ends(dones, infos)   # what a method with its own plan (SB3) sees
    assert not kept.any() and not any("terminal_observation" in i or i["TimeLimit.truncated"] for i in raw)
    with pytest.raises(BudgetError, match=r"is spent .*a step of all 3 envs \(3 env steps\)"):
        venv.step(np.zeros((3, 1), np.float32))
    assert b.used == 9
    venv.close()


def test_sb3_adapter_over_the_vector_env_passes_the_budgets_end_on():
    from tasks.vector import to_sb3

    task = get_task("thesis/double_pendulum")
    b = Budget(env_steps=4).bind(lambda s: task.make_env(s))
    venv = to_sb3(b.make_vec_env(2, 0, subprocess=False))
    venv.reset()
    venv.step(np.zeros((2, 1), np.float32))
    obs, _, dones, infos = venv.step(np.zeros((2, 1), np.float32))
    assert dones.tolist() == [True, True] and all(i[BUDGET_TRUNCATED] and i["TimeLimit.truncated"] for i in infos)
    assert all(np.array_equal(i["terminal_observation"], o) for i, o in zip(infos, obs))
    venv.close()


# -- a (1+1) hill climber written from the README's contract alone, through the real runner ------------
def one_plus_one(task, budget, seed, config, log):
    """(1+1) hill climbing: mutate the parent, keep the child if it is at least as good (README contract:
    every env from budget.make_env, stop when budget.spent(), hand the policy to log.maybe_evaluate)."""
    rng = np.random.default_rng(seed)
    spec = PolicySpec((task.obs_dim, 8, task.act_dim))
    env = budget.make_env(seed)

    def episode(flat):
        pol = NetworkPolicy(spec, flat)
        obs, _ = env.reset(seed=int(rng.integers(1 << 30)))
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(pol.act(obs, None)[0])
            total += float(r)
            done = term or trunc
        return total

    parent = spec.xavier(rng)
    best = episode(parent)
    generation = 0
    while not budget.spent():
        child = parent + config["sigma"] * rng.standard_normal(spec.n_params)
        ret = episode(child)
        if ret >= best:
            parent, best = child, ret
        generation += 1
        log.scalars(best=best)
        log.maybe_evaluate(NetworkPolicy(spec, parent), generation=generation)
    env.close()
    return NetworkPolicy(spec, parent)


ONE_PLUS_ONE = Method(name="one_plus_one", train=one_plus_one, default_config=lambda task: {"sigma": 0.5})


def test_a_hill_climber_from_the_readme_is_scored_within_its_budget(tmp_path):
    from bench.analysis.aggregate import score_problem
    from bench.run import runner, store

    doc = {"name": "hill", "tasks": ["thesis/double_pendulum"],
           "methods": [{"method": "tests.test_metering:ONE_PLUS_ONE", "label": "one_plus_one"}], "seeds": 2,
           "profiles": {"smoke": {"budget": {"env_steps": 12_000, "eval_every": 6000, "eval_episodes": 1}}}}
    exp = tmp_path / "hill.yaml"
    exp.write_text(yaml.safe_dump(doc))
    res = runner.run_matrix(exp, "smoke", results=tmp_path / "r", backend="inline", progress=False)
    assert res.ok and len(res.executed) == 2
    for s in runner.expand(exp, "smoke"):
        rd = store.run_dir(tmp_path / "r", "hill", "smoke", s.run_id)
        status = json.loads((rd / "status.json").read_text())
        prov = json.loads((rd / "provenance.json").read_text())
        assert score_problem(rd) is None, score_problem(rd)
        # its last episode was cut at the budget: exactly 12,000 steps (before: 12,054 and 12,275, not scored)
        assert status["env_steps_used"] == prov["env_steps"] == 12_000 and status["stopped_by"] == "env_steps"
