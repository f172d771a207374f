"""The batched thesis vector env: bit-identical to the single Gym envs (every body, every autoreset mode,
terminations and truncations), the same for 1 and 2 workers, metered, no shared state, and an SB3 adapter
with SB3's step/reset semantics."""
import dataclasses

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import tasks.vector as tv
from algorithms.base import Budget, StepMeter
from tasks.registry import get_task
from tasks.vector import ThesisVectorEnv, make_vector_env, to_sb3

BODIES = ["thesis/double_pendulum", "thesis/walker2d", "thesis/quadruped", "thesis/humanoid"]
#: short horizons and run lengths so that both terminations (random actions fell it) and time-limit
#: truncations come within the test (measured episode lengths under these actions: pendulum 107-175,
#: walker 20-78, humanoid 95-170 steps; the quadruped never flips, so it runs with a flip threshold
#: near upright, a constructor argument, and terminates on small tilts)
HORIZON = {"thesis/double_pendulum": 115, "thesis/walker2d": 50, "thesis/quadruped": 45, "thesis/humanoid": 130}
STEPS = {"thesis/double_pendulum": 300, "thesis/walker2d": 160, "thesis/quadruped": 160, "thesis/humanoid": 300}
BODY_KWARGS = {"thesis/quadruped": {"flip_threshold": 0.95}}


def _vector(name: str, n: int, seed: int, **kw) -> ThesisVectorEnv:
    """The vector env of a body (with the test's body arguments) truncated at the test's horizon."""
    task = get_task(name)
    if name in BODY_KWARGS:
        body = type(task.body())(**BODY_KWARGS[name])
        return make_vector_env(body, n, seed, horizon=HORIZON[name], **kw)
    return make_vector_env(dataclasses.replace(task, horizon=HORIZON[name]), n, seed, **kw)


def _single(name: str):
    return get_task(name).make_env(max_episode_steps=HORIZON[name], **BODY_KWARGS.get(name, {}))


def _short(name: str):
    return dataclasses.replace(get_task(name), horizon=HORIZON[name])


def _singles(name: str, n: int, mode: AutoresetMode) -> SyncVectorEnv:
    """Gymnasium's own vector env over the single Gym envs, truncated at the same horizon."""
    return SyncVectorEnv([lambda: _single(name) for _ in range(n)], autoreset_mode=mode)


def _assert_infos_equal(a: dict, b: dict, where: str) -> None:
    assert sorted(a) == sorted(b), (where, sorted(a), sorted(b))
    for k in a:
        x, y = a[k], b[k]
        if isinstance(x, dict):
            _assert_infos_equal(x, y, f"{where}/{k}")
        elif x.dtype == object:
            assert len(x) == len(y) and all((u is None and v is None) or np.array_equal(u, v) for u, v in zip(x, y)), \
                (where, k)
        else:
            assert x.dtype == y.dtype and np.array_equal(x, y), (where, k, x, y)


def _actions(rng: np.random.Generator, n: int, act_dim: int, t: int) -> np.ndarray:
    """Random actions, partly outside [-1, 1] (clipped by both), float32 every third step."""
    a = rng.uniform(-1.6, 1.6, size=(n, act_dim))
    return a.astype(np.float32) if t % 3 == 0 else a


def _compare(name: str, mode: AutoresetMode, workers: int, n: int = 4, steps: int | None = None, seed: int = 11):
    """Step the vector env and SyncVectorEnv side by side; return the numbers of terminations and truncations."""
    meter = StepMeter()
    steps = STEPS[name] if steps is None else steps
    ours = _vector(name, n, seed, workers=workers, meter=meter, autoreset_mode=mode)
    ref = _singles(name, n, mode)
    assert ours.metadata["autoreset_mode"] is mode
    rng = np.random.default_rng(3)
    physics = 0
    try:
        o1, i1 = ours.reset()  # the first reset uses the construction seed: env i <- seed + i
        o2, i2 = ref.reset(seed=seed)
        assert o1.dtype == np.float64 and np.array_equal(o1, o2) and i1 == i2 == {}
        n_term = n_trunc = 0
        pending = np.zeros(n, dtype=bool)  # NEXT_STEP: envs the next step resets
        for t in range(steps):
            a = _actions(rng, n, ours.single_action_space.shape[0], t)
            r1, r2 = ours.step(a), ref.step(a)
            where = f"{name} {mode.value} workers={workers} step {t}"
            for x, y, what in zip(r1[:4], r2[:4], ("obs", "reward", "terminated", "truncated")):
                assert x.dtype == y.dtype and np.array_equal(x, y), (where, what)
            _assert_infos_equal(r1[4], r2[4], where)
            physics += n - int(pending.sum()) if mode is not AutoresetMode.SAME_STEP else n
            term, trunc = r1[2], r1[3]
            n_term, n_trunc = n_term + int(term.sum()), n_trunc + int(trunc.sum())
            done = term | trunc
            if mode is AutoresetMode.NEXT_STEP:
                pending = done
            if mode is AutoresetMode.DISABLED and done.any():
                o1, _ = ours.reset(options={"reset_mask": done.copy()})
                o2, _ = ref.reset(options={"reset_mask": done.copy()})
                assert np.array_equal(o1, o2), where
        assert meter.count == physics
        return n_term, n_trunc
    finally:
        ours.close()
        ref.close()


@pytest.mark.parametrize("workers", [1, 2])
@pytest.mark.parametrize("name", BODIES)
def test_same_step_trajectories_equal_the_single_gym_envs(name, workers):
    n_term, n_trunc = _compare(name, AutoresetMode.SAME_STEP, workers)
    assert n_term > 0 and n_trunc > 0  # both were reached and compared


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.DISABLED])
@pytest.mark.parametrize("name", ["thesis/double_pendulum", "thesis/walker2d"])
def test_next_step_and_disabled_modes_equal_gymnasiums(name, mode):
    n_term, n_trunc = _compare(name, mode, workers=2)
    assert n_term > 0 and n_trunc > 0


def test_motor_noise_blocks_rewind_exactly_at_resets(monkeypatch):
    """Pre-drawn motor noise gives the single env's draws whatever the block size (resets mid-block)."""
    monkeypatch.setattr(tv, "NOISE_BLOCK", 7)
    _compare("thesis/double_pendulum", AutoresetMode.SAME_STEP, workers=2, steps=100)
    _compare("thesis/double_pendulum", AutoresetMode.NEXT_STEP, workers=1, steps=60)


def test_episode_starts_made_ahead_give_the_same_numbers_for_any_count(monkeypatch):
    """Plain-clip bodies make several episode starts at once; any count gives the single env's resets."""
    for count in (1, 3):
        monkeypatch.setattr(tv, "PREFETCH", count)
        _compare("thesis/walker2d", AutoresetMode.SAME_STEP, workers=2, steps=200)
        _compare("thesis/walker2d", AutoresetMode.DISABLED, workers=1, steps=120)


def _rollout(env: ThesisVectorEnv, steps: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = [env.reset()[0]]
    for _ in range(steps):
        obs, r, te, tr, info = env.step(rng.uniform(-1, 1, size=(env.num_envs, env.single_action_space.shape[0])))
        out += [obs, r, te, tr]
    return out


def test_one_and_three_workers_and_uneven_shares_give_identical_results():
    task = _short("thesis/walker2d")
    runs = []
    for workers in (1, 3):
        with make_vector_env(task, 5, 2, workers=workers) as env:
            assert env.workers == workers
            runs.append(_rollout(env, 150))
    assert all(np.array_equal(x, y) for x, y in zip(*runs))


def test_two_instances_stepped_interleaved_equal_each_alone():
    task = _short("thesis/double_pendulum")
    alone = []
    for seed in (1, 2):
        with make_vector_env(task, 3, seed, workers=2) as env:
            alone.append(_rollout(env, 80, seed))
    a, b = make_vector_env(task, 3, 1, workers=2), make_vector_env(task, 3, 2, workers=2)
    try:
        ra, rb = np.random.default_rng(1), np.random.default_rng(2)
        got = [[a.reset()[0]], [b.reset()[0]]]
        for _ in range(80):
            for env, rng, g in ((a, ra, got[0]), (b, rb, got[1])):
                g += list(env.step(rng.uniform(-1, 1, size=(3, 1)))[:4])
    finally:
        a.close()
        b.close()
    for g, ref in zip(got, alone):
        assert all(np.array_equal(x, y) for x, y in zip(g, ref))


def test_reset_seeds_and_streams():
    task = get_task("thesis/walker2d")
    with make_vector_env(task, 3, 5, workers=1) as env:
        first = env.reset()[0]
        again = env.reset()[0]          # no seed: every env's stream continues
        reseeded = env.reset(seed=5)[0]  # env i <- 5 + i, as at construction
        listed = env.reset(seed=[7, None, 5])[0]
    single = task.make_env()
    assert np.array_equal(first[0], single.reset(seed=5)[0]) and np.array_equal(again[0], single.reset()[0])
    assert np.array_equal(reseeded, first) and not np.array_equal(again, first)
    assert np.array_equal(listed[0], single.reset(seed=7)[0]) and np.array_equal(listed[2], first[0])  # literal seeds


def test_disabled_mode_leaves_ended_envs_idle_until_reset():
    task = _short("thesis/walker2d")
    meter = StepMeter()
    env = make_vector_env(task, 3, 0, workers=2, meter=meter, autoreset_mode="disabled")
    single = task.make_env(max_episode_steps=HORIZON["thesis/walker2d"])
    try:
        env.reset()
        single.reset(seed=0)
        a = np.zeros((3, 6))
        for t in range(HORIZON["thesis/walker2d"]):
            obs, r, te, tr, _ = env.step(a)
            o1, r1, te1, tr1, _ = single.step(a[0])
            assert np.array_equal(obs[0], o1) and r[0] == r1
            if te1 or tr1:
                break
        assert te[0] or tr[0]
        final, steps, idle = obs.copy(), meter.count, env.ended
        assert idle[0]
        obs, r, te, tr, info = env.step(a)  # env 0 is not stepped
        assert np.array_equal(obs[0], final[0]) and r[0] == 0.0 and not te[0] and not tr[0]
        assert not info or not info["_reward_forward"][0]
        assert meter.count == steps + 3 - int(idle.sum())  # only the live envs are metered
        obs, _ = env.reset(options={"reset_mask": np.array([True, False, False])})
        assert np.array_equal(obs[0], single.reset()[0]) and not env.ended[0]
        o, r, *_ = env.step(a)
        o1, r1, *_ = single.step(a[0])
        assert np.array_equal(o[0], o1) and r[0] == r1
    finally:
        env.close()


def test_budget_make_vec_env_gives_the_metered_vector_env_for_thesis_tasks():
    task = get_task("thesis/double_pendulum")
    b = Budget(env_steps=1000).bind(lambda s: task.make_env(s))
    venv = b.make_vec_env(3, 4, subprocess=False)
    assert isinstance(venv, ThesisVectorEnv) and venv.workers == 1 and venv.num_envs == 3
    obs, _ = venv.reset()
    assert np.array_equal(obs[1], task.make_env().reset(seed=5)[0])  # env i <- seed + i
    for _ in range(4):
        venv.step(np.zeros((3, 1)))
    assert b.used == 12
    venv.close()
    old = b.make_vec_env(2, 4, subprocess=False, batched=False)  # today's SB3 DummyVecEnv
    assert type(old).__name__ == "VecMeter" and to_sb3(old) is old
    old.close()
    gym_b = Budget(env_steps=10).bind(lambda s: gymnasium.make("Pendulum-v1"))
    assert type(gym_b.make_vec_env(2, 0, subprocess=False)).__name__ == "VecMeter"
    with pytest.raises(ValueError, match="batched=True needs a thesis task"):
        gym_b.make_vec_env(2, 0, batched=True)
    # gymnasium's TimeLimit truncates at its step count whatever `terminated` says, as BodyEnv does at its
    # horizon: the batched env takes the smaller horizon (every parity test compares against such singles)
    wrapped = Budget(env_steps=100).bind(lambda s: task.make_env(s, max_episode_steps=5))
    venv = wrapped.make_vec_env(2, 0, subprocess=False)
    assert isinstance(venv, ThesisVectorEnv)
    venv.reset()
    flags = [venv.step(np.zeros((2, 1)))[3].tolist() for _ in range(5)]
    assert flags == [[False, False]] * 4 + [[True, True]]
    venv.close()
    other = Budget(env_steps=10).bind(lambda s: gymnasium.wrappers.ClipReward(task.make_env(s), -1.0, 1.0))
    assert type(other.make_vec_env(2, 0, subprocess=False)).__name__ == "VecMeter"   # not behaviour-neutral


def test_sb3_adapter_matches_dummy_vec_env():
    from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

    name, n = "thesis/walker2d", 3
    task = _short(name)
    sb3 = to_sb3(make_vector_env(task, n, 0, workers=2))
    assert isinstance(sb3, VecEnv) and isinstance(sb3, tv.SB3VecEnv)
    ref = DummyVecEnv([lambda: get_task(name).make_env(max_episode_steps=HORIZON[name]) for _ in range(n)])
    for v in (sb3, ref):
        v.seed(21)
    assert np.array_equal(sb3.reset(), ref.reset())
    rng = np.random.default_rng(0)
    dones_seen = 0
    for t in range(150):
        a = rng.uniform(-1, 1, size=(n, 6)).astype(np.float32)
        o1, r1, d1, i1 = sb3.step(a)
        o2, r2, d2, i2 = ref.step(a)
        assert np.array_equal(o1, o2) and np.array_equal(d1, d2), t
        assert r1.dtype == np.float64 and np.array_equal(r1.astype(np.float32), r2)  # DummyVecEnv keeps float32
        for x, y in zip(i1, i2):
            assert sorted(x) == sorted(y) and all(np.array_equal(x[k], y[k]) for k in x), t
        dones_seen += int(d1.sum())
    assert dones_seen > 0
    sb3.close()
    ref.close()
    with pytest.raises(ValueError, match="SAME_STEP"):
        to_sb3(make_vector_env(task, 1, 0, workers=1, autoreset_mode=AutoresetMode.NEXT_STEP))


def test_sb3_ppo_trains_on_the_adapter():
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    meter = StepMeter()
    venv = to_sb3(make_vector_env(_short("thesis/double_pendulum"), 4, 0, workers=2, meter=meter))
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu", verbose=0)
    model.learn(total_timesteps=512)
    assert model.num_timesteps == 512 and meter.count == 512
    venv.close()


def test_bad_arguments_name_the_field():
    task = get_task("thesis/walker2d")
    with pytest.raises(ValueError, match="'n'=0"):
        make_vector_env(task, 0, 0)
    with pytest.raises(ValueError, match="'workers'=0"):
        make_vector_env(task, 2, 0, workers=0)
    with pytest.raises(ValueError, match=r"'autoreset_mode'='sometimes'.*allowed values"):
        make_vector_env(task, 2, 0, autoreset_mode="sometimes")
    with pytest.raises(ValueError, match="has no Body"):
        make_vector_env("gym/Pendulum-v1", 2, 0)
    with make_vector_env(task, 2, 0, workers=1) as env:
        with pytest.raises(RuntimeError, match="before reset"):
            env.step(np.zeros((2, 6)))
        env.reset()
        with pytest.raises(ValueError, match=r"expected \(2, 6\)"):
            env.step(np.zeros((3, 6)))
        with pytest.raises(ValueError, match="reset_mask"):
            env.reset(options={"reset_mask": [True, False]})
    assert env.closed


def test_perf_vec_reports_both_rates_and_the_ratio():
    import argparse
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    from bench.perf import perf
    parser = argparse.ArgumentParser()
    perf.add_arguments(parser)
    out = perf.run_vec_perf(parser.parse_args(["vec", "--task", "thesis/double_pendulum", "--envs", "6",
                                               "--seconds", "0.4", "--rounds", "2", "--workers", "2", "--breakdown",
                                               "--json"]))
    assert out["task"] == "thesis/double_pendulum" and out["envs"] == 6 and out["workers"] == 2
    assert out["env_steps"] > 0 and out["env_steps"] % 6 == 0 and out["steps_per_s"] > 0
    assert out["limit_steps_per_s"] > 0 and len(out["ratio_per_round"]) == out["rounds"] == 2
    # (the ratio is rounded to 3 decimals: abs 1e-3 covers a small ratio on a loaded machine)
    assert out["ratio"] == pytest.approx(out["steps_per_s"] / out["limit_steps_per_s"], rel=1e-2, abs=1e-3)
    assert out["steps_per_cpu_s"] > 0 and out["cpu_ratio"] > 0 and out["info_terms"] is True
    # --breakdown: the parts of a step in one process (medians of 2 rounds) and the no-waiting ceiling
    b = out["us_per_step_one_process"]
    parts = ("mujoco_step", "body_functions", "resets", "share_rest", "api")
    assert set(b) == {*parts, "total", "limit", "bound_ratio", "bound_ratio_per_round"}
    assert all(b[k] > 0 for k in (*parts, "limit")) and len(b["bound_ratio_per_round"]) == 2
    # (medians of 2 rounds are means: the parts sum to the total, up to rounding to 0.01 us)
    assert sum(b[k] for k in parts) == pytest.approx(b["total"], abs=0.06)
    assert b["bound_ratio"] == pytest.approx(float(np.median(b["bound_ratio_per_round"])), abs=2e-3)
    assert b["mujoco_step"] < b["total"] and 0 < b["bound_ratio"] < 2
    nb = out["without_barrier"]
    assert nb["envs_per_process"] == 3 and len(nb["ratio_per_round"]) == 2 and nb["steps_per_s"] > 0
    assert nb["ratio"] == pytest.approx(nb["steps_per_s"] / nb["limit_steps_per_s"], rel=1e-2, abs=1e-3)
    # the CLI prints the same keys as JSON
    proc = subprocess.run([sys.executable, "-m", "bench.cli", "perf", "vec", "--task", "thesis/walker2d", "--envs", "3",
                           "--seconds", "0.2", "--rounds", "1", "--workers", "1", "--no-info-terms", "--json"],
                          capture_output=True, text=True, timeout=120, cwd=Path(__file__).resolve().parents[1],
                          env=dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1])))
    assert proc.returncode == 0, proc.stderr
    cli = json.loads(proc.stdout)
    assert set(cli) == set(out) - {"us_per_step_one_process", "without_barrier"} and cli["info_terms"] is False and cli["workers"] == 1
    with pytest.raises(SystemExit, match="has no Body"):
        perf.run_vec_perf(parser.parse_args(["vec", "--task", "gym/Pendulum-v1", "--json"]))


def test_a_worker_error_is_raised_in_the_caller():
    from tasks.walker2d import Walker2d

    class Faulty(Walker2d):
        def reward_terms(self, sensordata, action):
            if len(sensordata) == 2:  # only the worker's share (rows 1-2 of 3) has two rows
                raise ArithmeticError("boom in the worker")
            return super().reward_terms(sensordata, action)

    env = make_vector_env(Faulty(), 3, 0, workers=2)
    procs = list(env._procs)
    assert len(procs) == 1 and procs[0].is_alive()
    try:
        env.reset()
        with pytest.raises(RuntimeError, match="vector env worker failed(.|\\n)*boom in the worker"):
            env.step(np.zeros((3, 6)))
    finally:
        env.close()
    assert not procs[0].is_alive() and env.closed  # close() stopped the worker


def test_sb3_ppo_numbers_on_the_adapter_are_those_of_sb3s_subproc_vec_env():
    """SB3 code trained on the batched env through to_sb3 = on SB3's own SubprocVecEnv: the sb3_ppo
    baseline's curve, scalars and weights, value for value. (DummyVecEnv, used for one env or
    subprocess_envs=False, rounds rewards to float32; the batched env gives float64 as SubprocVecEnv.)"""
    from algorithms.base import EVAL_SEED_BASE, RunLog, evaluate_policy
    from algorithms.registry import get_method

    task = get_task("thesis/walker2d")

    def run(batched):
        b = Budget(env_steps=1024, eval_every=512, eval_episodes=1).bind(lambda s: task.make_env(s))
        if batched:
            b.make_vec_env = lambda n, s, subprocess=None, batched=None: to_sb3(make_vector_env(task, n, s, meter=b.meter))
        log = RunLog(b, evaluator=lambda pol: evaluate_policy(lambda s: task.make_env(s), pol, [EVAL_SEED_BASE]))
        cfg = {"n_envs": 2, "subprocess_envs": True, "n_steps": 128, "batch_size": 64, "n_epochs": 1}
        pol = get_method("sb3_ppo").train(task, b, 3, cfg, log)
        strip = [{k: v for k, v in r.items() if k != "wall_s"} for r in log.curve + log.scalar_rows]
        return strip, {k: v for k, v in pol.to_arrays().items()}

    (rows1, w1), (rows2, w2) = run(True), run(False)
    assert rows1 == rows2 and rows1
    assert w1.keys() == w2.keys() and all(np.array_equal(w1[k], w2[k]) for k in w1)


def test_share_bounds_give_the_caller_fewer_envs_and_every_share_one():
    from tasks.vector import share_bounds
    assert share_bounds(64, 2) == [0, 29, 64]       # round(64 * 0.85 / 1.85) = 29 in the calling process
    assert share_bounds(64, 3) == [0, 19, 41, 64]   # round(64 * 0.85 / 2.85) = 19, then 45 split evenly
    assert share_bounds(3, 2) == [0, 1, 3] and share_bounds(3, 3) == [0, 1, 2, 3] and share_bounds(7, 1) == [0, 7]
    for n in range(2, 40):
        for w in range(2, min(n, 5) + 1):
            b = share_bounds(n, w)
            assert b[0] == 0 and b[-1] == n and all(hi > lo for lo, hi in zip(b, b[1:]))


def test_a_killed_worker_is_reported_not_waited_for():
    import os
    import signal
    import time as _time

    env = make_vector_env(get_task("thesis/walker2d"), 4, 0, workers=2)
    try:
        env.reset()
        os.kill(env._procs[0].pid, signal.SIGKILL)
        env._procs[0].join(timeout=5)
        t0 = _time.perf_counter()
        with pytest.raises(RuntimeError, match="worker process died"):
            env.step(np.zeros((4, 6)))
        assert _time.perf_counter() - t0 < 5.0  # the blocked wait checks the worker every 0.5 s
    finally:
        env.close()


def test_default_workers_share_the_cores_among_the_runs(monkeypatch):
    """The runner's --jobs (LOCOBENCH_JOBS) divides the cores among the runs; at least one worker each."""
    from tasks import vector

    monkeypatch.setattr(vector, "available_cores", lambda: 8)
    monkeypatch.delenv("LOCOBENCH_JOBS", raising=False)
    assert vector.default_workers() == 8
    for jobs, want in (("1", 8), ("2", 4), ("3", 2), ("8", 1), ("16", 1), ("0", 8), ("x", 8)):
        monkeypatch.setenv("LOCOBENCH_JOBS", jobs)
        assert vector.default_workers() == want, jobs
