"""Thesis body 5.3: an insect-like quadruped walking into ever larger, denser boxes."""
from __future__ import annotations

import math

import mujoco
import numpy as np

from tasks.base import FREE_BODY_DEFAULTS, OPEN_FLOOR, SCENE_ASSETS, Body, TaskArgumentError, check_arg, mjcf_closing

# Fixed geometry of the robot (metres / radians); the obstacle layout and all
# reward/termination constants are constructor arguments instead.
_TORSO_RADIUS = 0.12
_THIGH_LENGTH = 0.18
_LIMB_RADIUS = 0.035
_SHIN_OUT, _SHIN_DOWN = 0.12, 0.22   # shin vector in the leg plane at knee angle 0
_FOOT_RADIUS = 0.04
_HIP_RANGE = 0.45                      # hip yaw swing, +-rad
_KNEE_RANGE = (-0.9, 0.5)              # knee pitch, rad (negative lifts the foot)
_HIP_GEAR, _KNEE_GEAR = 12.0, 15.0
_LEG_YAWS = (45.0, 135.0, 225.0, 315.0)  # degrees; legs on the diagonals ("X" layout)
_LEG_NAMES = ("front_left", "back_left", "back_right", "front_right")
_RAY_SITE = (0.05, -0.1)               # rangefinder origin in the torso frame (x, z)
_RAY_YAWS = (12.0, 0.0, -12.0)         # degrees: left, centre, right


class Quadruped(Body):
    """Insect-like quadruped (thesis 5.3): a centre sphere with four two-segment legs.

    Each leg, on a diagonal of the sphere, has a hip hinge (yaw, about the
    vertical) and a knee hinge (pitch, in the leg's vertical plane); 8 motors,
    ctrl in [-1, 1]. The robot stands on its four feet by design.

    Obstacles: ``n_obstacles`` static boxes ahead along +x. Box ``i`` has half
    sizes ``(obstacle_half_length, obstacle_half_width, obstacle_half_height) *
    size_growth**i``; the front face of box 0 is at ``x = start_x`` and the gap
    between box ``i``'s back face and box ``i+1``'s front face is
    ``first_gap * gap_decay**i``. So boxes get larger and closer together the
    further the robot gets; the layout is deterministic (see :meth:`obstacles`).

    Observation (36, all MJCF sensors, in this order):
    ``joint_pos`` 8 and ``joint_vel`` 8 (hip, knee per leg in ``_LEG_NAMES``
    order), ``orientation`` 3 = the torso's forward (x) axis in world
    coordinates (heading in x/y, pitch in z; tilt is also in the accelerometer's
    gravity reading), ``velocity`` 3 = velocimeter (torso frame), ``touch`` 5 =
    contact normal force on the four feet then the torso, ``accelerometer`` 3
    and ``gyro`` 3 (torso), ``rangefinder`` 3 = horizontal rays from the lower
    front of the torso, yawed +12 / 0 / -12 degrees (left, centre, right). A
    ray's reading is the distance to the first geom hit (own legs included);
    "no hit" (-1) and anything beyond ``max_range`` read ``max_range``. The
    rays start 0.165 m above the floor at the zero pose (torso centre 0.265 m),
    below the top of every box with the default sizes (box 0 is 0.2 m tall);
    a pitching torso sees the floor. With zero torque the knees yield and the
    torso sinks, but the sprawled legs keep it from tipping.
    Reward-only sensors after these: torso linear velocity in the world frame
    (3) and the torso's up (z) axis in the world frame (3).

    Reward (eq. 5.3): ``v_x - ctrl_cost_weight*sum(a^2) + alive_bonus -
    lateral_weight*|v_y|`` with world-frame torso velocities; terms
    ``forward, ctrl_cost, alive, lateral``. Terminated when flipped: the torso's
    up axis has world z-component below ``flip_threshold`` (0 = tilted past 90
    degrees, from which the legs cannot right it). Reset: hinge positions +
    U[-reset_noise_scale, reset_noise_scale], all velocities likewise.

    Version History:
        * v0: initial version (own MJCF; 10 boxes from x=1.5 m, gap 1.5 m x
          0.85^i, sizes x 1.1^i; rangefinders clipped at 5 m).
    """

    domain = "quadruped"
    task = "obstacles"
    gym_id = "locobench/Quadruped-v0"
    harness_name = "thesis/quadruped"
    dt = 0.01
    horizon = 2500
    obs_groups = (("joint_pos", 8), ("joint_vel", 8), ("orientation", 3), ("velocity", 3),
                  ("touch", 5), ("accelerometer", 3), ("gyro", 3), ("rangefinder", 3))
    act_dim = 8
    layers = (36, 64, 48, 32, 8)
    version = 0

    def __init__(self, *, forward_weight: float = 1.0, ctrl_cost_weight: float = 1e-5,
                 alive_bonus: float = 0.005, lateral_weight: float = 0.1,
                 flip_threshold: float = 0.0, reset_noise_scale: float = 0.1,
                 max_range: float = 5.0, n_obstacles: int = 10, start_x: float = 1.5,
                 first_gap: float = 1.5, gap_decay: float = 0.85,
                 obstacle_half_length: float = 0.15, obstacle_half_width: float = 0.6,
                 obstacle_half_height: float = 0.1, size_growth: float = 1.1) -> None:
        self.forward_weight = float(check_arg("forward_weight", forward_weight, low=0.0))
        self.ctrl_cost_weight = float(check_arg("ctrl_cost_weight", ctrl_cost_weight, low=0.0))
        self.alive_bonus = float(check_arg("alive_bonus", alive_bonus))
        self.lateral_weight = float(check_arg("lateral_weight", lateral_weight, low=0.0))
        self.flip_threshold = float(check_arg("flip_threshold", flip_threshold, low=-1.0, high=1.0))
        self.reset_noise_scale = float(check_arg("reset_noise_scale", reset_noise_scale, low=0.0, high=1.0))
        self.max_range = float(check_arg("max_range", max_range, low=0.0, strict_low=True))
        if not (isinstance(n_obstacles, (int, np.integer)) and not isinstance(n_obstacles, bool)):
            raise TaskArgumentError(f"argument 'n_obstacles'={n_obstacles!r} must be an integer in [0, 100]")
        self.n_obstacles = int(check_arg("n_obstacles", n_obstacles, low=0, high=100))
        self.start_x = float(check_arg("start_x", start_x, low=0.5))
        self.first_gap = float(check_arg("first_gap", first_gap, low=0.0, strict_low=True))
        self.gap_decay = float(check_arg("gap_decay", gap_decay, low=0.0, high=1.0, strict_low=True))
        self.obstacle_half_length = float(check_arg("obstacle_half_length", obstacle_half_length,
                                                    low=0.0, strict_low=True))
        self.obstacle_half_width = float(check_arg("obstacle_half_width", obstacle_half_width,
                                                   low=0.0, strict_low=True))
        self.obstacle_half_height = float(check_arg("obstacle_half_height", obstacle_half_height,
                                                    low=0.0, strict_low=True))
        self.size_growth = float(check_arg("size_growth", size_growth, low=1.0, high=2.0))
        self._kwargs = {k: getattr(self, k) for k in (
            "forward_weight", "ctrl_cost_weight", "alive_bonus", "lateral_weight", "flip_threshold",
            "reset_noise_scale", "max_range", "n_obstacles", "start_x", "first_gap", "gap_decay",
            "obstacle_half_length", "obstacle_half_width", "obstacle_half_height", "size_growth")}

    # ------------------------------------------------------------------ layout
    def obstacles(self) -> list[tuple[float, float, float, float]]:
        """Box layout as (centre_x, half_length, half_width, half_height), nearest first."""
        boxes, front = [], self.start_x
        for i in range(self.n_obstacles):
            g = self.size_growth ** i
            hx, hy, hz = self.obstacle_half_length * g, self.obstacle_half_width * g, self.obstacle_half_height * g
            boxes.append((front + hx, hx, hy, hz))
            front += 2 * hx + self.first_gap * self.gap_decay ** i
        return boxes

    @staticmethod
    def standing_height() -> float:
        """Torso centre height with the feet on the floor at the zero pose."""
        return _SHIN_DOWN + _FOOT_RADIUS

    def mjcf(self) -> str:
        legs = []
        for name, yaw in zip(_LEG_NAMES, _LEG_YAWS):
            c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
            r = _TORSO_RADIUS
            legs.append(f"""
      <body name="{name}_thigh" pos="{r * c:.6f} {r * s:.6f} 0" euler="0 0 {math.radians(yaw):.6f}">
        <joint name="{name}_hip" type="hinge" axis="0 0 1" range="{-_HIP_RANGE} {_HIP_RANGE}"/>
        <geom name="{name}_thigh" type="capsule" fromto="0 0 0 {_THIGH_LENGTH} 0 0" size="{_LIMB_RADIUS}"/>
        <body name="{name}_shin" pos="{_THIGH_LENGTH} 0 0">
          <joint name="{name}_knee" type="hinge" axis="0 1 0" range="{_KNEE_RANGE[0]} {_KNEE_RANGE[1]}"/>
          <geom name="{name}_shin" type="capsule" fromto="0 0 0 {_SHIN_OUT} 0 {-_SHIN_DOWN}" size="{_LIMB_RADIUS}"/>
          <geom name="{name}_foot" type="sphere" pos="{_SHIN_OUT} 0 {-_SHIN_DOWN}" size="{_FOOT_RADIUS}"/>
          <site name="{name}_foot" type="sphere" pos="{_SHIN_OUT} 0 {-_SHIN_DOWN}" size="{_FOOT_RADIUS + 0.01}"/>
        </body>
      </body>""")
        rays = []
        for label, yaw in zip(("left", "centre", "right"), _RAY_YAWS):
            c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
            rays.append(f'<site name="ray_{label}" pos="{_RAY_SITE[0]} 0 {_RAY_SITE[1]}" '
                        f'zaxis="{c:.6f} {s:.6f} 0" size="0.01"/>')
        boxes = "\n    ".join(
            f'<geom name="obstacle{i}" type="box" pos="{x:.6f} 0 {hz:.6f}" size="{hx:.6f} {hy:.6f} {hz:.6f}" '
            f'rgba="0.2 0.8 0.3 0.5"/>' for i, (x, hx, hy, hz) in enumerate(self.obstacles()))
        names = [f"{n}_{j}" for n in _LEG_NAMES for j in ("hip", "knee")]
        motors = "\n    ".join(
            f'<motor name="{j}" joint="{j}" gear="{_HIP_GEAR if j.endswith("hip") else _KNEE_GEAR}"/>'
            for j in names)
        sensors = "\n    ".join(
            [f'<jointpos joint="{j}"/>' for j in names] + [f'<jointvel joint="{j}"/>' for j in names]
            + ['<framexaxis objtype="body" objname="torso"/>', '<velocimeter site="imu"/>']
            + [f'<touch site="{n}_foot"/>' for n in _LEG_NAMES] + ['<touch site="torso_touch"/>']
            + ['<accelerometer site="imu"/>', '<gyro site="imu"/>']
            + [f'<rangefinder site="ray_{k}"/>' for k in ("left", "centre", "right")]
            # reward/termination-only sensors follow the observation sensors
            + ['<framelinvel objtype="body" objname="torso"/>', '<framezaxis objtype="body" objname="torso"/>'])
        z0 = self.standing_height() + 0.005
        return f"""<mujoco model="locobench_quadruped">
  <compiler angle="radian"/>
  <option timestep="{self.dt}" integrator="implicitfast"/>
{SCENE_ASSETS}
  <default>
    <joint damping="0.5" armature="0.01" limited="true"/>
{FREE_BODY_DEFAULTS}
  </default>
  <worldbody>
{OPEN_FLOOR}
    {boxes}
    <body name="torso" pos="0 0 {z0:.6f}">
      <freejoint name="root"/>
      <camera name="track" mode="trackcom" pos="0 -2.5 1.2" xyaxes="1 0 0 0 0.45 0.9"/>
      <geom name="torso" type="sphere" size="{_TORSO_RADIUS}"/>
      <site name="imu" size="0.01"/>
      <site name="torso_touch" type="sphere" size="{_TORSO_RADIUS + 0.01}"/>
      {' '.join(rays)}{''.join(legs)}
    </body>
{mjcf_closing("    " + motors, "    " + sensors)}"""

    # ------------------------------------------------------------------ sensors -> obs / reward
    _OBS = 36
    _VEL_WORLD = slice(36, 39)
    _UP_Z = 41

    def observation(self, sensordata: np.ndarray) -> np.ndarray:
        s = np.asarray(sensordata, dtype=np.float64)
        obs = s[..., :self._OBS].copy()
        rays = obs[..., 33:36]
        obs[..., 33:36] = np.where((rays < 0) | (rays > self.max_range), self.max_range, rays)
        return obs

    def reward_terms(self, sensordata: np.ndarray, action: np.ndarray) -> dict[str, np.ndarray]:
        s = np.asarray(sensordata, dtype=np.float64)
        v = s[..., self._VEL_WORLD]
        a = np.asarray(action, dtype=np.float64)
        # eq. 5.3: r_t = v_x - 1e-5 c + 0.005 - 0.1 |v_y|
        return {
            "forward": self.forward_weight * v[..., 0],
            "ctrl_cost": -self.ctrl_cost_weight * np.sum(a * a, axis=-1),
            "alive": np.full(s.shape[:-1], self.alive_bonus),
            "lateral": -self.lateral_weight * np.abs(v[..., 1]),
        }

    def terminated(self, sensordata: np.ndarray) -> np.ndarray:
        s = np.asarray(sensordata, dtype=np.float64)
        return s[..., self._UP_Z] < self.flip_threshold

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        mujoco.mj_resetData(model, data)
        k = self.reset_noise_scale
        data.qpos[7:] += rng.uniform(-k, k, size=model.nq - 7)
        data.qvel[:] += rng.uniform(-k, k, size=model.nv)
        mujoco.mj_forward(model, data)
