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

    with pytest.raises(UnknownMethodError, match=r"unknown method 'nope'.*pip install -e examples/locobench-cem"):
        get_method("nope")


def test_step_meter_refuses_negative():
    with pytest.raises(ValueError):
        StepMeter().add(-1)


# -- seed ranges (issue 13 item 1) ------------------------------------------------------------------
def test_training_evaluation_and_validation_seed_ranges_are_disjoint():
    from algorithms import base
    from algorithms.population_eval import episode_seed
    from bench.run.spec import MAX_SEED

    assert MAX_SEED == base.MAX_RUN_SEED
    last = base.MAX_RUN_SEED - 1
    train = (0, base.TRAIN_SEED_LIMIT - 1)
    evaluation = (base.eval_seeds(0, 1)[0], base.eval_seeds(last, base.EVAL_EPISODES_MAX)[-1])
    validation = (base.validation_seeds(0, 1)[0], base.validation_seeds(last, base.VALIDATION_EPISODES_MAX)[-1])
    assert train[1] < evaluation[0] and evaluation[1] < validation[0] and validation[1] < 2 ** 31
    assert evaluation == (base.EVAL_SEED_BASE, base.EVAL_SEED_BASE + 1000 * last + 999)
    # per run seed the blocks do not overlap either (the stride covers the episode cap)
    assert base.eval_seeds(5, base.EVAL_EPISODES_MAX)[-1] < base.eval_seeds(6, 1)[0]
    assert base.validation_seeds(5, base.VALIDATION_EPISODES_MAX)[-1] < base.validation_seeds(6, 1)[0]
    # the methods' own training seeds stay in the training range
    assert max(episode_seed(s, g, i) for s in (0, last) for g in (0, 7) for i in (0, 99)) < base.TRAIN_SEED_LIMIT
    assert max(base.training_seed(s, k) + 999 for s in (0, 3, last) for k in range(10)) < base.TRAIN_SEED_LIMIT
    assert 1000 * last + 999 < base.TRAIN_SEED_LIMIT  # PPO/SB3 rollout envs: 1000 * seed + i
    with pytest.raises(ValueError, match="n=101"):
        base.validation_seeds(0, 101)
    with pytest.raises(ValueError, match="run seed=1000000"):
        base.eval_seeds(base.MAX_RUN_SEED, 1)


# -- config keys (issue 13 item 7) ------------------------------------------------------------------
def test_empty_defaults_refuse_unknown_keys_unless_the_method_opts_in():
    strict = Method(name="m0", train=lambda *a: None)
    assert strict.resolve_config(None, {}) == {}
    with pytest.raises(KeyError, match=r"'lr'; allowed keys: \[\].*accepts_any_config=True"):
        strict.resolve_config(None, {"lr": 0.1})
    loose = Method(name="m1", train=lambda *a: None, accepts_any_config=True,
                   default_config=lambda t: {"lr": 1e-3})
    assert loose.resolve_config(None, {"anything": [1, 2]}) == {"lr": 1e-3, "anything": [1, 2]}


def test_check_may_return_the_resolved_config_and_check_budget_runs_on_a_budget():
    seen = []
    m = Method(name="m2", train=lambda *a: None, default_config=lambda t: {"a": 1, "sub": {}},
               check=lambda t, c: {**c, "sub": {"x": c["a"] * 2}},
               check_budget=lambda t, c, b: seen.append((c["sub"]["x"], b["env_steps"])))
    cfg = m.resolve_config(None, {"a": 3})
    assert cfg == {"a": 3, "sub": {"x": 6}}
    m.validate_budget(None, cfg, {"env_steps": 10})
    assert seen == [(6, 10)]
