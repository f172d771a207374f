"""Inverted double pendulum on a cart (thesis section 5.1, eq. 5.1)."""
from __future__ import annotations

from typing import ClassVar

import mujoco
import numpy as np

from tasks.base import Body, check_arg


class DoublePendulum(Body):
    """Two 0.6 m / 4.1 kg poles on a 9.4 kg cart that a 500 N motor pushes along a rail.

    Model. The cart slides along world x (slide joint ``slider``, unlimited:
    leaving the rail is a termination, not a wall). Pole 1 hinges on the cart at
    the pivot, pole 2 hinges on the top of pole 1 (hinges about world y). One
    motor on the slider, gear ``force_max`` (500 N) and ctrlrange [-1, 1], so the
    force limit is a hard clamp. Gravity 9.82 m/s^2, timestep 0.005 s, Euler,
    no contacts. The pivot is at the world origin, so "tip height" is measured
    from the pivot: upright, h_tip = pole_length_1 + pole_length_2 = 1.2 m.

    Observation (6, all MJCF sensors): ``pole_angles`` (theta_1 of pole 1 from
    vertical, theta_2 of pole 2 *relative to pole 1*, i.e. the hinge angles),
    ``pole_angular_velocities`` (their rates), ``cart_position``,
    ``cart_velocity``. A reward-only ``framepos`` sensor gives the tip position
    in the pivot frame.

    Reward (eq. 5.1): ``height`` = h_tip and ``cart_penalty`` = -0.03 |x_cart|
    while h_tip >= 0, both 0 otherwise. Held exactly upright at x = 0 the pendulum
    earns exactly its tip height every step, so :attr:`max_return` =
    (pole_length_1 + pole_length_2) * horizon = 7200.

    Termination: h_tip < 0 or |x_cart| > ``rail_half_length`` (2.4 m: the thesis
    gives no rail length; chosen).

    Reset: hinge angles U[-init_angle_noise, init_angle_noise] (0.01 rad, thesis);
    all three joint velocities U[-init_vel_noise, init_vel_noise] (0.01, chosen:
    rad/s for the poles, m/s for the cart); cart at x = 0.

    Motor noise: each step ctrl = clip(a) + delta, delta ~ N(0, motor_noise_std)
    (thesis "N(0, 0.001)"; 0.001 taken as the standard deviation), so the noise
    force is F_max * delta; the sum is clamped to the force limit by ctrlrange.

    Version History:
        * v0: initial version.
    """

    domain: ClassVar[str] = "double_pendulum"
    task: ClassVar[str] = "balance"
    gym_id: ClassVar[str] = "locobench/DoublePendulum-v0"
    harness_name: ClassVar[str] = "thesis/double_pendulum"
    dt: ClassVar[float] = 0.005
    horizon: ClassVar[int] = 6000
    obs_groups: ClassVar[tuple[tuple[str, int], ...]] = (
        ("pole_angles", 2), ("pole_angular_velocities", 2), ("cart_position", 1), ("cart_velocity", 1))
    act_dim: ClassVar[int] = 1
    layers: ClassVar[tuple[int, ...]] = (6, 32, 16, 1)  # Table B.1
    version: ClassVar[int] = 0

    # sensordata layout: 6 observation values, then tip position (x, y, z) in the pivot frame.
    _TIP_Z: ClassVar[int] = 8
    _CART_X: ClassVar[int] = 4

    def __init__(self, *, cart_mass: float = 9.4, pole_mass: float = 4.1, pole_length_1: float = 0.6,
                 pole_length_2: float = 0.6, force_max: float = 500.0, gravity: float = 9.82,
                 rail_half_length: float = 2.4, cart_penalty_weight: float = 0.03,
                 init_angle_noise: float = 0.01, init_vel_noise: float = 0.01,
                 motor_noise_std: float = 0.001):
        self.cart_mass = float(check_arg("cart_mass", cart_mass, low=0.0, strict_low=True))
        self.pole_mass = float(check_arg("pole_mass", pole_mass, low=0.0, strict_low=True))
        self.pole_length_1 = float(check_arg("pole_length_1", pole_length_1, low=0.0, high=10.0, strict_low=True))
        self.pole_length_2 = float(check_arg("pole_length_2", pole_length_2, low=0.0, high=10.0, strict_low=True))
        self.force_max = float(check_arg("force_max", force_max, low=0.0, strict_low=True))
        self.gravity = float(check_arg("gravity", gravity, low=0.0))
        self.rail_half_length = float(check_arg("rail_half_length", rail_half_length, low=0.0, strict_low=True))
        self.cart_penalty_weight = float(check_arg("cart_penalty_weight", cart_penalty_weight, low=0.0))
        self.init_angle_noise = float(check_arg("init_angle_noise", init_angle_noise, low=0.0, high=np.pi))
        self.init_vel_noise = float(check_arg("init_vel_noise", init_vel_noise, low=0.0))
        self.motor_noise_std = float(check_arg("motor_noise_std", motor_noise_std, low=0.0, high=1.0))

    @property
    def tip_height_upright(self) -> float:
        return self.pole_length_1 + self.pole_length_2

    @property
    def max_return(self) -> float:
        """Tip height upright x horizon (eq. 5.1 at x_cart = 0, every step)."""
        return self.tip_height_upright * self.horizon

    def mjcf(self) -> str:
        l1, l2, r = self.pole_length_1, self.pole_length_2, 0.045
        rail = self.rail_half_length
        return f"""
<mujoco model="locobench_double_pendulum">
  <option timestep="{self.dt}" gravity="0 0 {-self.gravity}" integrator="Euler"/>
  <visual><global offwidth="1280" offheight="960"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1=".2 .3 .4" rgb2=".1 .15 .2" width="300" height="300"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1=".4 .6 .8" rgb2="0 0 0" width="64" height="64"/>
    <material name="grid" texture="grid" texrepeat="8 8" reflectance=".2"/>
  </asset>
  <default><geom contype="0" conaffinity="0"/></default>
  <worldbody>
    <light pos="0 -2 4" dir="0 0.4 -1"/>
    <geom name="floor" type="plane" pos="0 0 -0.6" size="{rail + 2} 3 0.1" material="grid"/>
    <geom name="rail" type="capsule" fromto="{-rail} 0 -0.08 {rail} 0 -0.08" size="0.02" rgba=".5 .5 .5 1"/>
    <camera name="track" mode="trackcom" pos="0 -3.6 0.6" xyaxes="1 0 0 0 0 1"/>
    <body name="cart" pos="0 0 0">
      <joint name="slider" type="slide" axis="1 0 0"/>
      <geom name="cart" type="box" pos="0 0 -0.08" size="0.2 0.12 0.08" mass="{self.cart_mass}" rgba=".7 .5 .3 1"/>
      <site name="pivot" pos="0 0 0" size="0.01"/>
      <body name="pole1" pos="0 0 0">
        <joint name="hinge1" type="hinge" axis="0 1 0"/>
        <geom name="pole1" type="capsule" fromto="0 0 0 0 0 {l1}" size="{r}" mass="{self.pole_mass}" rgba=".8 .3 .3 1"/>
        <body name="pole2" pos="0 0 {l1}">
          <joint name="hinge2" type="hinge" axis="0 1 0"/>
          <geom name="pole2" type="capsule" fromto="0 0 0 0 0 {l2}" size="{r}" mass="{self.pole_mass}" rgba=".3 .3 .8 1"/>
          <site name="tip" pos="0 0 {l2}" size="0.01"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="push" joint="slider" gear="{self.force_max}" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
  <sensor>
    <jointpos name="theta1" joint="hinge1"/>
    <jointpos name="theta2" joint="hinge2"/>
    <jointvel name="theta1_dot" joint="hinge1"/>
    <jointvel name="theta2_dot" joint="hinge2"/>
    <jointpos name="cart_x" joint="slider"/>
    <jointvel name="cart_v" joint="slider"/>
    <framepos name="tip_in_pivot" objtype="site" objname="tip" reftype="site" refname="pivot"/>
  </sensor>
</mujoco>
"""

    def observation(self, sensordata: np.ndarray) -> np.ndarray:
        return np.asarray(sensordata, dtype=np.float64)[..., :6].copy()

    def reward_terms(self, sensordata: np.ndarray, action: np.ndarray) -> dict[str, np.ndarray]:
        sd = np.asarray(sensordata, dtype=np.float64)
        h, x = sd[..., self._TIP_Z], sd[..., self._CART_X]
        alive = h >= 0.0
        return {"height": np.where(alive, h, 0.0),
                "cart_penalty": np.where(alive, -self.cart_penalty_weight * np.abs(x), 0.0)}

    def terminated(self, sensordata: np.ndarray) -> np.ndarray:
        sd = np.asarray(sensordata, dtype=np.float64)
        return (sd[..., self._TIP_Z] < 0.0) | (np.abs(sd[..., self._CART_X]) > self.rail_half_length)

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        a, v = self.init_angle_noise, self.init_vel_noise
        qpos = model.qpos0.copy()
        qpos[1:] += rng.uniform(-a, a, size=2)  # hinge1, hinge2; cart stays at x = 0
        data.qpos[:] = qpos
        data.qvel[:] = rng.uniform(-v, v, size=model.nv)
        mujoco.mj_forward(model, data)

    def ctrl_from_action(self, action: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(self.act_dim), -1.0, 1.0)
        return a + rng.normal(0.0, self.motor_noise_std, size=self.act_dim)
