"""PPO (algorithm 2): clipping, bootstrapping, step accounting, determinism, sigma modes, hybrid hooks."""
import dataclasses
import time

import gymnasium as gym
import numpy as np
import pytest
import torch

from algorithms.base import EVAL_SEED_BASE, Budget, RunLog, evaluate_policy
from algorithms.policies import NetworkPolicy
from algorithms.ppo import PPO, ppo_clip_loss, resolve_config
from algorithms.registry import get_method
from algorithms.torch_private import torch_scope
from tasks.registry import get_task


class ConstEnv(gym.Env):
    """Reward 1 per step; ends after ``length`` steps by termination or by a time limit."""

    def __init__(self, length: int = 3, terminate: bool = False):
        self.observation_space = gym.spaces.Box(-1, 1, (2,), np.float64)
        self.action_space = gym.spaces.Box(-1, 1, (1,), np.float32)
        self.length, self.terminate = length, terminate

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(2), {}

    def step(self, a):
        self.t += 1
        done = self.t >= self.length
        return np.full(2, 0.1 * self.t), 1.0, done and self.terminate, done and not self.terminate, {}


@dataclasses.dataclass
class TinyTask:
    terminate: bool = False
    kind: str = "test"   # "thesis": whole-trajectory batches on one Gym env per trajectory
    name: str = "test/const"
    obs_dim: int = 2
    act_dim: int = 1
    horizon: int = 3
    layers: tuple = (2, 4, 1)
    max_return: float = 3.0

    def make_env(self, seed=None):
        return ConstEnv(3, self.terminate)


def _run(task, steps, cfg, seed=0, eval_every=None):
    b = Budget(env_steps=steps, eval_every=eval_every or steps, eval_episodes=1).bind(lambda s: task.make_env(s))
    log = RunLog(b, evaluator=lambda pol: evaluate_policy(lambda s: task.make_env(s), pol, [EVAL_SEED_BASE]))
    pol = get_method("ppo").train(task, b, seed, cfg, log)
    return b, log, pol


FAST = {"traj_per_batch": 2, "n_envs": 1}


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """One torch thread, as ``train`` and the runner give a run: tests that build learners directly get the
    numbers a run gets (a second thread changes float rounding); restored after each test."""
    with torch_scope(threads=1):
        yield


def test_clip_gradient_zero_outside_trust_region():
    eps = 0.2
    ratio = torch.tensor([1.3, 0.7, 1.3, 0.7, 1.1, 0.9], requires_grad=True)
    adv = torch.tensor([1.0, -1.0, -1.0, 1.0, 1.0, -1.0])
    ppo_clip_loss(ratio, adv, eps).backward()
    g = ratio.grad.numpy()
    # outside the region in the improving direction: exactly zero
    assert g[0] == 0.0 and g[1] == 0.0
    # outside but in the worsening direction, and inside: -A/n (loss = -mean)
    np.testing.assert_allclose(g[2:], -adv[2:].numpy() / 6, rtol=1e-6)


@pytest.mark.parametrize("terminate,expected_last", [(False, 1.0 + 0.5 * 7.0), (True, 1.0)])
def test_truncation_bootstraps_termination_does_not(terminate, expected_last):
    task = TinyTask(terminate=terminate)
    b = Budget(env_steps=100).bind(lambda s: task.make_env(s))
    ppo = PPO(task, b, 0, {"traj_per_batch": 1, "n_envs": 1, "gamma": 0.5, "normalize_advantages": False},
              RunLog(b))
    with torch.no_grad():   # V == 7 everywhere
        for m in ppo.value:
            if isinstance(m, torch.nn.Linear):
                m.weight.zero_(); m.bias.zero_()
        ppo.value[-1].bias.fill_(7.0)
    batch = ppo.collect()
    ppo.close()
    assert batch.n == 3 and batch.ends.tolist() == [False, False, True]
    # G2 = 1 + .5*V(s_T) if truncated else 1; G1 = 1 + .5*G2; G0 = 1 + .5*G1
    g2 = expected_last
    np.testing.assert_allclose(batch.targets, [1 + 0.5 * (1 + 0.5 * g2), 1 + 0.5 * g2, g2])
    np.testing.assert_allclose(batch.advantages, batch.targets - 7.0)


@pytest.mark.parametrize("n_envs", [1, 2])
def test_step_accounting(n_envs):
    task = get_task("thesis/double_pendulum")
    b, log, _ = _run(task, 1500, {"traj_per_batch": 2, "n_envs": n_envs, "subprocess_envs": False})
    last_batch = log.scalar_rows[-1]["batch_steps"]
    assert b.meter.count >= 1500 > b.meter.count - last_batch
    assert sum(r["batch_steps"] for r in log.scalar_rows) == b.meter.count


def test_determinism_same_seed_same_curve():
    task = get_task("thesis/double_pendulum")
    runs = [_run(task, 3000, {**FAST, "n_envs": 2, "subprocess_envs": False}, seed=3, eval_every=1000)
            for _ in range(2)]
    (b1, l1, p1), (b2, l2, p2) = runs
    assert b1.meter.count == b2.meter.count
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]
    assert strip(l1.curve) == strip(l2.curve) and strip(l1.scalar_rows) == strip(l2.scalar_rows)
    np.testing.assert_array_equal(p1.to_arrays()["flat"], p2.to_arrays()["flat"])
    b3, l3, p3 = _run(task, 3000, {**FAST, "n_envs": 2, "subprocess_envs": False}, seed=4)
    assert not np.array_equal(p1.to_arrays()["flat"], p3.to_arrays()["flat"])


@pytest.mark.parametrize("mode", ["decay", "param", "network"])
def test_sigma_modes_run_and_learn_something(mode):
    task = get_task("thesis/double_pendulum")
    b, log, pol = _run(task, 2000, {**FAST, "sigma_mode": mode, "lr": 1e-3})
    assert isinstance(pol, NetworkPolicy) and pol.spec.layers == (6, 32, 16, 1)
    assert all(np.isfinite(r["policy_loss"]) and r["approx_kl"] >= 0 for r in log.scalar_rows)
    if mode == "param":
        assert log.scalar_rows[-1]["sigma"] != 0.5   # the learned sigma moved


def test_decay_schedule_endpoints():
    task = get_task("thesis/double_pendulum")
    b = Budget(env_steps=10_000).bind(lambda s: task.make_env(s))
    ppo = PPO(task, b, 0, FAST, RunLog(b))
    # appendix B: per iteration, over PPO_max_iterations (5000 on the pendulum)
    assert ppo.cfg["max_iterations"] == 5000
    assert ppo.sigma_at_iteration(0) == pytest.approx(0.5)
    assert ppo.sigma_at_iteration(4999) == pytest.approx(0.2) and ppo.sigma_at_iteration(9999) == pytest.approx(0.2)
    assert ppo.sigma_at_iteration(2499.5) == pytest.approx(np.sqrt(0.5 * 0.2))   # exponential: geometric mean halfway
    # without max_iterations: the same exponential over the step span
    assert ppo.sigma_at(0) == pytest.approx(0.5)
    assert ppo.sigma_at(10_000) == pytest.approx(0.2)
    assert ppo.sigma_at(5_000) == pytest.approx(np.sqrt(0.5 * 0.2))
    ppo._span = (2_000, 4_000)   # the hybrid's span: from learn() start to ``until``
    assert ppo.sigma_at(2_000) == pytest.approx(0.5) and ppo.sigma_at(4_000) == pytest.approx(0.2)


def test_max_iterations_stops_and_sigma_decays_per_iteration():
    """3 iterations at most; sigma 0.5, sqrt(0.5 * 0.2), 0.2 at iterations 0, 1, 2 whatever the steps."""
    task = get_task("thesis/double_pendulum")
    b, log, _ = _run(task, 1_000_000, {**FAST, "max_iterations": 3})
    rows = log.scalar_rows
    assert [r["iteration"] for r in rows] == [1, 2, 3] and b.meter.count < 1_000_000
    np.testing.assert_allclose([r["sigma"] for r in rows], [0.5, np.sqrt(0.1), 0.2], rtol=1e-12)
    assert len({r["batch_steps"] for r in rows}) > 1   # batches of different lengths, the same schedule


def _registry_configs() -> dict:
    from algorithms.registry import list_methods
    out = {}
    for task_name in ("thesis/double_pendulum", "thesis/walker2d", "thesis/humanoid", "gym/Walker2d-v5"):
        task = get_task(task_name)
        for name in ("ppo", "ea", "hybrid", "sb3_ppo", "sb3_sac", "sb3_td3"):
            if task.kind != "thesis" and name in ("ea", "hybrid"):
                continue   # the EA needs a Body
            out[(task_name, name)] = get_method(name).resolve_config(task, {})
    assert {"ppo", "ea", "hybrid", "sb3_ppo", "sb3_sac", "sb3_td3"} <= {m[0] for m in list_methods()}
    return out


def test_configs_and_run_ids_do_not_depend_on_the_host(monkeypatch):
    """Issue 13 item 5: every built-in method's resolved config, and the thesis experiment's run ids,
    are the same with 1, 2 or 64 cores."""
    import os

    from bench.run.runner import expand

    seen = []
    for cores in (1, 2, 64):
        monkeypatch.setattr(os, "cpu_count", lambda cores=cores: cores)
        monkeypatch.setattr(os, "sched_getaffinity", lambda pid, cores=cores: set(range(cores)), raising=False)
        seen.append((_registry_configs(), [s.run_id for s in expand("thesis", "smoke")]))
    assert seen[0] == seen[1] == seen[2]
    ppo_cfg = seen[0][0][("thesis/walker2d", "ppo")]
    assert ppo_cfg["n_envs"] is None and ppo_cfg["max_iterations"] == 15000   # one env per trajectory


def test_rollout_env_count_is_one_per_trajectory():
    task = get_task("thesis/double_pendulum")
    b = Budget(env_steps=100_000).bind(lambda s: task.make_env(s))
    ppo = PPO(task, b, 0, {"traj_per_batch": 3}, RunLog(b))
    batch = ppo.collect()
    assert ppo._pool.n == 3 and ppo._pool.venv.num_envs == 3
    ppo.close()
    # a batch is exactly traj_per_batch whole episodes, episode-major
    assert len(batch.episode_returns) == 3 and int(batch.ends.sum()) == 3 and batch.n == sum(batch.episode_lengths)
    with pytest.raises(ValueError, match="n_envs"):
        resolve_config(task, {"n_envs": 0})


def _collect_twice(task, cfg, rollout_envs="vector", steps=100_000):
    b = Budget(env_steps=steps).bind(lambda s: task.make_env(s))
    ppo = PPO(task, b, 0, cfg, RunLog(b), rollout_envs=rollout_envs)
    out = [ppo.collect(), ppo.collect()]
    ppo.close()
    return out, b.meter.count


@pytest.mark.parametrize("task_name", ["thesis/walker2d", "thesis/double_pendulum"])
def test_vector_rollouts_equal_the_per_env_gym_reference(task_name):
    """The batched vector env (1 and 2 workers, or 3 envs for 4 trajectories) gives the batches that one
    single Gym env per trajectory gives, bit for bit: the numbers depend on neither workers nor n_envs."""
    task = get_task(task_name)
    ref, n_ref = _collect_twice(task, {"traj_per_batch": 4}, "gym")
    for cfg in ({"workers": 1}, {"workers": 2}, {"n_envs": 3, "workers": 2}):
        got, n = _collect_twice(task, {"traj_per_batch": 4, **cfg})
        assert n == n_ref
        for x, y in zip(ref, got):
            for f in ("obs", "actions", "advantages", "targets", "ends"):
                np.testing.assert_array_equal(getattr(x, f), getattr(y, f), err_msg=f"{cfg} {f}")
            assert x.episode_returns == y.episode_returns and x.episode_lengths == y.episode_lengths


def test_training_identical_for_1_and_2_workers():
    task = get_task("thesis/walker2d")
    runs = [_run(task, 4000, {"traj_per_batch": 4, "workers": w}, seed=2, eval_every=1000) for w in (1, 2)]
    (b1, l1, p1), (b2, l2, p2) = runs
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]   # noqa: E731
    assert b1.meter.count == b2.meter.count <= 4000
    assert strip(l1.curve) == strip(l2.curve) and strip(l1.scalar_rows) == strip(l2.scalar_rows)
    np.testing.assert_array_equal(p1.to_arrays()["flat"], p2.to_arrays()["flat"])


@pytest.mark.parametrize("task_name,cfg", [("thesis/double_pendulum", {"traj_per_batch": 4}),
                                           ("thesis/walker2d", {}),
                                           ("gym/InvertedPendulum-v5", {"n_envs": 2, "max_steps_per_batch": 512})])
def test_hard_budget(task_name, cfg):
    """Issue 13 item 4: the meter never passes the budget, nor does the harness's final evaluation."""
    task = get_task(task_name)
    budget = 2_345
    b, log, pol = _run(task, budget, cfg)
    final = log.evaluate(pol)   # the harness's final point (bench/runner.py compute_record)
    assert b.meter.count <= budget and final["env_steps"] <= budget
    assert b.meter.count > budget - 2 * int(cfg.get("n_envs") or resolve_config(task, cfg)["traj_per_batch"])


def test_budget_cut_bootstraps_like_a_truncation():
    """A thesis-style batch cut by the budget after 2 of 3 steps: G1 = 1 + .5 V(s2), G0 = 1 + .5 G1 (V == 7)."""
    task = TinyTask(terminate=True, kind="thesis")
    b = Budget(env_steps=2).bind(lambda s: task.make_env(s))
    ppo = PPO(task, b, 0, {"traj_per_batch": 1, "gamma": 0.5, "normalize_advantages": False}, RunLog(b))
    with torch.no_grad():
        for m in ppo.value:
            if isinstance(m, torch.nn.Linear):
                m.weight.zero_(); m.bias.zero_()
        ppo.value[-1].bias.fill_(7.0)
    batch = ppo.collect()
    assert ppo.collect() is None and b.meter.count == 2   # nothing fits any more
    ppo.close()
    assert batch.n == 2 and batch.ends.tolist() == [False, True] and batch.episode_returns == []
    np.testing.assert_allclose(batch.targets, [1 + 0.5 * 4.5, 4.5])


@pytest.mark.parametrize("policy", ["ffnn", "rnn"])
def test_zero_lr_gives_ratio_one(policy):
    """With frozen weights the recomputed log-probs equal the behaviour policy's: KL 0, nothing clipped."""
    task = get_task("thesis/double_pendulum")
    _, log, _ = _run(task, 1500, {**FAST, "policy": policy, "lr": 0.0, "bptt_len": 8})
    # (batched matmuls of different sizes may differ in the last float32 bit)
    assert all(abs(r["approx_kl"]) < 1e-9 and r["clip_fraction"] == 0.0 for r in log.scalar_rows)


def test_rnn_learns_weights_change():
    task = get_task("thesis/double_pendulum")
    b = Budget(env_steps=1500).bind(lambda s: task.make_env(s))
    log = RunLog(b, evaluator=lambda pol: evaluate_policy(lambda s: task.make_env(s), pol, [EVAL_SEED_BASE]))
    ppo = PPO(task, b, 0, {**FAST, "policy": "rnn", "lr": 1e-3}, log)
    before = ppo.mean_flat()
    ppo.learn(); ppo.close()
    after = ppo.mean_flat()
    blocks = ppo.spec.unflatten(after - before)
    assert np.abs(blocks["rnn.Wh"]).max() > 0   # BPTT reaches the recurrent weights


@pytest.mark.parametrize("mode", ["decay", "network"])
def test_init_from_flat_and_burn_in_keeps_policy(mode):
    task = get_task("thesis/double_pendulum")
    b = Budget(env_steps=100_000).bind(lambda s: task.make_env(s))
    log = RunLog(b, evaluator=lambda pol: evaluate_policy(lambda s: task.make_env(s), pol, [EVAL_SEED_BASE]))
    ppo = PPO(task, b, 0, {**FAST, "sigma_mode": mode}, log)
    flat = ppo.spec.xavier(np.random.default_rng(7))
    ppo.init_mean_from_flat(flat)
    np.testing.assert_allclose(ppo.mean_flat(), flat, rtol=1e-6, atol=1e-7)   # float32 storage
    obs = np.linspace(-0.1, 0.1, 6)
    np.testing.assert_allclose(ppo.deterministic_policy().act(obs, None)[0],
                               NetworkPolicy(ppo.spec, flat).act(obs, None)[0], atol=1e-5)
    pol_before = [p.detach().clone() for p in ppo.policy.parameters()]
    val_before = [p.detach().clone() for p in ppo.value.parameters()]
    ppo.burn_in(2, sigma=0.8)
    assert all(torch.equal(a, p) for a, p in zip(pol_before, ppo.policy.parameters()))
    assert any(not torch.equal(a, p) for a, p in zip(val_before, ppo.value.parameters()))
    assert [r["sigma"] for r in log.scalar_rows] == [0.8, 0.8]
    start = b.meter.count
    ppo.learn(until=start + 500)
    ppo.close()
    assert b.meter.count >= start + 500
    assert np.abs(ppo.mean_flat() - flat).max() > 1e-6   # PPO then moved the policy


def test_config_errors_name_the_field():
    task = get_task("thesis/double_pendulum")
    with pytest.raises(KeyError, match="lrr"):
        resolve_config(task, {"lrr": 1})
    with pytest.raises(ValueError, match="sigma_mode"):
        resolve_config(task, {"sigma_mode": "fixed"})
    with pytest.raises(ValueError, match="layers"):
        resolve_config(task, {"layers": [5, 8, 1]})


def test_defaults_follow_appendix_b():
    dp = resolve_config(get_task("thesis/double_pendulum"), {})
    assert (dp["lr"], dp["traj_per_batch"], dp["layers"], dp["minibatch"], dp["clip"], dp["gamma"]) == \
        (1e-4, 16, [6, 32, 16, 1], 64, 0.2, 0.995)
    wk = resolve_config(get_task("thesis/walker2d"), {})
    assert (wk["lr"], wk["traj_per_batch"], wk["layers"]) == (5e-5, 32, [21, 64, 32, 32, 6])
    ref = resolve_config(get_task("gym/Walker2d-v5"), {})
    assert (ref["lr"], ref["layers"]) == (3e-4, [17, 64, 64, 6])


class _Reached(Exception):
    """Raised from the run log when an evaluation reaches the target, to end a learning check early."""


@pytest.mark.slow
def test_ppo_balances_double_pendulum():
    """Thesis task 5.1 with appendix B's own PPO settings (lr 1e-4, 16 trajectories per batch, minibatch
    64, 1 epoch, sigma 0.5 -> 0.2 over PPO_max_iterations 5000, seed 0): >= 95% of max_return within 40M
    env steps. The check ends at the first evaluation (every 250k steps, 3 episodes) that reaches it.

    Measured (seed 0, CPU, deterministic; evaluation return at env steps): 267 at 0, 303 at 0.75M, 259
    at 1.0M, 626 at 6.0M, 982 at 7.5M, 1578 at 8.25M, 7049 (>= 6840 = 95% of 7200) at 9.03M, iteration
    1453 of 5000. Wall time: 1661 s with one single Gym env per trajectory (``rollout_envs="gym"``, same
    numbers) under load from other sessions; 695 s on the vector env (ppo VERSION 2 as committed; the same curve), also under load;
    146 s with the hand-written gradients (the same curve, 7049 at 9,029,796 steps; idle machine, 2026-12-16).
    """
    task = get_task("thesis/double_pendulum")
    target = 0.95 * task.max_return
    t0 = time.time()
    b = Budget(env_steps=40_000_000, eval_every=250_000, eval_episodes=3).bind(lambda s: task.make_env(s))

    def stop_at_target(row):
        if row["return_mean"] >= target:
            raise _Reached

    log = RunLog(b, evaluator=lambda pol: evaluate_policy(lambda s: task.make_env(s), pol,
                                                          [EVAL_SEED_BASE + i for i in range(3)]),
                 on_record=stop_at_target)
    ppo = PPO(task, b, 0, {}, log)
    assert (ppo.cfg["lr"], ppo.cfg["traj_per_batch"], ppo.cfg["max_iterations"]) == (1e-4, 16, 5000)
    try:
        ppo.learn()
    except _Reached:
        pass
    finally:
        ppo.close()
    best = max(log.curve, key=lambda r: r["return_mean"])
    print(f"double pendulum: {best['return_mean']:.0f} at {best['env_steps']} steps, iteration "
          f"{ppo.iteration}, {time.time() - t0:.0f} s")
    assert best["return_mean"] >= target and b.meter.count <= b.env_steps


def test_ppo_learns_on_the_double_pendulum_quickly():
    """A short learning check for the fast suite: appendix B's pendulum PPO (16 trajectories per batch,
    minibatch 64, 1 epoch, sigma decay) but lr 3e-3, seed 0, 250k env steps on the vector env.

    Measured (this seed, CPU; deterministic): evaluation return 267 at 0 steps -> 523 at 250k (3
    episodes; 2.0x), mean training return of the first / last 5 batches 199 -> 392 (2.0x); 40-52 s
    under load on the 2 cores. A learner that differed only in float rounding gave 267 -> 837 and
    201 -> 516, so the thresholds, 1.5x each, leave room for rounding-level changes.
    """
    task = get_task("thesis/double_pendulum")
    b = Budget(env_steps=250_000, eval_every=250_000, eval_episodes=3).bind(lambda s: task.make_env(s))
    log = RunLog(b, evaluator=lambda pol: evaluate_policy(lambda s: task.make_env(s), pol,
                                                          [EVAL_SEED_BASE + i for i in range(3)]))
    ppo = PPO(task, b, 0, {"lr": 3e-3}, log)
    try:
        pol = ppo.learn()
    finally:
        ppo.close()
    start, final = log.curve[0]["return_mean"], log.evaluate(pol)["return_mean"]
    train = [r["train_return_mean"] for r in log.scalar_rows if "train_return_mean" in r]   # (a cut batch has none)
    print(f"pendulum 250k: eval {start:.0f} -> {final:.0f}, train {np.mean(train[:5]):.0f} -> {np.mean(train[-5:]):.0f}")
    assert b.meter.count <= 250_000
    assert final >= 1.5 * start, (start, final)
    assert np.mean(train[-5:]) >= 1.5 * np.mean(train[:5]), (train[:5], train[-5:])


def test_perf_ppo_thesis_json_has_the_rates_ratio_and_shares(capsys):
    """``locobench perf ppo --task thesis/walker2d --json`` on a tiny run: both SB3 vec envs measured, the
    faster one the baseline, the ratio and the rollout/learner shares of this PPO's time."""
    import argparse
    import json

    from bench.perf import perf

    parser = argparse.ArgumentParser()
    perf.add_arguments(parser)
    args = parser.parse_args(["ppo", "--task", "thesis/walker2d", "--steps", "3000", "--sb3-steps", "256", "--json"])
    assert perf.main(args) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for k in ("steps_per_s", "env_steps_per_s", "sb3_dummy_steps_per_s", "sb3_subproc_steps_per_s", "sb3_steps_per_s",
              "ratio", "rollout_share", "learner_share", "batch_steps_mean", "sb3_n_steps"):
        assert out[k] > 0, k
    assert (out["traj_per_batch"], out["minibatch"], out["epochs"], out["layers"]) == (32, 64, 1, [21, 64, 32, 32, 6])
    assert out["sb3_steps_per_s"] == max(out["sb3_dummy_steps_per_s"], out["sb3_subproc_steps_per_s"])
    assert out["ratio"] == pytest.approx(out["steps_per_s"] / out["sb3_steps_per_s"], rel=1e-2)
    assert out["env_steps"] <= 3000 and out["rollout_share"] + out["learner_share"] <= 1.0


def _random_batch(task, n, sigma, seed=0):
    from algorithms.ppo import Batch
    rng = np.random.default_rng(seed)
    ends = np.zeros(n, dtype=bool)
    ends[99::100] = ends[-1] = True
    return Batch(rng.standard_normal((n, task.obs_dim)), rng.uniform(-1.2, 1.2, (n, task.act_dim)), None,
                 rng.standard_normal(n), rng.standard_normal(n), ends, [], [], sigma)


@pytest.mark.parametrize("cfg", [{}, {"epochs": 2, "ent_coef": 0.01}, {"max_grad_norm": 0.5},
                                 {"value_lr": 1e-3, "lr": 3e-3}, {"dtype": "float64", "clip": 0.05}])
def test_hand_written_gradients_equal_autograd_bit_for_bit(cfg):
    """The learner's hand-written backward (the default) gives autograd's numbers exactly: every logged
    stat and every parameter after value-only (burn-in) and full updates, a short last minibatch included,
    with the clip active on a large share of the samples."""
    task = get_task("thesis/walker2d")
    b = Budget(env_steps=10**9).bind(lambda s: task.make_env(s))
    ref = PPO(task, b, 3, {"minibatch": 64, "lr": 3e-3, **cfg}, RunLog(b), backward="autograd")
    new = PPO(task, b, 3, {"minibatch": 64, "lr": 3e-3, **cfg}, RunLog(b))
    clipped = []
    for k, policy in enumerate((False, True, True, False, True)):
        batch = _random_batch(task, 64 * 6 + 37, 0.4, seed=k)
        s_ref, s_new = ref.update(batch, policy=policy), new.update(batch, policy=policy)
        assert s_ref == s_new
        clipped.append(s_new.get("clip_fraction", 0.0))
        assert torch.equal(ref._pol_flat, new._pol_flat) and torch.equal(ref._val_flat, new._val_flat)
    assert max(clipped) > 0.05   # the clipped branch of the surrogate is exercised
    np.testing.assert_array_equal(ref.mean_flat(), new.mean_flat())


@pytest.mark.parametrize("mode", ["param", "network"])
def test_other_sigma_modes_with_a_fixed_batch_sigma_equal_autograd(mode):
    """Burn-in batches (value only) take the hand-written path in every sigma mode; a policy step with a
    fixed batch sigma in 'param' / 'network' mode stays on autograd. Both equal the autograd reference."""
    task = get_task("thesis/walker2d")
    b = Budget(env_steps=10**9).bind(lambda s: task.make_env(s))
    ref = PPO(task, b, 5, {"minibatch": 64, "lr": 3e-3, "sigma_mode": mode}, RunLog(b), backward="autograd")
    new = PPO(task, b, 5, {"minibatch": 64, "lr": 3e-3, "sigma_mode": mode}, RunLog(b))
    for k, (policy, sigma) in enumerate(((True, None), (False, 0.6), (True, 0.6), (False, 0.3), (True, None))):
        batch = _random_batch(task, 64 * 3 + 5, sigma, seed=k)
        assert ref.update(batch, policy=policy) == new.update(batch, policy=policy)
        assert torch.equal(ref._pol_flat, new._pol_flat) and torch.equal(ref._val_flat, new._val_flat)


def test_hand_written_gradients_train_the_same_run():
    """Whole runs (rollouts, updates, evaluations) are identical with every backward (auto: the manual path
    after its self-check passed)."""
    task = get_task("thesis/double_pendulum")
    out = []
    for backward in ("autograd", "manual", "auto"):
        b = Budget(env_steps=6000, eval_every=3000, eval_episodes=1).bind(lambda s: task.make_env(s))
        log = RunLog(b, evaluator=lambda pol: evaluate_policy(lambda s: task.make_env(s), pol, [EVAL_SEED_BASE]))
        ppo = PPO(task, b, 1, {**FAST, "lr": 1e-3}, log, backward=backward)
        pol = ppo.learn()
        ppo.close()
        out.append((pol.flat, [{k: v for k, v in r.items() if k != "wall_s"} for r in log.scalar_rows]))
    for other in out[1:]:
        np.testing.assert_array_equal(out[0][0], other[0])
        assert out[0][1] == other[1] and len(out[0][1]) > 3


def test_learner_helpers_round_as_torch():
    """1/B and 2/B as Python floats round to float32 as float32 division does; row means equal slice means."""
    from algorithms.ppo_learner import _mean_grads, _row_means
    for n in range(1, 4097):
        two, minus_one = _mean_grads(n)
        assert np.float32(two) == np.float32(2.0) / np.float32(n)
        assert np.float32(minus_one) == np.float32(-1.0) / np.float32(n)
    x = torch.randn(64 * 5 + 13, generator=torch.Generator().manual_seed(0))
    assert torch.equal(torch.stack(_row_means(torch, x, 64)),
                       torch.stack([x[s:s + 64].mean() for s in range(0, len(x), 64)]))
    assert len(_row_means(torch, x[:40], 64)) == 1


def test_backward_argument_is_checked():
    task = get_task("thesis/double_pendulum")
    b = Budget(env_steps=1000).bind(lambda s: task.make_env(s))
    with pytest.raises(ValueError, match="'backward'.*allowed values"):
        PPO(task, b, 0, FAST, RunLog(b), backward="numpy")
