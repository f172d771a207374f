"""Thesis body 5.4: a 21-joint 3D humanoid with hip-knee tendons, walking forward."""
from __future__ import annotations

import mujoco
import numpy as np

from tasks.base import FREE_BODY_DEFAULTS, OPEN_FLOOR, SCENE_ASSETS, Body, check_arg, mjcf_closing

# Fixed anatomy (metres); reward/termination constants are constructor arguments.
_PELVIS_Z = 0.965          # root height at the zero pose: soles 5 mm above the floor
_HIP = (0.0, 0.09, -0.05)  # hip joint relative to the pelvis (y mirrored per side)
_THIGH, _SHIN, _ANKLE_DROP = 0.42, 0.42, 0.07
_TORSO_Z = 0.1             # abdomen joints above the pelvis origin
_HEAD_Z, _HEAD_RADIUS = 0.5, 0.1   # head centre above the abdomen joints
_SHOULDER = (0.0, 0.21, 0.33)
_FOOT_CENTRE, _FOOT_HALF = (0.05, 0.0, -0.045), (0.11, 0.045, 0.025)

# (joint, axis for the left side, range, gear); right-side axes are mirrored so
# that a positive angle means the same anatomical motion on both sides.
_ABDOMEN = (("abdomen_z", "0 0 1", (-0.6, 0.6), 40.0),
            ("abdomen_y", "0 1 0", (-0.4, 1.0), 80.0),
            ("abdomen_x", "1 0 0", (-0.5, 0.5), 60.0))
_LEG = (("hip_x", (1, 0, 0), (-0.3, 0.7), 100.0),     # abduction
        ("hip_z", (0, 0, 1), (-0.6, 0.4), 60.0),      # external rotation
        ("hip_y", (0, -1, 0), (-0.35, 1.9), 120.0),   # flexion (thigh forward)
        ("knee", (0, 1, 0), (-0.05, 2.6), 100.0),     # flexion (shin backward)
        ("ankle_y", (0, 1, 0), (-0.5, 0.7), 50.0),    # plantar flexion (toes down)
        ("ankle_x", (1, 0, 0), (-0.4, 0.4), 30.0))    # eversion
_ARM = (("shoulder_x", (1, 0, 0), (-0.5, 1.5), 25.0),  # abduction
        ("shoulder_y", (0, -1, 0), (-1.0, 2.0), 25.0),  # flexion (arm forward)
        ("elbow", (0, -1, 0), (0.0, 2.3), 25.0))        # flexion (forearm forward)
_TENDON_RANGE = (-2.2, 1.2)  # hip_y - knee (rad): no full hip flexion with a straight knee
_FOOT_SITES = (("toe_out", 0.16, 0.045), ("toe_in", 0.16, -0.045),
               ("heel_out", -0.06, 0.045), ("heel_in", -0.06, -0.045))


def _axis(axis: tuple[int, int, int], side: int) -> str:
    """Mirror an axis for the right side (y -> -y reflection of a rotation axis)."""
    x, y, z = axis
    return f"{x * side} {y} {z * side}"


class Humanoid(Body):
    """Simplified human (thesis 5.4): free-joint pelvis root, 21 actuated hinges.

    Joints (in observation order): abdomen z/y/x (3, pelvis -> torso); per leg,
    left then right, hip x/z/y, knee, ankle y/x (12); per arm, left then right,
    shoulder x/y and elbow (6). A fixed tendon per leg, length ``hip_y - knee``
    limited to ``_TENDON_RANGE``, couples hip and knee as in the classic MuJoCo
    humanoid. Motors with ctrl in [-1, 1] (gears in ``_ABDOMEN/_LEG/_ARM``).
    The head is a sphere fixed on the torso; feet are boxes.

    Observation (66, all MJCF sensors, in this order): ``joint_pos`` 21,
    ``joint_vel`` 21, ``foot_touch`` 8 (four sites per foot at the sole corners:
    toe outer/inner, heel outer/inner; left foot first), ``hand_touch`` 2,
    ``head_accelerometer`` 3, ``head_gyro`` 3, ``tendon_vel`` 2 (MuJoCo
    ``tendonvel`` of the left and right hip-knee tendons), ``pelvis_orientation``
    3 = the pelvis up (z) axis in world coordinates, ``head_position`` 3 = world
    position of the head centre. Reward-only sensor after these: the whole-body
    centre-of-mass velocity in the world frame (``subtreelinvel`` of the pelvis).

    Reward (eq. 5.4): while the head centre height ``h_head >= head_height_min``,
    ``v_x - lateral_weight*|v_y| + alive_bonus - ctrl_cost_weight*sum(a^2)``
    (centre-of-mass velocities), else 0; terms ``forward, lateral, alive,
    ctrl_cost`` are each gated so they always sum to the reward. Terminated when
    ``h_head < fall_fraction * body_height``, where ``body_height`` (head top to
    soles at the zero pose, about 1.67 m) is computed from the compiled model.
    Reset: hinge positions and all velocities + U[-reset_noise_scale, +scale].
    Horizon 2500 steps = 10 s as in the thesis text (table B.4 says 2000).

    Version History:
        * v0: initial version (own MJCF; 21 hinges incl. 2-DOF ankles; pelvis
          orientation = up axis; reward velocity = centre of mass).
    """

    domain = "humanoid"
    task = "walk"
    gym_id = "locobench/Humanoid-v0"
    harness_name = "thesis/humanoid"
    dt = 0.004
    horizon = 2500
    obs_groups = (("joint_pos", 21), ("joint_vel", 21), ("foot_touch", 8), ("hand_touch", 2),
                  ("head_accelerometer", 3), ("head_gyro", 3), ("tendon_vel", 2),
                  ("pelvis_orientation", 3), ("head_position", 3))
    act_dim = 21
    layers = (66, 96, 64, 48, 21)
    version = 0

    def __init__(self, *, forward_weight: float = 1.0, lateral_weight: float = 0.1,
                 alive_bonus: float = 0.01, ctrl_cost_weight: float = 2e-5,
                 head_height_min: float = 0.97, fall_fraction: float = 0.5,
                 reset_noise_scale: float = 0.01) -> None:
        self.forward_weight = float(check_arg("forward_weight", forward_weight, low=0.0))
        self.lateral_weight = float(check_arg("lateral_weight", lateral_weight, low=0.0))
        self.alive_bonus = float(check_arg("alive_bonus", alive_bonus))
        self.ctrl_cost_weight = float(check_arg("ctrl_cost_weight", ctrl_cost_weight, low=0.0))
        self.head_height_min = float(check_arg("head_height_min", head_height_min, low=0.0, high=1.6))
        self.fall_fraction = float(check_arg("fall_fraction", fall_fraction, low=0.0, high=0.9,
                                             strict_low=True))
        self.reset_noise_scale = float(check_arg("reset_noise_scale", reset_noise_scale, low=0.0, high=0.5))
        self._kwargs = {k: getattr(self, k) for k in (
            "forward_weight", "lateral_weight", "alive_bonus", "ctrl_cost_weight", "head_height_min",
            "fall_fraction", "reset_noise_scale")}
        self.body_height = self._standing_height()

    # ------------------------------------------------------------------ model
    def _standing_height(self) -> float:
        """Head top minus sole height at the zero pose, from the compiled model."""
        model = self.make_model()
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        head = model.geom("head").id
        foot = model.geom("left_foot").id
        top = data.geom_xpos[head, 2] + model.geom_size[head, 0]
        sole = data.geom_xpos[foot, 2] - model.geom_size[foot, 2]
        return float(top - sole)

    @staticmethod
    def joint_names() -> list[str]:
        """The 21 actuated joints in observation/action order."""
        names = [j for j, *_ in _ABDOMEN]
        names += [f"{s}_{j}" for s in ("left", "right") for j, *_ in _LEG]
        names += [f"{s}_{j}" for s in ("left", "right") for j, *_ in _ARM]
        return names

    def _leg(self, side: str, s: int) -> str:
        j = {name: (axis, rng) for name, axis, rng, _ in _LEG}

        def joint(name: str) -> str:
            axis, (lo, hi) = j[name]
            return f'<joint name="{side}_{name}" axis="{_axis(axis, s)}" range="{lo} {hi}"/>'

        fx, fy, fz = _FOOT_CENTRE
        hx, hy, hz = _FOOT_HALF
        sites = "".join(
            f'<site name="{side}_{n}" type="sphere" pos="{x} {y * s} {fz - hz}" size="0.03"/>'
            for n, x, y in _FOOT_SITES)
        return f"""
      <body name="{side}_thigh" pos="{_HIP[0]} {_HIP[1] * s} {_HIP[2]}">
        {joint("hip_x")}{joint("hip_z")}{joint("hip_y")}
        <geom name="{side}_thigh" type="capsule" fromto="0 0 0 0 0 {-_THIGH + 0.02}" size="0.06"/>
        <body name="{side}_shin" pos="0 0 {-_THIGH}">
          {joint("knee")}
          <geom name="{side}_shin" type="capsule" fromto="0 0 0 0 0 {-_SHIN + 0.02}" size="0.05"/>
          <body name="{side}_foot" pos="0 0 {-_SHIN}">
            {joint("ankle_y")}{joint("ankle_x")}
            <geom name="{side}_foot" type="box" pos="{fx} {fy} {fz}" size="{hx} {hy} {hz}"/>
            {sites}
          </body>
        </body>
      </body>"""

    def _arm(self, side: str, s: int) -> str:
        j = {name: (axis, rng) for name, axis, rng, _ in _ARM}

        def joint(name: str) -> str:
            axis, (lo, hi) = j[name]
            return f'<joint name="{side}_{name}" axis="{_axis(axis, s)}" range="{lo} {hi}"/>'

        return f"""
      <body name="{side}_upper_arm" pos="{_SHOULDER[0]} {_SHOULDER[1] * s} {_SHOULDER[2]}">
        {joint("shoulder_x")}{joint("shoulder_y")}
        <geom name="{side}_upper_arm" type="capsule" fromto="0 0 0 0 {0.05 * s} -0.26" size="0.04"/>
        <body name="{side}_forearm" pos="0 {0.05 * s} -0.27">
          {joint("elbow")}
          <geom name="{side}_forearm" type="capsule" fromto="0 0 0 0 {0.03 * s} -0.22" size="0.035"/>
          <geom name="{side}_hand" type="sphere" pos="0 {0.035 * s} -0.27" size="0.045"/>
          <site name="{side}_hand" type="sphere" pos="0 {0.035 * s} -0.27" size="0.055"/>
        </body>
      </body>"""

    def mjcf(self) -> str:
        abdomen = "".join(f'<joint name="{n}" axis="{a}" range="{lo} {hi}"/>' for n, a, (lo, hi), _ in _ABDOMEN)
        gears = {n: g for n, _, _, g in _ABDOMEN}
        gears.update({f"{s}_{n}": g for s in ("left", "right") for n, _, _, g in _LEG + _ARM})
        names = self.joint_names()
        motors = "\n    ".join(f'<motor name="{n}" joint="{n}" gear="{gears[n]}"/>' for n in names)
        lo, hi = _TENDON_RANGE
        tendons = "\n    ".join(
            f'<fixed name="{s}_hipknee" limited="true" range="{lo} {hi}">'
            f'<joint joint="{s}_hip_y" coef="1"/><joint joint="{s}_knee" coef="-1"/></fixed>'
            for s in ("left", "right"))
        sensors = "\n    ".join(
            [f'<jointpos joint="{n}"/>' for n in names] + [f'<jointvel joint="{n}"/>' for n in names]
            + [f'<touch site="{s}_{n}"/>' for s in ("left", "right") for n, *_ in _FOOT_SITES]
            + [f'<touch site="{s}_hand"/>' for s in ("left", "right")]
            + ['<accelerometer site="head"/>', '<gyro site="head"/>']
            + [f'<tendonvel tendon="{s}_hipknee"/>' for s in ("left", "right")]
            + ['<framezaxis objtype="body" objname="pelvis"/>', '<framepos objtype="site" objname="head"/>']
            # reward-only sensor after the observation sensors
            + ['<subtreelinvel body="pelvis"/>'])
        return f"""<mujoco model="locobench_humanoid">
  <compiler angle="radian"/>
  <option timestep="{self.dt}" integrator="implicitfast"/>
{SCENE_ASSETS}
  <default>
    <joint type="hinge" damping="2" armature="0.02" limited="true"/>
{FREE_BODY_DEFAULTS}
  </default>
  <worldbody>
{OPEN_FLOOR}
    <body name="pelvis" pos="0 0 {_PELVIS_Z}">
      <freejoint name="root"/>
      <camera name="track" mode="trackcom" pos="0 -4 0.2" xyaxes="1 0 0 0 0 1"/>
      <geom name="pelvis" type="capsule" fromto="0 -0.07 0 0 0.07 0" size="0.09"/>
      <body name="torso" pos="0 0 {_TORSO_Z}">
        {abdomen}
        <geom name="waist" type="capsule" fromto="0 -0.06 0.05 0 0.06 0.05" size="0.07"/>
        <geom name="spine" type="capsule" fromto="0 0 0.05 0 0 0.3" size="0.08"/>
        <geom name="chest" type="capsule" fromto="0 -0.08 0.3 0 0.08 0.3" size="0.09"/>
        <geom name="head" type="sphere" pos="0 0 {_HEAD_Z}" size="{_HEAD_RADIUS}"/>
        <site name="head" pos="0 0 {_HEAD_Z}" size="0.01"/>{self._arm("left", 1)}{self._arm("right", -1)}
      </body>{self._leg("left", 1)}{self._leg("right", -1)}
    </body>
{mjcf_closing("    " + motors, "    " + sensors, "    " + tendons)}"""

    # ------------------------------------------------------------------ sensors -> obs / reward
    _OBS = 66
    _HEAD_Z_INDEX = 65
    _COM_VEL = slice(66, 69)

    def observation(self, sensordata: np.ndarray) -> np.ndarray:
        return np.array(np.asarray(sensordata, dtype=np.float64)[..., :self._OBS])

    def reward_terms(self, sensordata: np.ndarray, action: np.ndarray) -> dict[str, np.ndarray]:
        s = np.asarray(sensordata, dtype=np.float64)
        a = np.asarray(action, dtype=np.float64)
        v = s[..., self._COM_VEL]
        up = (s[..., self._HEAD_Z_INDEX] >= self.head_height_min).astype(np.float64)
        # eq. 5.4: r_t = v_x - 0.1|v_y| + 0.01 - 2e-5 c while h_head >= 0.97, else 0
        return {
            "forward": up * self.forward_weight * v[..., 0],
            "lateral": up * -self.lateral_weight * np.abs(v[..., 1]),
            "alive": up * self.alive_bonus,
            "ctrl_cost": up * -self.ctrl_cost_weight * np.sum(a * a, axis=-1),
        }

    def terminated(self, sensordata: np.ndarray) -> np.ndarray:
        s = np.asarray(sensordata, dtype=np.float64)
        return s[..., self._HEAD_Z_INDEX] < self.fall_fraction * self.body_height

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        mujoco.mj_resetData(model, data)
        k = self.reset_noise_scale
        data.qpos[7:] += rng.uniform(-k, k, size=model.nq - 7)
        data.qvel[:] += rng.uniform(-k, k, size=model.nv)
        mujoco.mj_forward(model, data)
