"""The harness's side of the train contract: budget, meter, run log, registry."""
import gymnasium as gym
import numpy as np
import pytest

from algorithms.base import Budget, BudgetError, Method, RunLog, StepMeter, TrainingDiverged, evaluate_policy
from algorithms.policies import NetworkPolicy, PolicySpec


def _factory(seed):
    return gym.make("Pendulum-v1")


def test_budget_validation_names_the_field():
    with pytest.raises(BudgetError, match="env_steps"):
        Budget(env_steps=0)
    with pytest.raises(BudgetError, match="eval_every"):
        Budget(env_steps=10, eval_every=-1)
    with pytest.raises(BudgetError, match="wall_s"):
        Budget(env_steps=10, wall_s=0)


def test_metered_env_counts_every_step():
    b = Budget(env_steps=25, eval_every=10).bind(_factory)
    env = b.make_env(seed=0)
    env.reset(seed=0)
    for _ in range(24):
        env.step(env.action_space.sample())
    assert b.used == 24 and not b.spent()
    env.step(env.action_space.sample())
    assert b.used == 25 and b.spent() and b.remaining == 0


def test_metered_vec_env_counts_n_envs_per_step():
    b = Budget(env_steps=100).bind(_factory)
    venv = b.make_vec_env(3, seed=1, subprocess=False)
    venv.reset()
    for _ in range(4):
        venv.step(np.zeros((3, 1), dtype=np.float32))
    assert b.used == 12


def test_maybe_evaluate_follows_the_interval():
    b = Budget(env_steps=1000, eval_every=100)
    calls = []
    log = RunLog(b, evaluator=lambda p: calls.append(b.used) or
                 __import__("algorithms.base", fromlist=["EvalResult"]).EvalResult(np.array([1.0]), np.array([5])))
    for step in [0, 50, 99, 100, 150, 250, 260, 300]:
        b.meter.count = step
        log.maybe_evaluate(object())
    assert calls == [0, 100, 250, 300]
    assert [r["env_steps"] for r in log.curve] == [0, 100, 250, 300]


def test_nan_scalar_is_a_divergence():
    log = RunLog(Budget(env_steps=10))
    with pytest.raises(TrainingDiverged, match="loss"):
        log.scalars(loss=float("nan"))


def test_evaluate_policy_is_deterministic_and_counts_lengths():
    spec = PolicySpec((3, 8, 1))
    pol = NetworkPolicy(spec, spec.xavier(np.random.default_rng(0)))
    r1 = evaluate_policy(_factory, pol, [5, 6])
    r2 = evaluate_policy(_factory, pol, [5, 6])
    np.testing.assert_array_equal(r1.returns, r2.returns)
    assert list(r1.lengths) == [200, 200]


def test_method_rejects_unknown_config_keys():
    m = Method(name="m", train=lambda *a: None, default_config=lambda t: {"lr": 1e-3})
    assert m.resolve_config(None, {"lr": 0.1}) == {"lr": 0.1}
    with pytest.raises(KeyError, match="'lrr'.*allowed keys: \\['lr'\\]"):
        m.resolve_config(None, {"lrr": 0.1})


def test_unknown_method_lists_available():
    from algorithms.registry import UnknownMethodError, get_method

    with pytest.raises(UnknownMethodError, match="unknown method 'nope'"):
        get_method("nope")


def test_step_meter_refuses_negative():
    with pytest.raises(ValueError):
        StepMeter().add(-1)
