"""SB3 baselines through the contract: metered step accounting, determinism, deterministic policy, learning."""
import numpy as np
import pytest

from algorithms.base import EVAL_SEED_BASE, Budget, RunLog, evaluate_policy
from algorithms.registry import get_method
from tasks.registry import get_task

TASK = "gym/InvertedDoublePendulum-v5"
TINY = {
    "sb3_ppo": {"n_steps": 64, "batch_size": 32, "n_epochs": 1, "net_arch": [16]},
    "sb3_sac": {"batch_size": 32, "net_arch": [16], "learning_starts": 100},
    "sb3_td3": {"batch_size": 32, "net_arch": [16], "learning_starts": 100},
}


def _run(name, steps, cfg, seed=0, eval_every=None, episodes=1):
    task = get_task(TASK)
    m = get_method(name)
    b = Budget(env_steps=steps, eval_every=eval_every or steps, eval_episodes=episodes).bind(
        lambda s: task.make_env(s))
    seeds = [EVAL_SEED_BASE + i for i in range(episodes)]
    log = RunLog(b, evaluator=lambda pol: evaluate_policy(lambda s: task.make_env(s), pol, seeds))
    pol = m.train(task, b, seed, m.resolve_config(task, cfg), log)
    return b, log, pol


@pytest.mark.parametrize("name,steps,expected", [
    ("sb3_ppo", 150, 128),    # whole rollouts of 64 that fit in 150 (SB3 alone would end at 192)
    ("sb3_sac", 150, 150),    # one step per call: exact
    ("sb3_td3", 150, 150),
])
def test_step_accounting(name, steps, expected):
    b, log, pol = _run(name, steps, TINY[name])
    assert b.meter.count == expected <= b.env_steps
    assert log.evaluate(pol)["env_steps"] == expected   # the harness's final point (bench/runner.py)
    assert log.curve and log.curve[0]["env_steps"] <= 1   # the starting point was evaluated
    arrays = pol.to_arrays()
    assert arrays and all(isinstance(v, np.ndarray) and v.dtype == np.float64 for v in arrays.values())
    obs = get_task(TASK).make_env(0).reset(seed=0)[0]
    a1, a2 = pol.act(obs, None)[0], pol.act(obs, None)[0]
    np.testing.assert_array_equal(a1, a2)   # deterministic
    assert a1.shape == (1,) and np.all(np.abs(a1) <= 1)


def test_ppo_vec_envs_step_accounting():
    b, log, _ = _run("sb3_ppo", 300, {**TINY["sb3_ppo"], "n_envs": 2, "subprocess_envs": False})
    assert b.meter.count == 256   # rollouts of 2 x 64: two fit in 300 (SB3 alone: 384)
    assert log.scalar_rows and log.scalar_rows[-1]["train_n_updates"] == 2   # both were learned from


@pytest.mark.parametrize("name", ["sb3_sac", "sb3_td3"])
@pytest.mark.parametrize("cfg,steps,expected", [
    ({"train_freq": 4}, 150, 150),                             # SB3 alone: 38 collections of 4 = 152
    ({"n_envs": 2, "subprocess_envs": False}, 151, 150),        # 75 steps of 2 envs (SB3 alone: 152)
    ({"n_envs": 2, "subprocess_envs": False, "train_freq": 3}, 151, 150),  # SB3 alone: 13 x 3 x 2 = 156
])
def test_off_policy_never_passes_the_budget(name, cfg, steps, expected):
    b, log, pol = _run(name, steps, {**TINY[name], **cfg})
    assert b.meter.count == expected and log.evaluate(pol)["env_steps"] == expected


def test_budget_below_one_rollout_is_refused_before_compute():
    with pytest.raises(ValueError, match="env_steps.*63.*n_steps x n_envs.*= 64"):
        _run("sb3_ppo", 63, TINY["sb3_ppo"])


def test_learning_starts_capped_at_ten_percent():
    # default learning_starts 10000 -> 10% of a 300-step budget = 30: updates happen
    _, log, _ = _run("sb3_sac", 300, {"batch_size": 16, "net_arch": [16]})
    assert log.scalar_rows and log.scalar_rows[-1]["train_n_updates"] >= 260


def test_sb3_ppo_determinism():
    runs = [_run("sb3_ppo", 256, TINY["sb3_ppo"], seed=5, eval_every=64) for _ in range(2)]
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]
    assert strip(runs[0][1].curve) == strip(runs[1][1].curve)
    a, b = runs[0][2].to_arrays(), runs[1][2].to_arrays()
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_config_errors():
    m = get_method("sb3_ppo")
    with pytest.raises(KeyError, match="n_stepz"):
        m.resolve_config(get_task(TASK), {"n_stepz": 3})
    with pytest.raises(ValueError, match="policy"):
        _run("sb3_ppo", 64, {"policy": "rnn"})


@pytest.mark.slow
def test_sb3_ppo_improves_on_inverted_double_pendulum():
    _, log, _ = _run("sb3_ppo", 60_000, {"n_steps": 1024}, eval_every=10_000, episodes=5)
    first, best = log.curve[0]["return_mean"], max(r["return_mean"] for r in log.curve)
    assert best > 3 * first, (first, best)


@pytest.mark.parametrize("name", ["sb3_ppo", "sb3_sac"])
def test_sb3_writes_nothing_to_the_temp_dir(name, tmp_path, monkeypatch):
    # SB3's default logger (logger.configure(folder=None)) makes tempdir/SB3-<date> per run (issue 22, 10)
    import tempfile
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp))
    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    monkeypatch.setattr(tempfile, "tempdir", None)   # gettempdir() re-reads TMPDIR
    assert tempfile.gettempdir() == str(tmp)
    b, log, _ = _run(name, 150, TINY[name])
    assert b.meter.count > 0 and log.scalar_rows   # it trained, and SB3's train/ values still reach the log
    left = sorted(p.name for p in tmp.iterdir())
    assert not [n for n in left if n.startswith("SB3-")], left
    # the only thing allowed: torch's per-user compile cache (torchinductor_<user>, one per user, made
    # once on torch's first optimizer import in the process, not per run and not SB3's)
    assert [n for n in left if not n.startswith("torchinductor_")] == [], left
