"""The lockstep engine (tasks/lockstep.py) and the parity of the portable IPC path with the fast one:
the vector env (3 workers; SAME_STEP, NEXT_STEP, DISABLED with masked resets; a plain-clip and a
motor-noise body), the population evaluation (2 workers) and PPO's collector on the vector env (2
workers) give the same numbers, bit for bit, on either transport."""
import collections
import dataclasses

import numpy as np
import pytest

from algorithms.base import Budget, RunLog
from algorithms.population_eval import PopulationEvaluator, episode_seed
from tasks import fastpath
from tasks.lockstep import (EpisodeQueue, NoiseBlocks, RewindableNoise, Slots, StepTimer, motor_noise,
                            standard_normal, timed)
from tasks.registry import get_task
from tasks.vector import make_vector_env

needs_fast = pytest.mark.skipif(not fastpath.fast_ipc_available(), reason="no fast transport on this platform")
HORIZON = {"thesis/walker2d": 50, "thesis/double_pendulum": 60}


# --- the engine -------------------------------------------------------------------------------------

@pytest.mark.parametrize("block", [1, 3, 256])
def test_noise_blocks_give_the_draws_of_one_row_per_step_for_any_block(block):
    dim, steps = 2, 10
    want = np.random.default_rng(5).normal(0.0, 0.3, size=(steps, dim))
    noise = RewindableNoise(1, dim, motor_noise(0.3), block)
    rngs = [np.random.default_rng(5)]
    noise.start(0, rngs[0])
    got = np.stack([noise.rows(np.array([0]), rngs)[0] for _ in range(steps)])
    assert np.array_equal(got, want)
    # rewound after 7 rows: the generator is where 7 single draws leave it
    rng = np.random.default_rng(9)
    noise.start(0, rng)
    for _ in range(7):
        noise.rows(np.array([0]), [rng])
    noise.rewind(0, rng)
    ref = np.random.default_rng(9)
    for _ in range(7):
        ref.normal(0.0, 0.3, size=dim)
    assert rng.bit_generator.state == ref.bit_generator.state


def test_standard_normal_blocks_refill_only_the_masked_slots():
    blocks = NoiseBlocks(3, 2, standard_normal, block=4)
    rngs = [np.random.default_rng(i) for i in range(3)]
    blocks.refill(np.array([True, False, True]), rngs)
    assert np.array_equal(blocks.buf[0], np.random.default_rng(0).standard_normal((4, 2)))
    assert not blocks.buf[1].any() and np.array_equal(blocks.buf[2], np.random.default_rng(2).standard_normal((4, 2)))


def test_the_queue_prepares_episodes_in_order_prefetch_at_a_time():
    taken, prepared = iter(range(5)), []

    def prepare(e):
        prepared.append(e)
        return e * 10

    q = EpisodeQueue(lambda: next(taken, None), prepare, prefetch=2)
    assert q.pop() == 0 and prepared == [0, 1]
    assert q.ahead() is True and prepared == [0, 1, 2]   # one more made ahead: 2 ready, the prefetch
    assert q.ahead() is True and prepared == [0, 1, 2]   # full: nothing more
    assert [q.pop(), q.pop(), q.pop(), q.pop(), q.pop()] == [10, 20, 30, 40, None] and q.exhausted


def test_slots_refill_in_order_then_compact_the_live_slots_to_a_prefix():
    """5 episodes in 3 slots: the first ended slots get the waiting ones, then the live slots move down."""
    moved = []
    episodes = iter(range(5))
    queue = EpisodeQueue(lambda: next(episodes, None), lambda e: (e, np.random.default_rng(e), None, f"state{e}"),
                         prefetch=2)
    placed = {}
    sl = Slots(3, queue, NoiseBlocks(3, 1, standard_normal, 2), lambda s, rest: placed.__setitem__(s, rest[0]),
               lambda src, dst: moved.append((src, dst)))
    assert [sl.start(s) for s in range(3)] == [True] * 3 and list(sl.episode) == [0, 1, 2]
    sl.t[:], sl.ret[:] = [4, 5, 6], [1.0, 2.0, 3.0]
    assert sl.refill([1, 0]) == [] and list(sl.episode) == [4, 3, 2] and list(sl.t) == [0, 0, 6]
    assert placed == {0: "state4", 1: "state3", 2: "state2"}
    assert np.array_equal(sl.noise.buf[1], np.random.default_rng(3).standard_normal((2, 1)))
    holes = sl.refill([0])
    assert holes == [0] and sl.compact(holes, 3) == 2 and moved == [(2, 0)]
    assert list(sl.episode[:2]) == [2, 3] and sl.t[0] == 6 and sl.ret[0] == 3.0 and sl.rngs[0] is sl.rngs[2]


def test_the_timer_wraps_only_when_given():
    def f(x):
        return x + 1

    assert timed(None, f, "part") is f
    timer = StepTimer()
    g = timed(timer, f, "part")
    assert g(1) == 2 and g(2) == 3 and set(timer.spent) == {"part"} and timer.spent["part"] > 0


def test_an_untimed_vector_env_calls_the_plain_parts():
    env = make_vector_env(get_task("thesis/walker2d"), 2, 0, workers=1)
    try:
        share = env._share
        assert "step" not in vars(share) and "_resets" not in vars(share)
        if fastpath.fast_ipc_available():
            assert share.clip is fastpath.clip and share.raw_step == fastpath.raw_step(share.bb.sim)
    finally:
        env.close()


# --- portable == fast ---------------------------------------------------------------------------------

def _vector_trace(name, mode, ipc, n=7, workers=3, steps=140, seen=None):
    """Every step's returned arrays (and final observations) of a vector env under random actions,
    DISABLED resetting its ended envs with a reset_mask."""
    task = dataclasses.replace(get_task(name), horizon=HORIZON[name])
    env = make_vector_env(task, n, 4, workers=workers, autoreset_mode=mode, ipc=ipc)
    rng = np.random.default_rng(1)
    out = []
    try:
        out.append(env.reset()[0])
        for t in range(steps):
            obs, rew, term, trunc, info = env.step(rng.uniform(-1.5, 1.5, size=(n, task.act_dim)))
            fin = info.get("final_obs")
            out += [obs, rew, term, trunc, *(f for f in ([] if fin is None else fin) if f is not None)]
            out += [info[k] for k in sorted(info) if k.startswith("reward_")]
            done = term | trunc
            if mode == "disabled" and done.any():
                out.append(env.reset(options={"reset_mask": done.copy()})[0])
        assert ipc is None or env.ipc == ipc
        if seen is not None:
            seen.append((env.ipc, env._pool.start_method, env._block.ref[0] in ("shm", "file")))
    finally:
        env.close()
    return out


@needs_fast
@pytest.mark.parametrize("mode", ["same_step", "next_step", "disabled"])
@pytest.mark.parametrize("name", ["thesis/walker2d", "thesis/double_pendulum"])
def test_the_vector_env_is_bit_identical_on_the_portable_and_the_fast_path(name, mode):
    fast, portable = _vector_trace(name, mode, "fast"), _vector_trace(name, mode, "portable")
    assert len(fast) == len(portable) > 140
    for k, (a, b) in enumerate(zip(fast, portable)):
        assert a.dtype == b.dtype and np.array_equal(a, b), (name, mode, k)


@needs_fast
def test_the_population_evaluation_is_identical_on_the_portable_and_the_fast_path():
    from algorithms import ea
    task = dataclasses.replace(get_task("thesis/double_pendulum"), horizon=150)
    spec = ea.policy_spec(task, ea.resolve_config(task, {}))
    X = spec.xavier(np.random.default_rng(3), 12)
    seeds = np.array([[episode_seed(0, 0, i, e) for e in range(2)] for i in range(12)])
    got = {}
    for ipc in ("fast", "portable"):
        with PopulationEvaluator(task.body(), spec, task.horizon, workers=2, batch=4, ipc=ipc) as ev:
            assert ev._pool.transport == ipc
            got[ipc] = [ev.evaluate(X, seeds, record=(5, 3)), ev.evaluate(X[:5], seeds[:5])]
    with PopulationEvaluator(task.body(), spec, task.horizon, workers=1, batch=4) as ev:
        got["one process"] = [ev.evaluate(X, seeds, record=(5, 3)), ev.evaluate(X[:5], seeds[:5])]
    for ipc in ("portable", "one process"):
        for a, b in zip(got["fast"], got[ipc]):
            assert np.array_equal(a.returns, b.returns) and np.array_equal(a.lengths, b.lengths), ipc
        assert all(np.array_equal(x, y) for x, y in zip(got["fast"][0].observations, got[ipc][0].observations))


@needs_fast
def test_ppo_collects_identical_batches_on_the_portable_and_the_fast_path(monkeypatch):
    from algorithms.ppo import PPO
    task = dataclasses.replace(get_task("thesis/walker2d"), horizon=200)
    batches = collections.defaultdict(list)
    for ipc in ("fast", "portable"):
        monkeypatch.setenv("LOCOBENCH_IPC", ipc)   # the rollout vector env resolves its transport from it
        b = Budget(env_steps=100_000).bind(lambda s: task.make_env(s))
        ppo = PPO(task, b, 0, {"traj_per_batch": 4, "workers": 2}, RunLog(b))
        batches[ipc] = [ppo.collect(), ppo.collect()]
        assert ppo._pool.venv.ipc == ipc and ppo._pool.venv.workers == 2
        ppo.close()
    for x, y in zip(batches["fast"], batches["portable"]):
        for f in ("obs", "actions", "advantages", "targets", "ends"):
            np.testing.assert_array_equal(getattr(x, f), getattr(y, f), err_msg=f)
        assert x.episode_returns == y.episode_returns and x.episode_lengths == y.episode_lengths


def test_the_portable_vector_env_runs_where_there_is_no_fork(monkeypatch):
    """Without ``fork`` (macOS, Windows) the workers are spawned and open the block by name: same numbers."""
    import multiprocessing as mp
    want = _vector_trace("thesis/double_pendulum", "same_step", "portable", n=4, workers=2, steps=60)
    real = mp.get_all_start_methods
    monkeypatch.setattr(mp, "get_all_start_methods", lambda: [m for m in real() if m != "fork"])
    monkeypatch.setattr(mp, "get_start_method", lambda allow_none=False: "spawn")
    monkeypatch.setattr(fastpath, "fast_ipc_available", lambda: False)
    monkeypatch.delenv("LOCOBENCH_IPC", raising=False)
    seen = []
    got = _vector_trace("thesis/double_pendulum", "same_step", None, n=4, workers=2, steps=60, seen=seen)
    assert seen == [("portable", "spawn", True)]   # auto: portable here; the block opened by name
    assert len(got) == len(want) and all(np.array_equal(a, b) for a, b in zip(want, got))
