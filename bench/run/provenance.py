"""Where and with what a run was computed: versions, git state, host, CPU, timings."""
from __future__ import annotations

import datetime as _dt
import functools
import os
import platform
import resource
import socket
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
#: distribution name -> reported key
PACKAGES = {"numpy": "numpy", "mujoco": "mujoco", "gymnasium": "gymnasium", "dm-control": "dm_control",
            "torch": "torch", "stable-baselines3": "stable_baselines3", "pandas": "pandas",
            "pyarrow": "pyarrow", "ray": "ray", "locobench": "locobench"}


def package_version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


@functools.lru_cache(maxsize=1)
def locobench_version() -> str:
    """The installed distribution's version, else the one in pyproject.toml."""
    v = package_version("locobench")
    if v:
        return v
    try:
        import tomllib
    except ImportError:  # Python 3.10 has no tomllib: the version is unknown
        return "unknown"
    try:
        return tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]
    except (OSError, KeyError, tomllib.TOMLDecodeError):  # not installed and no readable pyproject.toml
        return "unknown"


@functools.lru_cache(maxsize=1)
def mujoco_version() -> str:
    try:
        import mujoco

        return str(mujoco.__version__)
    except (ImportError, AttributeError):  # not importable here: the installed distribution's metadata
        return package_version("mujoco") or "unknown"


@functools.lru_cache(maxsize=1)
def lock_drift() -> list[dict[str, str | None]]:
    """Installed packages that differ from requirements.lock (bench/run/envlock.py); [] when it matches."""
    from bench.run import envlock

    return envlock.drift()


def packages() -> dict[str, str | None]:
    return {key: package_version(dist) for dist, key in PACKAGES.items()}


@functools.lru_cache(maxsize=1)
def git_state() -> dict[str, Any]:
    """``{"commit": sha or None, "dirty": bool or None}`` of the locobench checkout."""
    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()
    try:
        commit = git("rev-parse", "HEAD")
    except (OSError, subprocess.SubprocessError):  # no git, or not a checkout: recorded as unknown (None)
        commit = None
    try:
        dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.SubprocessError):
        dirty = None
    return {"commit": commit, "dirty": dirty}


@functools.lru_cache(maxsize=1)
def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def host() -> dict[str, Any]:
    return {"hostname": socket.gethostname(), "platform": platform.platform(), "cpu": cpu_model(),
            "cpu_count": os.cpu_count(), "pid": os.getpid()}


def now_iso() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _cpu_seconds() -> float:
    s = resource.getrusage(resource.RUSAGE_SELF)
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


class Clock:
    """Start/end ISO times plus wall and CPU seconds (own + reaped children) of one run."""

    def __init__(self) -> None:
        self.start_iso = now_iso()
        self._wall0, self._cpu0 = time.monotonic(), _cpu_seconds()
        self.end_iso: str | None = None
        self.wall_s = self.cpu_s = 0.0

    def stop(self) -> "Clock":
        self.end_iso = now_iso()
        self.wall_s = time.monotonic() - self._wall0
        self.cpu_s = _cpu_seconds() - self._cpu0
        return self


def collect(clock: Clock, env_steps: int) -> dict[str, Any]:
    """The ``provenance.json`` record of a finished (or failed) run."""
    return {
        "python": sys.version.split()[0],
        "packages": packages(),
        "lock_drift": lock_drift(),
        "git": git_state(),
        "host": host(),
        "start": clock.start_iso,
        "end": clock.end_iso,
        "wall_s": clock.wall_s,
        "cpu_s": clock.cpu_s,
        "env_steps": int(env_steps),
        "steps_per_s": (env_steps / clock.wall_s) if clock.wall_s > 0 else None,
        "env": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "MUJOCO_GL",
                                              "LOCOBENCH_JOBS")},
    }
