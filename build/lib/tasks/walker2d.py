"""Planar biped, "walker2d" (thesis section 5.2, eq. 5.2). The MJCF is locobench's own."""
from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar

import mujoco
import numpy as np

from tasks.base import SCENE_ASSETS, Body, check_arg, mjcf_closing

_LEGS = ("right", "left")
_JOINTS = ("hip", "knee", "ankle")


class Walker2d(Body):
    """A torso on two thigh+shank legs with large feet (heel and toe), squashed into the x-z plane.

    Model (locobench's own MJCF). Root: slide x, slide z, hinge y (``rootx``,
    ``rootz`` with ``ref`` = standing height so its jointpos *is* the torso
    height, ``rooty`` = pitch). Torso capsule 0.4 m, thigh 0.45 m, shank 0.5 m,
    foot = a heel capsule and a toe capsule (0.06 m radius), one per leg. Joint
    ranges are human-like (degrees, positive = flexion forward of the thigh /
    dorsiflexion): hip [-30, 120], knee [-150, 0], ankle [-45, 30]. Every body
    geom has contype 1 / conaffinity 0 and the floor 0 / 1, so the legs pass
    through each other and touch only the floor. Six torque motors, ctrlrange
    [-1, 1], gears: hips and knees ``gear_hip_knee`` (100), ankles
    ``gear_ankle`` (50). Timestep 0.005 s, horizon 2000.

    Observation (21, all MJCF sensors): ``joint_positions`` (6: right hip, knee,
    ankle, left hip, knee, ankle), ``joint_velocities`` (6), ``torso_height``
    (z of the torso frame), ``torso_velocity`` (vx, vz), ``torso_pitch``,
    ``torso_pitch_rate``, ``touch`` (4: right heel, right toe, left heel, left
    toe; 1.0 where the site's touch force > ``touch_threshold`` (1 N), else 0.0).
    Touch is an acceleration-stage sensor: it reflects the contacts of the
    pre-integration state (see :mod:`tasks.base`).

    Reward (eq. 5.2): ``forward`` = v_x, ``ctrl_cost`` = -ctrl_cost_weight *
    sum(a^2) (1e-5), ``alive`` = alive_bonus (0.001).

    Termination ("fallen", thresholds chosen): torso height < ``fall_height``
    (0.8 m; standing 1.25 m) or |pitch| > ``max_pitch`` (1.0 rad).

    Reset: qpos0 + U[-reset_noise_scale, reset_noise_scale] on every qpos, and
    U[-reset_noise_scale, reset_noise_scale] on every qvel (5e-3).

    Version History:
        * v0: initial version.
    """

    domain: ClassVar[str] = "walker2d"
    task: ClassVar[str] = "run"
    gym_id: ClassVar[str] = "locobench/Walker2d-v0"
    harness_name: ClassVar[str] = "thesis/walker2d"
    dt: ClassVar[float] = 0.005
    horizon: ClassVar[int] = 2000
    obs_groups: ClassVar[tuple[tuple[str, int], ...]] = (
        ("joint_positions", 6), ("joint_velocities", 6), ("torso_height", 1), ("torso_velocity", 2),
        ("torso_pitch", 1), ("torso_pitch_rate", 1), ("touch", 4))
    act_dim: ClassVar[int] = 6
    layers: ClassVar[tuple[int, ...]] = (21, 64, 32, 32, 6)  # Table B.2
    version: ClassVar[int] = 0

    #: Standing height of the torso frame (hip at 1.05 m, feet on the floor).
    STAND_HEIGHT: ClassVar[float] = 1.25
    _Z, _VX, _PITCH, _TOUCH = 12, 13, 15, slice(17, 21)

    def __init__(self, *, ctrl_cost_weight: float = 1e-5, alive_bonus: float = 0.001,
                 fall_height: float = 0.8, max_pitch: float = 1.0, touch_threshold: float = 1.0,
                 reset_noise_scale: float = 5e-3, gear_hip_knee: float = 100.0, gear_ankle: float = 50.0):
        self.ctrl_cost_weight = float(check_arg("ctrl_cost_weight", ctrl_cost_weight, low=0.0))
        self.alive_bonus = float(check_arg("alive_bonus", alive_bonus, low=-1.0, high=1.0))
        self.fall_height = float(check_arg("fall_height", fall_height, low=0.0, high=self.STAND_HEIGHT))
        self.max_pitch = float(check_arg("max_pitch", max_pitch, low=0.0, high=np.pi, strict_low=True))
        self.touch_threshold = float(check_arg("touch_threshold", touch_threshold, low=0.0))
        self.reset_noise_scale = float(check_arg("reset_noise_scale", reset_noise_scale, low=0.0, high=1.0))
        self.gear_hip_knee = float(check_arg("gear_hip_knee", gear_hip_knee, low=0.0, strict_low=True))
        self.gear_ankle = float(check_arg("gear_ankle", gear_ankle, low=0.0, strict_low=True))

    def _leg(self, side: str, y: float, rgba: str) -> str:
        return f"""
      <body name="{side}_thigh" pos="0 {y} -0.2">
        <joint name="{side}_hip" axis="0 -1 0" range="-30 120"/>
        <geom name="{side}_thigh" fromto="0 0 0 0 0 -0.45" size="0.05" rgba="{rgba}"/>
        <body name="{side}_shank" pos="0 0 -0.45">
          <joint name="{side}_knee" axis="0 -1 0" range="-150 0"/>
          <geom name="{side}_shank" fromto="0 0 0 0 0 -0.5" size="0.04" rgba="{rgba}"/>
          <body name="{side}_foot" pos="0 0 -0.5">
            <joint name="{side}_ankle" axis="0 -1 0" range="-45 30"/>
            <geom name="{side}_heel" fromto="-0.08 0 -0.04 0.0 0 -0.04" size="0.06" rgba="{rgba}"/>
            <geom name="{side}_toe" fromto="0.06 0 -0.04 0.18 0 -0.04" size="0.06" rgba="{rgba}"/>
            <site name="{side}_heel" type="box" pos="-0.06 0 -0.04" size="0.09 0.07 0.075" rgba="0 0 0 0"/>
            <site name="{side}_toe" type="box" pos="0.14 0 -0.04" size="0.11 0.07 0.075" rgba="0 0 0 0"/>
          </body>
        </body>
      </body>"""

    def mjcf(self) -> str:
        joints = [f"{s}_{j}" for s in _LEGS for j in _JOINTS]
        gears = {"hip": self.gear_hip_knee, "knee": self.gear_hip_knee, "ankle": self.gear_ankle}
        motors = "\n".join(f'    <motor name="{j}" joint="{j}" gear="{gears[j.split("_")[1]]}"/>' for j in joints)
        pos = "\n".join(f'    <jointpos name="{j}_pos" joint="{j}"/>' for j in joints)
        vel = "\n".join(f'    <jointvel name="{j}_vel" joint="{j}"/>' for j in joints)
        touch = "\n".join(f'    <touch name="{s}_{p}_touch" site="{s}_{p}"/>' for s in _LEGS for p in ("heel", "toe"))
        sensors = "\n".join([pos, vel,
                             '    <jointpos name="torso_z" joint="rootz"/>',
                             '    <jointvel name="torso_vx" joint="rootx"/>',
                             '    <jointvel name="torso_vz" joint="rootz"/>',
                             '    <jointpos name="torso_pitch" joint="rooty"/>',
                             '    <jointvel name="torso_pitch_rate" joint="rooty"/>', touch])
        return f"""
<mujoco model="locobench_walker2d">
  <option timestep="{self.dt}" integrator="Euler"/>
{SCENE_ASSETS}
  <default>
    <joint type="hinge" limited="true" armature="0.01" damping="0.1"/>
    <geom type="capsule" contype="1" conaffinity="0" condim="3" friction="0.9 0.1 0.1" density="1000"/>
    <motor ctrllimited="true" ctrlrange="-1 1"/>
  </default>
  <worldbody>
    <light pos="0 -3 4" dir="0 0.6 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.1" contype="0" conaffinity="1" material="grid"/>
    <body name="torso" pos="0 0 {self.STAND_HEIGHT}">
      <camera name="track" mode="trackcom" pos="0 -3.5 -0.3" xyaxes="1 0 0 0 0 1"/>
      <joint name="rootx" type="slide" axis="1 0 0" limited="false" armature="0" damping="0"/>
      <joint name="rootz" type="slide" axis="0 0 1" ref="{self.STAND_HEIGHT}" limited="false" armature="0" damping="0"/>
      <joint name="rooty" type="hinge" axis="0 -1 0" limited="false" armature="0" damping="0"/>
      <geom name="torso" fromto="0 0 -0.2 0 0 0.2" size="0.07" rgba=".8 .6 .4 1"/>{self._leg("right", -0.03, ".7 .3 .3 1")}{self._leg("left", 0.03, ".3 .3 .7 1")}
    </body>
{mjcf_closing(motors, sensors)}"""

    def observation(self, sensordata: np.ndarray) -> np.ndarray:
        obs = np.array(np.asarray(sensordata)[..., :21], dtype=np.float64)  # a copy; touch becomes 1.0 / 0.0
        touch = obs[..., self._TOUCH]
        np.greater(touch, self.touch_threshold, out=touch)
        return obs

    def reward_terms(self, sensordata: np.ndarray, action: np.ndarray) -> dict[str, np.ndarray]:
        sd = np.asarray(sensordata, dtype=np.float64)
        a = np.asarray(action, dtype=np.float64)
        vx = sd[..., self._VX]
        return {"forward": vx,
                "ctrl_cost": -self.ctrl_cost_weight * np.sum(np.square(a), axis=-1),
                "alive": np.full(np.shape(vx), self.alive_bonus)}

    def reward(self, sensordata: np.ndarray, action: np.ndarray) -> np.ndarray:
        """``sum(reward_terms(...).values())`` bit for bit (the tests check it), without the dict:
        the EA's lockstep loop calls this once per control step."""
        sd = np.asarray(sensordata, dtype=np.float64)
        r = sd[..., self._VX] + -self.ctrl_cost_weight * np.sum(np.square(np.asarray(action, dtype=np.float64)), axis=-1)
        r += self.alive_bonus
        return r

    def lockstep_plan(self, sensordata: np.ndarray, action: np.ndarray,
                      obs_out: np.ndarray) -> Callable[[], tuple[np.ndarray, np.ndarray]]:
        """:meth:`Body.lockstep_plan` in 11 ufunc calls on views and buffers made once (same values, bit
        for bit, as :meth:`observation`, :meth:`reward` and :meth:`terminated`)."""
        sd, n = sensordata, len(sensordata)
        src, touch, touch_out = sd[:, :21], sd[:, self._TOUCH], obs_out[:, self._TOUCH]
        vx, z, pitch = sd[:, self._VX], sd[:, self._Z], sd[:, self._PITCH]
        sq, r, tmp = np.empty(np.shape(action)), np.empty(n), np.empty(n)
        term, tilted = np.empty(n, dtype=bool), np.empty(n, dtype=bool)
        w, alive, thr = -self.ctrl_cost_weight, self.alive_bonus, self.touch_threshold
        fall, max_pitch = self.fall_height, self.max_pitch

        def run() -> tuple[np.ndarray, np.ndarray]:
            np.copyto(obs_out, src)
            np.greater(touch, thr, out=touch_out)
            np.add.reduce(np.square(action, out=sq), axis=1, out=r)  # = np.sum(..., axis=-1)
            np.multiply(r, w, out=r)
            np.add(r, vx, out=r)
            np.add(r, alive, out=r)
            np.less(z, fall, out=term)
            np.greater(np.abs(pitch, out=tmp), max_pitch, out=tilted)
            return r, np.logical_or(term, tilted, out=term)
        return run

    def terminated(self, sensordata: np.ndarray) -> np.ndarray:
        sd = np.asarray(sensordata, dtype=np.float64)
        return (sd[..., self._Z] < self.fall_height) | (np.abs(sd[..., self._PITCH]) > self.max_pitch)

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        s = self.reset_noise_scale
        data.qpos[:] = model.qpos0 + rng.uniform(-s, s, size=model.nq)
        data.qvel[:] = rng.uniform(-s, s, size=model.nv)
        mujoco.mj_forward(model, data)
