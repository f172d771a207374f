"""SB3 baselines' mid-run checkpoints: a run stopped after a checkpoint resumes to the uninterrupted numbers.

Each SB3 method is stopped right after its first checkpoint write (as a kill there would), mid-episode
(SB3 does not reset its envs at a boundary), and trained again on the same checkpoint file; its curve,
scalars, meter and final policy arrays must equal an uninterrupted run's bit for bit. A runner-level test
SIGKILLs a `locobench run` of sb3_ppo after its first checkpoint and resumes it to the same fingerprint.
"""
from __future__ import annotations

import json
import os
import pickle
import random
from pathlib import Path

import numpy as np
import pytest

from algorithms.base import EVAL_SEED_BASE, Budget, RunLog, evaluate_policy
from algorithms.checkpoint import FILENAME, Checkpoint
from algorithms.registry import get_method
from tasks.registry import get_task

ROOT = Path(__file__).resolve().parents[1]
TASK = "thesis/walker2d"
#: method -> (config, env steps, checkpoint interval): small nets and buffers, a few checkpoints per run
SMALL = {
    "sb3_ppo": ({"n_steps": 128, "batch_size": 64, "n_epochs": 2, "net_arch": [16]}, 1024, 300),
    "sb3_sac": ({"learning_starts": 100, "batch_size": 32, "net_arch": [16], "buffer_size": 500, "train_freq": 2},
                480, 150),
    "sb3_td3": ({"learning_starts": 100, "batch_size": 32, "net_arch": [16], "buffer_size": 500, "n_envs": 2,
                 "subprocess_envs": False}, 400, 150),   # two envs: VecEnv buffers, vectorized action noise
}


class _Stopped(Exception):
    """Stands for a kill right after a checkpoint was written."""


def _checkpoint(path: Path, every: int, stop_after: int | None = None) -> Checkpoint:
    from bench.run import store

    saves: list[int] = []

    def write(p: Path, data: bytes) -> None:
        store.atomic_write_bytes(p, data)
        saves.append(len(data))
        if stop_after is not None and len(saves) >= stop_after:
            raise _Stopped(f"after checkpoint {len(saves)}")
    return Checkpoint(path, every, run_id="sb3-test", write=write)


def _run(name: str, ck: Checkpoint | None = None, seed: int = 4, task_name: str = TASK) -> tuple[dict, Budget]:
    """One run of ``name`` on its small config; its record without the wall-clock columns."""
    cfg, steps, _ = SMALL[name]
    task, method = get_task(task_name), get_method(name)
    b = Budget(env_steps=steps, eval_every=150, eval_episodes=1).bind(lambda s: task.make_env(s))
    log = RunLog(b, evaluator=lambda p: evaluate_policy(lambda s: task.make_env(s), p, [EVAL_SEED_BASE + seed]))
    if ck is not None:
        log.checkpoint = ck.attach(log)
    pol = method.train(task, b, seed, method.resolve_config(task, cfg), log)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]
    return {"curve": strip(log.curve), "scalars": strip(log.scalar_rows), "steps": b.meter.count,
            "arrays": pol.to_arrays()}, b


def _same(a: dict, b: dict) -> bool:
    arrays = a["arrays"].keys() == b["arrays"].keys() and all(
        np.array_equal(a["arrays"][k], b["arrays"][k]) for k in a["arrays"])
    return arrays and all(a[k] == b[k] for k in ("curve", "scalars", "steps"))


@pytest.mark.parametrize("name", sorted(SMALL))
def test_an_sb3_run_stopped_after_a_checkpoint_resumes_to_the_uninterrupted_numbers(tmp_path, name):
    assert get_method(name).checkpoints
    ref, _ = _run(name)
    path = tmp_path / FILENAME
    every = SMALL[name][2]
    with pytest.raises(_Stopped):
        _run(name, _checkpoint(path, every, stop_after=1))
    saved = pickle.loads(path.read_bytes())["method"]
    body_env = saved["venv"]["envs"][0][-1]
    assert body_env["_steps"] == ("plain", body_env["_steps"][1]) and body_env["_steps"][1] > 0   # mid-episode
    assert 0 < saved["model"]["attrs"]["num_timesteps"] < SMALL[name][1]
    if name != "sb3_ppo":
        n_envs = SMALL[name][0].get("n_envs", 1)
        assert saved["model"]["replay"]["pos"] * n_envs == saved["model"]["attrs"]["num_timesteps"]
    ck = _checkpoint(path, every)
    resumed, b = _run(name, ck)
    assert ck.resumed_at == saved["model"]["attrs"]["num_timesteps"] and ck.saves >= 1
    assert _same(resumed, ref)


def test_a_reference_task_resumes_to_the_uninterrupted_numbers(tmp_path):
    """A Gymnasium MuJoCo env (``gym/...``: TimeLimit, MujocoEnv with ``mj_step``) is captured the same way."""
    task = "gym/InvertedDoublePendulum-v5"
    ref, _ = _run("sb3_td3", task_name=task)
    path = tmp_path / FILENAME
    with pytest.raises(_Stopped):
        _run("sb3_td3", _checkpoint(path, 150, stop_after=1), task_name=task)
    ck = _checkpoint(path, 150)
    resumed, _ = _run("sb3_td3", ck, task_name=task)
    assert ck.resumed_at is not None and ck.resumed_at > 0 and _same(resumed, ref)


def test_an_uninterrupted_run_with_checkpoints_on_has_the_same_numbers(tmp_path):
    """Saving does not touch what the run computes (no RNG drawn, nothing reset)."""
    ref, _ = _run("sb3_ppo")
    ck = _checkpoint(tmp_path / FILENAME, 100)
    with_saves, _ = _run("sb3_ppo", ck)
    assert ck.saves >= 4 and _same(with_saves, ref)


def test_envs_in_subprocesses_save_no_checkpoint_and_say_why(tmp_path):
    """SubprocVecEnv envs' state lives in other processes: such a run checkpoints nothing (provenance's
    ``checkpoint_unsupported`` says why) rather than resume to other numbers."""
    task, method = get_task(TASK), get_method("sb3_ppo")
    b = Budget(env_steps=256, eval_every=10_000, eval_episodes=1).bind(lambda s: task.make_env(s))
    log = RunLog(b, evaluator=lambda p: evaluate_policy(lambda s: task.make_env(s), p, [EVAL_SEED_BASE]))
    ck = _checkpoint(tmp_path / FILENAME, 64)
    log.checkpoint = ck.attach(log)
    cfg = {**SMALL["sb3_ppo"][0], "n_steps": 64, "n_envs": 2, "subprocess_envs": True}
    method.train(task, b, 0, method.resolve_config(task, cfg), log)
    assert ck.saves == 0 and not (tmp_path / FILENAME).exists()
    assert "SubprocVecEnv" in ck.summary()["checkpoint_unsupported"]


EXPERIMENT = """
name: ckpt-sb3
tasks: [thesis/walker2d]
methods:
  - method: sb3_ppo
    config: {n_steps: 256, batch_size: 64, n_epochs: 4}
seeds: [2]
profiles:
  smoke:
    budget: {env_steps: 6144, eval_every: 2048, eval_episodes: 1, checkpoint_every: 1000}
"""


@pytest.mark.slow
def test_an_sb3_run_of_the_cli_killed_after_a_checkpoint_resumes_to_the_same_fingerprint(tmp_path):
    """`locobench run` of sb3_ppo on walker2d, SIGKILLed (driver and worker) a random moment after a random
    one of its first checkpoints: the same command again resumes there and ends with the uninterrupted
    run's fingerprint and weights."""
    from bench.run import runner, store
    from bench.run.merge import fingerprint
    from tests.test_checkpoint import _run as cli, kill_after_checkpoints

    exp = tmp_path / "ckpt-sb3.yaml"
    exp.write_text(EXPERIMENT)
    env = dict(os.environ, PYTHONPATH=str(ROOT), MUJOCO_GL="egl")
    (spec,) = runner.expand(exp, "smoke")
    rd, ref_rd = (store.run_dir(tmp_path / r, spec.experiment, spec.profile, spec.run_id) for r in ("killed", "ref"))
    ref = cli(exp, tmp_path / "ref", env)
    assert ref.wait(timeout=300) == 0, ref.stderr.read().decode()
    kill_after_checkpoints(cli(exp, tmp_path / "killed", env), rd / FILENAME, random.Random(os.getpid()))
    resumed = cli(exp, tmp_path / "killed", env)
    assert resumed.wait(timeout=300) == 0, resumed.stderr.read().decode()
    assert store.read_state(rd) == "done" and not (rd / FILENAME).exists()
    assert fingerprint(rd) == fingerprint(ref_rd)
    assert json.loads((rd / "provenance.json").read_text())["checkpoint"]["resumed_at_env_steps"] > 0
    a, b = np.load(rd / "policy.npz"), np.load(ref_rd / "policy.npz")
    assert a.files == b.files and all(np.array_equal(a[k], b[k]) for k in a.files)
