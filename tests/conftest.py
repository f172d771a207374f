"""Offscreen rendering needs its GL backend chosen before mujoco is first imported by any test module."""
import os

os.environ.setdefault("MUJOCO_GL", "egl")
