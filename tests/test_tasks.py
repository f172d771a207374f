"""The four thesis bodies through both suites: specs, parity, determinism, rewards, termination, rendering."""
from __future__ import annotations

import dataclasses
import importlib
import os
import warnings

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium
import mujoco
import numpy as np
import pytest

import tasks
from tasks import suite
from tasks.base import TaskArgumentError


@dataclasses.dataclass(frozen=True)
class Case:
    gym_id: str
    module: str
    cls: str
    domain: str
    task: str
    name: str
    obs_dim: int
    act_dim: int
    rollout_steps: int  # long enough, with random actions and resets, for every obs element to move

    def __str__(self) -> str:
        return self.name


CASES = [
    Case("locobench/DoublePendulum-v0", "tasks.double_pendulum", "DoublePendulum", "double_pendulum", "balance",
         "thesis/double_pendulum", 6, 1, 1000),
    Case("locobench/Walker2d-v0", "tasks.walker2d", "Walker2d", "walker2d", "run", "thesis/walker2d", 21, 6, 1000),
    Case("locobench/Quadruped-v0", "tasks.quadruped", "Quadruped", "quadruped", "obstacles", "thesis/quadruped",
         36, 8, 3000),
    Case("locobench/Humanoid-v0", "tasks.humanoid", "Humanoid", "humanoid", "walk", "thesis/humanoid", 66, 21, 3000),
]


@pytest.fixture(params=CASES, ids=str)
def case(request) -> Case:
    # quadruped / humanoid are written separately: skip only while their module is missing.
    pytest.importorskip(request.param.module)
    return request.param


def _body_cls(case: Case):
    return getattr(importlib.import_module(case.module), case.cls)


def _actions(case: Case, n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, size=(n, case.act_dim)).astype(np.float32)


def _flat(observation) -> np.ndarray:
    return np.concatenate([np.asarray(v).ravel() for v in observation.values()])


# --- registration and specs ----------------------------------------------------------------

def test_gym_ids_registered_lazily():
    for env_id in tasks.GYM_IDS:
        spec = gymnasium.spec(env_id)
        assert spec.entry_point == "tasks.gym_env:BodyEnv"
        assert isinstance(spec.kwargs["body"], str)


def test_check_env(case):
    from gymnasium.utils.env_checker import check_env
    env = gymnasium.make(case.gym_id).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the unbounded-Box notices
        check_env(env, skip_render_check=True)
    assert env.observation_space.shape == (case.obs_dim,) and env.observation_space.dtype == np.float64
    assert env.action_space.shape == (case.act_dim,) and env.action_space.dtype == np.float32
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)


def test_dm_control_specs(case):
    env = suite.load(case.domain, case.task, random=0)
    body = env.task.body
    obs_spec = env.observation_spec()
    assert list(obs_spec) == [name for name, _ in body.obs_groups]
    assert sum(int(np.prod(s.shape)) for s in obs_spec.values()) == case.obs_dim
    a = env.action_spec()
    assert a.shape == (case.act_dim,)
    np.testing.assert_array_equal(a.minimum, -1.0)
    np.testing.assert_array_equal(a.maximum, 1.0)
    ts = env.reset()
    for name, s in obs_spec.items():
        assert ts.observation[name].shape == s.shape and ts.observation[name].dtype == s.dtype
    assert env.control_timestep() == pytest.approx(body.dt)
    assert env.physics.timestep() == body.dt


def test_task_spec_sizes(case):
    from tasks.registry import get_task
    spec = get_task(case.name)
    assert (spec.obs_dim, spec.act_dim) == (case.obs_dim, case.act_dim)
    assert spec.kind == "thesis" and spec.version == f"{case.name}@0"
    assert spec.layers[0] == case.obs_dim and spec.layers[-1] == case.act_dim
    body = spec.body()
    assert type(body) is _body_cls(case) and body.obs_dim == case.obs_dim
    env = spec.make_env(seed=0)
    assert env.observation_space.shape == (case.obs_dim,)


def test_body_docstring_has_version_history(case):
    assert "Version History" in (_body_cls(case).__doc__ or "")


# --- numbers -------------------------------------------------------------------------------

def test_parity_gym_vs_dm_control(case):
    """Same seed + same actions -> bit-identical observations and rewards, across resets."""
    seed, n = 7, 200
    genv = gymnasium.make(case.gym_id).unwrapped
    denv = suite.load(case.domain, case.task, random=seed)
    obs, _ = genv.reset(seed=seed)
    ts = denv.reset()
    np.testing.assert_array_equal(_flat(ts.observation), obs)
    for a in _actions(case, n, seed=1):
        obs, r, term, trunc, _ = genv.step(a)
        ts = denv.step(a)
        np.testing.assert_array_equal(_flat(ts.observation), obs)
        assert ts.reward == r
        assert ts.last() == (term or trunc)
        if term:
            assert ts.discount == 0.0
        if term or trunc:
            obs, _ = genv.reset()
            ts = denv.reset()
            np.testing.assert_array_equal(_flat(ts.observation), obs)


def _rollout(env, actions, seed):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, r, term, trunc, _ = env.step(a)
        out.append(np.append(obs, r))
        if term or trunc:
            out.append(env.reset()[0])
    return out


def test_determinism(case):
    acts = _actions(case, 100)
    a = _rollout(gymnasium.make(case.gym_id).unwrapped, acts, seed=3)
    b = _rollout(gymnasium.make(case.gym_id).unwrapped, acts, seed=3)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def test_different_seeds_different_starts(case):
    env = gymnasium.make(case.gym_id).unwrapped
    o0, _ = env.reset(seed=0)
    q0 = env.data.qpos.copy()
    o1, _ = env.reset(seed=1)
    assert not np.array_equal(q0, env.data.qpos)
    assert not np.array_equal(o0, o1)


def test_no_constant_observation_element(case):
    """Random actions with resets move every element (incl. binary touch toggling)."""
    env = gymnasium.make(case.gym_id).unwrapped
    obs = np.array([o[:case.obs_dim] for o in _rollout(env, _actions(case, case.rollout_steps), seed=0)])
    constant = np.flatnonzero(obs.std(axis=0) == 0)
    assert constant.size == 0, f"constant observation elements {constant.tolist()}"


def test_reward_is_sum_of_info_terms(case):
    env = gymnasium.make(case.gym_id).unwrapped
    env.reset(seed=0)
    body_terms = None
    for a in _actions(case, 100):
        _, r, term, trunc, info = env.step(a)
        terms = [v for k, v in info.items() if k.startswith("reward_")]
        assert terms and r == sum(terms)
        body_terms = set(info)
        if term or trunc:
            env.reset()
    assert body_terms == {f"reward_{k}" for k in env.body.reward_terms(env.data.sensordata, np.zeros(case.act_dim))}


def test_vectorised_over_a_batch(case):
    """observation / reward_terms / terminated on (N, nsensordata) match row by row."""
    env = gymnasium.make(case.gym_id).unwrapped
    env.reset(seed=0)
    sds, acts = [], _actions(case, 20).astype(np.float64)
    for a in acts:
        env.step(a)
        sds.append(env.data.sensordata.copy())
    sd, body = np.array(sds), env.body
    obs, term = body.observation(sd), body.terminated(sd)
    terms = body.reward_terms(sd, acts)
    reward = body.reward(sd, acts)
    assert obs.shape == (20, case.obs_dim) and term.shape == (20,) and reward.shape == (20,)
    for i in range(20):
        np.testing.assert_array_equal(obs[i], body.observation(sd[i]))
        assert term[i] == body.terminated(sd[i])
        for k, v in body.reward_terms(sd[i], acts[i]).items():
            assert np.shape(terms[k]) == (20,) and terms[k][i] == v
        # a body's own reward (the EA's lockstep loop) is the terms' sum exactly, as the Gym env sums them
        assert reward[i] == sum(body.reward_terms(sd[i], acts[i]).values()) == body.reward(sd[i], acts[i])
    # the lockstep loop's fused call gives the same values bit for bit, also on states that terminate
    rng = np.random.default_rng(1)
    sd2 = np.concatenate([sd, sd * rng.uniform(-3.0, 3.0, sd.shape)])
    acts2 = np.concatenate([acts, acts[::-1]])
    for dtype in (np.float64, np.float32):
        obs_out = np.full((40, case.obs_dim), np.nan, dtype=dtype)
        buf_sd, buf_a = np.zeros_like(sd2), np.zeros_like(acts2)
        step = body.lockstep_plan(buf_sd, buf_a, obs_out)  # reads the buffers' contents at each call
        step()
        buf_sd[:], buf_a[:] = sd2, acts2
        r2, t2 = step()
        assert r2.dtype == np.float64 and t2.dtype == bool and r2.shape == t2.shape == (40,)
        np.testing.assert_array_equal(obs_out, body.observation(sd2).astype(dtype))
        np.testing.assert_array_equal(r2, body.reward(sd2, acts2))
        np.testing.assert_array_equal(t2, body.terminated(sd2))
    assert 0 < t2.sum() < 40


# --- double pendulum specifics ------------------------------------------------------------------

def _upright(env) -> None:
    env.data.qpos[:] = 0.0
    env.data.qvel[:] = 0.0
    mujoco.mj_forward(env.model, env.data)


def test_pendulum_upright_earns_tip_height_every_step():
    from tasks.double_pendulum import DoublePendulum
    env = gymnasium.make("locobench/DoublePendulum-v0", motor_noise_std=0.0).unwrapped
    env.reset(seed=0)
    _upright(env)
    h = env.body.tip_height_upright
    assert h == 1.2 and env.body.max_return == h * DoublePendulum.horizon == 7200.0
    total, steps = 0.0, 0
    while True:
        _, r, term, trunc, info = env.step(np.zeros(1, np.float32))
        steps += 1
        assert r == h and info == {"reward_height": h, "reward_cart_penalty": 0.0} and not term
        total += r
        if trunc:
            break
    assert steps == DoublePendulum.horizon
    assert total == pytest.approx(env.body.max_return, abs=1e-6)
    # max_return follows the spec, not a typed-in constant.
    assert DoublePendulum(pole_length_1=0.5, pole_length_2=0.25).max_return == 0.75 * 6000


def test_pendulum_dm_control_time_limit_is_horizon():
    env = suite.load("double_pendulum", "balance", task_kwargs={"motor_noise_std": 0.0}, random=0)
    env.reset()
    with env.physics.reset_context():
        env.physics.data.qpos[:] = 0.0
        env.physics.data.qvel[:] = 0.0
    steps = 0
    while True:
        ts = env.step(np.zeros(1))
        steps += 1
        assert ts.reward == 1.2
        if ts.last():
            break
    assert steps == 6000 and ts.discount == 1.0


@pytest.mark.parametrize("qpos, why", [((0.0, 2.0, 0.0), "tip below pivot"), ((2.5, 0.0, 0.0), "off the rail")])
def test_pendulum_termination(qpos, why):
    env = gymnasium.make("locobench/DoublePendulum-v0", motor_noise_std=0.0).unwrapped
    env.reset(seed=0)
    env.data.qpos[:] = qpos
    env.data.qvel[:] = 0.0
    mujoco.mj_forward(env.model, env.data)
    _, r, term, _, info = env.step(np.zeros(1, np.float32))
    assert term, why
    if why == "tip below pivot":
        assert r == 0.0 and info == {"reward_height": 0.0, "reward_cart_penalty": 0.0}
    else:
        assert r == pytest.approx(1.2 - 0.03 * 2.5, abs=1e-3)


def test_pendulum_reset_noise_within_spec():
    env = gymnasium.make("locobench/DoublePendulum-v0").unwrapped
    for s in range(20):
        env.reset(seed=s)
        assert env.data.qpos[0] == 0.0 and np.all(np.abs(env.data.qpos[1:]) <= 0.01)
        assert np.all(np.abs(env.data.qvel) <= 0.01)


# --- walker specifics ------------------------------------------------------------------------

def test_walker_termination_and_touch():
    env = gymnasium.make("locobench/Walker2d-v0").unwrapped
    obs, _ = env.reset(seed=0)
    assert obs[12] == pytest.approx(1.25, abs=0.01)  # torso height sensor reads the height
    assert set(np.unique(obs[17:])) <= {0.0, 1.0}
    env.data.qpos[1] = 0.7  # rootz jointpos is the torso height itself (ref = standing height)
    mujoco.mj_forward(env.model, env.data)
    assert env.step(np.zeros(6, np.float32))[2]
    env.reset(seed=0)
    env.data.qpos[2] = 1.2  # pitched past max_pitch
    mujoco.mj_forward(env.model, env.data)
    assert env.step(np.zeros(6, np.float32))[2]
    # Binary touch sensors do toggle between 0 and 1 over a random rollout.
    acts = np.random.default_rng(0).uniform(-1, 1, size=(1000, 6))
    obs = np.array([o[17:21] for o in _rollout(env, acts, seed=0)])
    for j in range(4):
        assert set(np.unique(obs[:, j])) == {0.0, 1.0}


def test_walker_legs_only_touch_the_floor():
    from tasks.walker2d import Walker2d
    m = Walker2d().make_model()
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    for g in range(m.ngeom):
        if g == floor:
            continue
        assert m.geom_contype[g] & m.geom_conaffinity[floor]
        for h in range(m.ngeom):
            if h != floor:
                assert not (m.geom_contype[g] & m.geom_conaffinity[h])
    assert m.nu == 6


# --- errors --------------------------------------------------------------------------------------

def test_bad_constructor_args_name_the_argument():
    from tasks.double_pendulum import DoublePendulum
    from tasks.walker2d import Walker2d
    with pytest.raises(TaskArgumentError, match=r"'rail_half_length'.*allowed range"):
        DoublePendulum(rail_half_length=-1.0)
    with pytest.raises(TaskArgumentError, match=r"'motor_noise_std'.*\[0\.0, 1\.0\]"):
        DoublePendulum(motor_noise_std=2.0)
    with pytest.raises(TaskArgumentError, match=r"'max_pitch'"):
        Walker2d(max_pitch=10.0)
    with pytest.raises(TaskArgumentError, match=r"'fall_height'.*number"):
        gymnasium.make("locobench/Walker2d-v0", fall_height="low")
    with pytest.raises(TypeError):
        DoublePendulum(not_an_arg=1.0)


def test_unknown_names_list_the_allowed_ones():
    with pytest.raises(TaskArgumentError, match=r"'nope'.*double_pendulum.*walker2d"):
        suite.load("nope", "run")
    with pytest.raises(TaskArgumentError, match=r"'fly'.*\['run'\]"):
        suite.load("walker2d", "fly")
    from tasks.registry import get_task
    with pytest.raises(TaskArgumentError, match=r"'thesis/nope'.*thesis/walker2d.*gym/<id>.*dmc/<domain>-<task>"):
        get_task("thesis/nope")
    with pytest.raises(TaskArgumentError, match=r"'gym/NoSuchEnv-v0'"):
        get_task("gym/NoSuchEnv-v0")
    with pytest.raises(TaskArgumentError, match=r"'dmc/walker-fly'"):
        get_task("dmc/walker-fly")


def test_suite_registry_refuses_duplicates():
    assert set(suite.ALL_TASKS) >= {("double_pendulum", "balance"), ("walker2d", "run")}
    assert suite.TASKS.tagged("thesis") == suite.ALL_TASKS
    with pytest.raises(ValueError, match="already registered"):
        suite.TASKS.add("walker2d", "run", lambda *a: None)


# --- reference tasks --------------------------------------------------------------------------------

def test_reference_tasks_resolve_and_step():
    from tasks.registry import get_task, list_tasks
    names = {t.name for t in list_tasks()}
    assert {"gym/Hopper-v5", "dmc/walker-walk", "thesis/walker2d"} <= names
    spec = get_task("dmc/cartpole-balance")
    assert (spec.obs_dim, spec.act_dim, spec.horizon, spec.max_return) == (5, 1, 1000, 1000.0)
    env = spec.make_env(seed=0)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (5,) and env.action_space.low[0] == -1
    obs2, r, _, _, _ = env.step(np.ones(1, np.float32))
    assert obs2.shape == (5,) and 0.0 <= r <= 1.0
    from gymnasium.utils.env_checker import check_env
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env, skip_render_check=True)
    # Not in the default list, but it exists upstream.
    assert get_task("gym/Pusher-v5").act_dim == 7
    assert get_task("dmc/acrobot-swingup").act_dim == 1


# --- rendering -------------------------------------------------------------------------------------

def test_render_every_thesis_task(case):
    from tasks.render import render_frames
    frames = render_frames(case.name, n_frames=2, every=5, width=64, height=48, seed=0)
    assert len(frames) == 2
    for f in frames:
        assert f.shape == (48, 64, 3) and f.dtype == np.uint8 and f.std() > 0
    env = gymnasium.make(case.gym_id, render_mode="rgb_array", render_width=40, render_height=30)
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (30, 40, 3) and img.dtype == np.uint8 and img.std() > 0
    env.close()
