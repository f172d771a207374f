"""Quadruped (5.3) and humanoid (5.4) bodies: layout, reward, termination, obstacles, physics."""
import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported: later test modules render offscreen

import mujoco
import numpy as np
import pytest

from tasks.base import TaskArgumentError, physics_step
from tasks.humanoid import Humanoid
from tasks.quadruped import Quadruped

S = mujoco.mjtSensor
QUAD_GROUP_SENSORS = {
    "joint_pos": S.mjSENS_JOINTPOS, "joint_vel": S.mjSENS_JOINTVEL, "orientation": S.mjSENS_FRAMEXAXIS,
    "velocity": S.mjSENS_VELOCIMETER, "touch": S.mjSENS_TOUCH, "accelerometer": S.mjSENS_ACCELEROMETER,
    "gyro": S.mjSENS_GYRO, "rangefinder": S.mjSENS_RANGEFINDER}
HUM_GROUP_SENSORS = {
    "joint_pos": S.mjSENS_JOINTPOS, "joint_vel": S.mjSENS_JOINTVEL, "foot_touch": S.mjSENS_TOUCH,
    "hand_touch": S.mjSENS_TOUCH, "head_accelerometer": S.mjSENS_ACCELEROMETER, "head_gyro": S.mjSENS_GYRO,
    "tendon_vel": S.mjSENS_TENDONVEL, "pelvis_orientation": S.mjSENS_FRAMEZAXIS,
    "head_position": S.mjSENS_FRAMEPOS}


def _setup(body):
    model = body.make_model()
    data = mujoco.MjData(model)
    body.reset(model, data, np.random.default_rng(0))
    return model, data


def _place(model, data, pos=None, quat=None, z_offset=0.0):
    """Zero pose with the free root moved/rotated, then mj_forward."""
    mujoco.mj_resetData(model, data)
    if pos is not None:
        data.qpos[:3] = pos
    data.qpos[2] += z_offset
    if quat is not None:
        data.qpos[3:7] = quat
    mujoco.mj_forward(model, data)


@pytest.mark.parametrize("body, dim, groups", [(Quadruped(), 36, QUAD_GROUP_SENSORS),
                                               (Humanoid(), 66, HUM_GROUP_SENSORS)])
def test_observation_size_and_sensor_layout(body, dim, groups):
    model, data = _setup(body)
    assert body.obs_dim == dim == body.layers[0] and body.act_dim == model.nu == body.layers[-1]
    assert body.observation(data.sensordata).shape == (dim,)
    assert [n for n, _ in body.obs_groups] == list(groups)
    # observation sensors come first, in obs_groups order, with the group sizes
    adr = 0
    sensors = iter(range(model.nsensor))
    for name, size in body.obs_groups:
        got = 0
        while got < size:
            i = next(sensors)
            assert model.sensor_adr[i] == adr + got
            assert model.sensor_type[i] == groups[name], (name, i)
            got += model.sensor_dim[i]
        assert got == size, name
        adr += size
    assert adr == dim < model.nsensordata  # reward-only sensors follow
    og = body.observation_groups(np.stack([data.sensordata] * 3))
    assert {k: v.shape for k, v in og.items()} == {n: (3, s) for n, s in body.obs_groups}


def test_quadruped_reward_is_eq_5_3_and_sums_terms():
    body = Quadruped()
    model, data = _setup(body)
    _place(model, data)
    data.qvel[:3] = [0.7, -0.2, 0.05]            # world-frame linear velocity of the free root
    data.qvel[3:6] = [0.0, 0.0, 0.3]              # yaw rate: body-frame velocity != world-frame
    mujoco.mj_forward(model, data)
    a = np.linspace(-1, 1, 8)
    terms = body.reward_terms(data.sensordata, a)
    assert set(terms) == {"forward", "ctrl_cost", "alive", "lateral"}
    expected = 0.7 - 1e-5 * np.sum(a ** 2) + 0.005 - 0.1 * 0.2
    assert body.reward(data.sensordata, a) == pytest.approx(expected, abs=1e-9)
    assert sum(terms.values()) == pytest.approx(expected, abs=1e-12)
    # vectorised over a batch
    batch = np.stack([data.sensordata, data.sensordata * 0.5])
    r = body.reward(batch, np.stack([a, a]))
    assert r.shape == (2,) and r[0] == pytest.approx(expected)
    assert r[1] == pytest.approx(0.35 - 1e-5 * np.sum(a ** 2) + 0.005 - 0.1 * 0.1)


def test_quadruped_flipped_on_its_back_terminates():
    body = Quadruped()
    model, data = _setup(body)
    assert not body.terminated(data.sensordata)
    upright = data.sensordata.copy()
    _place(model, data, pos=[0, 0, 0.5], quat=[0, 1, 0, 0])   # 180 degrees about x: on its back
    assert body.terminated(data.sensordata)
    half = math.sqrt(0.5)
    _place(model, data, pos=[0, 0, 0.5], quat=[half, half, 0, 0])  # on its side (up axis horizontal)
    side = data.sensordata.copy()
    assert not Quadruped(flip_threshold=-0.1).terminated(side) and Quadruped(flip_threshold=0.1).terminated(side)
    assert list(body.terminated(np.stack([upright, data.sensordata, upright]))) == [False, False, False]
    _place(model, data, pos=[0, 0, 0.5], quat=[0, 1, 0, 0])
    assert list(body.terminated(np.stack([upright, data.sensordata]))) == [False, True]


def test_obstacles_grow_and_get_closer():
    body = Quadruped(n_obstacles=8, start_x=2.0, first_gap=1.2, gap_decay=0.8, size_growth=1.15)
    model = body.make_model()
    ids = [model.geom(f"obstacle{i}").id for i in range(8)]
    size = model.geom_size[ids]
    x = model.geom_pos[ids, 0]
    assert np.all(np.diff(size, axis=0) > 0)                       # larger in every dimension
    front, back = x - size[:, 0], x + size[:, 0]
    gaps = front[1:] - back[:-1]
    assert front[0] == pytest.approx(2.0)
    np.testing.assert_allclose(gaps, 1.2 * 0.8 ** np.arange(7), rtol=1e-5)
    assert np.all(np.diff(gaps) < 0)                                # closer together
    np.testing.assert_allclose(model.geom_pos[ids, 2], size[:, 2])  # resting on the floor
    np.testing.assert_allclose(size[:, 2], 0.1 * 1.15 ** np.arange(8), rtol=1e-5)
    assert "obstacle0" not in Quadruped(n_obstacles=0).mjcf()


def test_rangefinders_see_an_obstacle_ahead_and_max_in_open_space():
    body = Quadruped(reset_noise_scale=0.0, max_range=5.0)
    model, data = _setup(body)
    boxes = body.obstacles()
    site = model.site("ray_centre").id
    for k, gap in [(0, 0.8), (3, 0.4)]:
        cx, hx, _, _ = boxes[k]
        site_dx = 0.05                        # site x offset in the torso frame
        _place(model, data, pos=[cx - hx - gap - site_dx, 0, model.qpos0[2]])
        assert data.site_xpos[site, 0] == pytest.approx(cx - hx - gap)
        rays = body.observation_groups(data.sensordata)["rangefinder"]
        assert rays[1] == pytest.approx(gap, abs=1e-6)                    # centre
        np.testing.assert_allclose(rays[[0, 2]], gap / math.cos(math.radians(12)), atol=1e-6)
    # facing open space (turned around): no hit reads max_range
    _place(model, data, quat=[0, 0, 0, 1])
    assert data.sensordata[33:36].tolist() == [-1.0, -1.0, -1.0]
    np.testing.assert_array_equal(body.observation(data.sensordata)[33:36], 5.0)
    # a hit beyond max_range is clipped to it
    short = Quadruped(max_range=1.0)
    cx, hx, _, _ = boxes[0]
    _place(model, data, pos=[cx - hx - 1.3 - 0.05, 0, model.qpos0[2]])
    assert data.sensordata[34] == pytest.approx(1.3, abs=1e-6)
    assert short.observation(data.sensordata)[34] == 1.0


def test_quadruped_stands_on_its_feet():
    body = Quadruped(reset_noise_scale=0.0)
    model, data = _setup(body)
    for _ in range(200):
        physics_step(model, data, np.zeros(8))
    touch = body.observation_groups(data.sensordata)["touch"]
    weight = model.body_subtreemass[1] * 9.81
    assert touch[:4].sum() == pytest.approx(weight, rel=0.02) and touch[4] == 0.0
    assert np.all(touch[:4] > 0.2 * weight / 4)


def test_humanoid_reward_is_eq_5_4_and_gated():
    body = Humanoid()
    model, data = _setup(body)
    _place(model, data)
    data.qvel[:3] = [1.2, 0.3, 0.0]      # whole body moves rigidly: COM velocity = root velocity
    mujoco.mj_forward(model, data)
    a = np.full(21, 0.5)
    terms = body.reward_terms(data.sensordata, a)
    assert set(terms) == {"forward", "lateral", "alive", "ctrl_cost"}
    expected = 1.2 - 0.1 * 0.3 + 0.01 - 2e-5 * 21 * 0.25
    assert body.reward(data.sensordata, a) == pytest.approx(expected, abs=1e-9)
    assert sum(terms.values()) == pytest.approx(expected, abs=1e-12)
    # head between the reward gate (0.97) and the fall line (~0.83): reward 0, not terminated
    _place(model, data, z_offset=-0.65)
    h = body.observation_groups(data.sensordata)["head_position"][2]
    assert 0.5 * body.body_height < h < 0.97
    assert not body.terminated(data.sensordata)
    assert all(v == 0.0 for v in body.reward_terms(data.sensordata, a).values())


def test_humanoid_standing_at_reset_and_lying_terminates():
    body = Humanoid()
    model, data = _setup(body)
    assert body.body_height == pytest.approx(1.66, abs=0.01)
    standing = data.sensordata.copy()
    head = body.observation_groups(standing)["head_position"]
    assert head[2] >= 0.97 and not body.terminated(standing)
    assert body.reward_terms(standing, np.zeros(21))["alive"] == pytest.approx(0.01)
    half = math.sqrt(0.5)
    _place(model, data, pos=[0, 0, 0.12], quat=[half, 0, -half, 0])  # lying on its back
    lying = data.sensordata.copy()
    assert body.observation_groups(lying)["head_position"][2] < 0.3
    assert body.terminated(lying) and body.reward(lying, np.ones(21)) == 0.0
    assert list(body.terminated(np.stack([standing, lying]))) == [False, True]
    assert Humanoid(fall_fraction=0.1).terminated(lying) == (lying[65] < 0.166)


def test_humanoid_tendon_velocity_is_hip_minus_knee_rate():
    body = Humanoid()
    model, data = _setup(body)
    data.qvel[6:] = np.random.default_rng(3).uniform(-2, 2, model.nv - 6)
    mujoco.mj_forward(model, data)
    v = {n: data.qvel[model.jnt_dofadr[model.joint(n).id]] for n in body.joint_names()}
    tv = body.observation_groups(data.sensordata)["tendon_vel"]
    np.testing.assert_allclose(tv, [v["left_hip_y"] - v["left_knee"], v["right_hip_y"] - v["right_knee"]])


@pytest.mark.parametrize("body, steps", [(Quadruped(), 300), (Humanoid(), 1000)])
def test_random_rollout_is_finite_and_every_observation_varies(body, steps):
    # The humanoid's hands touch nothing until it has fallen (about 1-2 s), hence 1000 steps.
    model, data = _setup(body)
    rng = np.random.default_rng(1)
    obs = []
    for _ in range(steps):
        physics_step(model, data, body.ctrl_from_action(rng.uniform(-1, 1, body.act_dim), rng))
        obs.append(body.observation(data.sensordata))
    obs = np.array(obs)
    assert np.isfinite(obs).all()
    assert np.all(obs.std(axis=0) > 1e-6), np.where(obs.std(axis=0) <= 1e-6)[0]


@pytest.mark.parametrize("body", [Quadruped(), Humanoid()])
def test_2000_random_steps_stay_finite(body):
    model, data = _setup(body)
    rng = np.random.default_rng(2)
    for _ in range(2000):
        physics_step(model, data, rng.uniform(-1, 1, body.act_dim))
    assert np.isfinite(data.qpos).all() and np.isfinite(data.sensordata).all()
    assert np.abs(data.qvel).max() < 100


@pytest.mark.parametrize("body, scale", [(Quadruped(), 0.1), (Humanoid(), 0.01)])
def test_reset_noise_is_uniform_bounded_and_seeded(body, scale):
    model = body.make_model()
    d1, d2, d3 = mujoco.MjData(model), mujoco.MjData(model), mujoco.MjData(model)
    body.reset(model, d1, np.random.default_rng(5))
    body.reset(model, d2, np.random.default_rng(5))
    body.reset(model, d3, np.random.default_rng(6))
    np.testing.assert_array_equal(d1.qpos, d2.qpos)
    assert not np.array_equal(d1.qpos, d3.qpos)
    dq = d1.qpos[7:] - model.qpos0[7:]
    assert np.all(np.abs(dq) <= scale) and np.abs(dq).max() > 0.5 * scale
    assert np.all(np.abs(d1.qvel) <= scale)
    np.testing.assert_array_equal(d1.qpos[:7], model.qpos0[:7])
    sd = d1.sensordata.copy()
    mujoco.mj_forward(model, d1)                 # reset already ended with mj_forward
    np.testing.assert_array_equal(sd, d1.sensordata)


@pytest.mark.parametrize("cls, kwargs, name", [
    (Quadruped, {"gap_decay": 1.5}, "gap_decay"),
    (Quadruped, {"n_obstacles": 2.5}, "n_obstacles"),
    (Quadruped, {"max_range": 0.0}, "max_range"),
    (Quadruped, {"flip_threshold": 2.0}, "flip_threshold"),
    (Quadruped, {"size_growth": 0.9}, "size_growth"),
    (Quadruped, {"ctrl_cost_weight": -1.0}, "ctrl_cost_weight"),
    (Humanoid, {"fall_fraction": 0.0}, "fall_fraction"),
    (Humanoid, {"head_height_min": float("nan")}, "head_height_min"),
    (Humanoid, {"reset_noise_scale": "big"}, "reset_noise_scale"),
])
def test_bad_constructor_args_name_the_argument(cls, kwargs, name):
    with pytest.raises(TaskArgumentError, match=name):
        cls(**kwargs)
