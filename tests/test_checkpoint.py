"""Mid-run checkpoints: a run killed at a random point resumes to the numbers of an uninterrupted run."""
from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from algorithms.base import Budget, RunLog
from algorithms.checkpoint import FILENAME, Checkpoint
from bench.run import runner, store
from bench.run.merge import fingerprint

ROOT = Path(__file__).resolve().parents[1]

EXPERIMENT = """
name: ckpt-test
tasks: [thesis/walker2d]
methods:
  - method: tests.plugins.resumable:METHOD
    label: resumable
    config: {{step: 0.3}}
seeds: [3]
profiles:
  smoke:
    budget: {{env_steps: {steps}, eval_every: 1000, eval_episodes: 1, checkpoint_every: {every}}}
"""


def _experiment(tmp_path: Path, steps: int = 12000, every: int = 1500) -> Path:
    p = tmp_path / "ckpt-test.yaml"
    p.write_text(EXPERIMENT.format(steps=steps, every=every))
    return p


def _run_dir(results: Path, exp: Path) -> Path:
    (spec,) = runner.expand(exp, "smoke")
    return store.run_dir(results, spec.experiment, spec.profile, spec.run_id)


def test_checkpoint_saves_at_the_first_boundary_after_every_interval(tmp_path):
    budget = Budget(env_steps=1000)
    log = RunLog(budget)
    writes = []
    ck = Checkpoint(tmp_path / FILENAME, 100, run_id="r",
                    write=lambda p, b: (writes.append(budget.meter.count), store.atomic_write_bytes(p, b)))
    log.checkpoint = ck.attach(log)
    for step in (40, 40, 40, 90, 5, 300):   # boundaries at 40, 80, 120, 210, 215, 515
        budget.meter.add(step)
        ck.offer(lambda: {"at": budget.meter.count})
    assert writes == [120, 210, 515]
    log.scalars(x=1.0)
    again = RunLog(Budget(env_steps=1000))
    ck2 = Checkpoint(tmp_path / FILENAME, 100, run_id="r", write=store.atomic_write_bytes).attach(again)
    assert ck2.restore() == {"at": 515}
    assert again.budget.meter.count == 515 and ck2.resumed_at == 515
    assert not ck2.due()   # the next save is due at 600
    other = Checkpoint(tmp_path / FILENAME, 100, run_id="another run", write=store.atomic_write_bytes)
    assert other.attach(RunLog(Budget(env_steps=1000))).restore() is None   # never another run's state


def test_checkpoint_every_is_refused_when_not_positive():
    with pytest.raises(ValueError, match="checkpoint_every"):
        Checkpoint("x", 0, write=store.atomic_write_bytes)


def test_checkpoint_every_is_not_in_the_run_id(tmp_path):
    a = runner.expand(_experiment(tmp_path, every=1500), "smoke")[0]
    b = runner.expand(_experiment(tmp_path, every=3000), "smoke")[0]
    assert a.run_id == b.run_id and (a.checkpoint_every, b.checkpoint_every) == (1500, 3000)


def test_default_interval_comes_from_the_committed_rates(tmp_path):
    from bench.run import plan

    exp = tmp_path / "e.yaml"
    exp.write_text(EXPERIMENT.format(steps=12000, every=1).replace(", checkpoint_every: 1", "")
                   .replace("tests.plugins.resumable:METHOD", "ea").replace("label: resumable", "label: ea")
                   .replace("config: {step: 0.3}", "config: {}"))
    (spec,) = runner.expand(exp, "smoke")
    rate = plan.load_rates().rate("thesis/walker2d", "ea")
    assert spec.checkpoint_every == int(rate * runner.CHECKPOINT_WORK_S)


def kill_after_marks(p: subprocess.Popen, mark: Path, want: int, delay: float, timeout: float = 240.0) -> None:
    """SIGKILL ``p``'s whole process group ``delay`` seconds after ``mark`` holds ``want`` lines (one per
    checkpoint saved by the resumable methods' marker); fails if ``p`` ended first."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and p.poll() is None:
        if mark.exists() and len(mark.read_text().split()) >= want:
            time.sleep(delay)
            break
        time.sleep(0.005)
    assert p.poll() is None, "the run ended before it could be killed: " + p.stderr.read().decode()[-2000:]
    os.killpg(p.pid, signal.SIGKILL)
    p.wait(timeout=30)


def _run(exp: Path, results: Path, env: dict) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "bench.cli", "run", str(exp), "--profile", "smoke", "--results", str(results),
           "--jobs", "1", "--no-progress"]
    return subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)


@pytest.mark.slow
def test_a_run_killed_at_a_random_point_resumes_to_identical_numbers(tmp_path):
    """SIGKILL to the whole runner (driver and worker) after a random number of checkpoints and a random
    delay; the same command again resumes and ends with the uninterrupted run's tables and weights."""
    exp = _experiment(tmp_path)
    env = dict(os.environ, PYTHONPATH=str(ROOT), MUJOCO_GL="egl")
    ref = _run(exp, tmp_path / "ref", env)
    assert ref.wait(timeout=300) == 0, ref.stderr.read().decode()
    rng = random.Random(os.getpid())
    mark = tmp_path / "mark"
    env_k = dict(env, LOCOBENCH_TEST_MARK=str(mark))
    p = _run(exp, tmp_path / "killed", env_k)
    kill_after_marks(p, mark, rng.randint(1, 4), rng.uniform(0.0, 0.05))
    rd = _run_dir(tmp_path / "killed", exp)
    assert (rd / FILENAME).is_file() and store.read_state(rd) == "pending"
    resumed = _run(exp, tmp_path / "killed", env)
    assert resumed.wait(timeout=300) == 0, resumed.stderr.read().decode()
    ref_rd = _run_dir(tmp_path / "ref", exp)
    assert store.read_state(rd) == "done" and not (rd / FILENAME).exists()
    assert fingerprint(rd) == fingerprint(ref_rd)
    import json
    prov = json.loads((rd / "provenance.json").read_text())
    assert prov["checkpoint"]["resumed_at_env_steps"] > 0
    a, b = np.load(rd / "policy.npz"), np.load(ref_rd / "policy.npz")
    assert all(np.array_equal(a[k], b[k]) for k in a.files)


REAL = """
name: ckpt-{method}
tasks: [thesis/walker2d]
methods:
  - method: {method}
    config: {config}
seeds: [1]
profiles:
  smoke:
    budget: {{env_steps: {steps}, eval_every: 4000, eval_episodes: 1, checkpoint_every: {every}}}
"""
#: method -> (config, env steps, checkpoint interval): several checkpoints in a run of a few seconds
REAL_RUNS = {"ea": ("{population: 48, lockstep_batch: 16}", 40000, 4000),
             "ppo": ("{traj_per_batch: 8}", 24000, 3000)}


@pytest.mark.parametrize("method", sorted(REAL_RUNS))
def test_a_real_method_killed_after_a_random_checkpoint_resumes_to_identical_numbers(tmp_path, method):
    """The EA (between generations) and PPO (between iterations): SIGKILL to the runner after a random number
    of checkpoint writes and a random delay; the same command again ends with the uninterrupted record."""
    config, steps, every = REAL_RUNS[method]
    exp = tmp_path / f"ckpt-{method}.yaml"
    exp.write_text(REAL.format(method=method, config=config, steps=steps, every=every))
    env = dict(os.environ, PYTHONPATH=str(ROOT), MUJOCO_GL="egl")
    # the uninterrupted reference through the runner in this process (a worker process of the local backend,
    # as the CLI's), which spares a CLI start-up
    assert runner.run_matrix(exp, "smoke", results=tmp_path / "ref", backend="local", jobs=1, progress=False).ok
    rd = _run_dir(tmp_path / "killed", exp)
    kill_after_checkpoints(_run(exp, tmp_path / "killed", env), rd / FILENAME, random.Random(os.getpid()))
    resumed = _run(exp, tmp_path / "killed", env)
    assert resumed.wait(timeout=300) == 0, resumed.stderr.read().decode()
    assert fingerprint(rd) == fingerprint(_run_dir(tmp_path / "ref", exp))
    import json
    assert json.loads((rd / "provenance.json").read_text())["checkpoint"]["resumed_at_env_steps"] > 0


def kill_after_checkpoints(p: subprocess.Popen, path: Path, rng: random.Random) -> None:
    """SIGKILL ``p``'s process group a random 0-50 ms after its 1st or 2nd checkpoint save to ``path``; the
    checkpoint is left and the run's record still pending."""
    _wait_for_checkpoints(path, p, rng.randint(1, 2))
    time.sleep(rng.uniform(0.0, 0.05))
    assert p.poll() is None, "the run ended before it could be killed"
    os.killpg(p.pid, signal.SIGKILL)
    p.wait(timeout=30)
    assert path.is_file() and store.read_state(path.parent) == "pending"


def _wait_for_checkpoints(path: Path, p: subprocess.Popen, n: int, timeout: float = 240.0) -> None:
    """Until ``path`` has been written ``n`` times (each save replaces it: a new inode)."""
    seen: set[int] = set()
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and p.poll() is None and len(seen) < n:
        try:
            seen.add(path.stat().st_ino)
        except FileNotFoundError:
            pass
        time.sleep(0.002)


def test_a_checkpoint_written_by_other_code_is_not_resumed(tmp_path):
    """A run rerun after a code change (say, a fix of what made it fail) starts over instead of continuing
    from state the old code wrote; the reason is in the summary provenance records."""
    budget = Budget(env_steps=1000)
    log = RunLog(budget)
    ck = Checkpoint(tmp_path / FILENAME, 100, run_id="r", write=store.atomic_write_bytes, code="old").attach(log)
    budget.meter.add(150)
    ck.save({"at": 150})
    later = Checkpoint(tmp_path / FILENAME, 100, run_id="r", write=store.atomic_write_bytes, code="new")
    fresh = RunLog(Budget(env_steps=1000))
    assert later.attach(fresh).restore() is None and fresh.budget.meter.count == 0
    assert "old" in later.summary()["checkpoint_ignored"]
    same = Checkpoint(tmp_path / FILENAME, 100, run_id="r", write=store.atomic_write_bytes, code="old")
    assert same.attach(RunLog(Budget(env_steps=1000))).restore() == {"at": 150}
