"""The hybrid's candidates as parallel Ray tasks (algorithms/hybrid_ray.py): the serial run's record bit for bit
(curve rows with their env_steps and ppo_steps, scalars, candidates and validation rows, the main curve, the
returned and the candidates' policies, the meter), wall-clock columns aside; and the serial path where the
parallel one could not give those numbers."""
import dataclasses
import os
from pathlib import Path

import pytest

from algorithms import hybrid
from algorithms.base import EVAL_SEED_BASE, Budget, Layout, RunLog, evaluate_policy
from algorithms.torch_private import torch_scope
from tasks.registry import TaskSpec, get_task

ray = pytest.importorskip("ray")

ROOT = Path(__file__).resolve().parents[1]
TASK = get_task("thesis/double_pendulum")


@dataclasses.dataclass(frozen=True)
class _ShortTask(TaskSpec):
    """The double pendulum with a 400-step horizon (as tests/test_hybrid.py's), so the run stays short."""

    def make_env(self, seed=None, **kwargs):
        return super().make_env(seed, max_episode_steps=self.horizon, **kwargs)


SHORT = _ShortTask(**{**{f.name: getattr(TASK, f.name) for f in dataclasses.fields(TASK)}, "horizon": 400})
#: 3 candidates from 3 niches (merge_scale 0.5 keeps the pendulum's niches apart, as in tests/test_hybrid.py)
CFG = {"n_candidates": 3, "validation_episodes": 1, "burn_in_iterations": 1, "ea_fraction": 0.6,
       "ea": {"population": 8, "workers": 1, "merge_scale": 0.5}, "ppo": {"n_envs": 1, "traj_per_batch": 2}}
STEPS, EVAL_EVERY = 30_000, 5_000


@pytest.fixture(scope="module")
def local_ray():
    """A new local Ray instance (never a cluster already running here) of 3 CPUs whose workers import this checkout and this test module."""
    ray.init(address="local", num_cpus=3, log_to_driver=False, include_dashboard=False,
             runtime_env={"env_vars": {"PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "tests")]),
                                       "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}})
    try:
        yield
    finally:
        ray.shutdown()


def _run(layout, cfg=CFG, steps=STEPS, **budget):
    b = Budget(env_steps=steps, eval_every=EVAL_EVERY, eval_episodes=1, layout=layout, **budget)
    b.bind(lambda s: SHORT.make_env(s))
    log = RunLog(b, evaluator=lambda p: evaluate_policy(lambda s: SHORT.make_env(s), p, [EVAL_SEED_BASE]))
    with torch_scope(threads=1, seed=3):
        policy, rows = hybrid.run_hybrid(SHORT, b, 3, cfg, log)
    return policy, rows, log, b


def _record(policy, rows, log, b):
    """What the run's record holds, wall-clock columns dropped."""
    def nowall(table):
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in table]
    return {"curve": nowall(log.curve), "scalars": nowall(log.scalar_rows), "extras": log.extras,
            # seconds say when, and ppo_rollout where the rollouts ran (actors), not what
            "meta": {k: v for k, v in log.meta.items() if not k.endswith("_s") and k != "ppo_rollout"},
            "rows": rows, "meter": (b.meter.count, b.meter.closed), "policy": policy.flat.tolist(),
            "policy_meta": {k: v for k, v in policy.meta.items()},
            "candidates": {k: p.flat.tolist() for k, p in policy.extra_policies.items()},
            "state": {k: v for k, v in log.state_dict().items() if k in ("next_eval", "clock")}}


@pytest.fixture(scope="module")
def _serial_once():
    return _record(*_run(Layout()))


@pytest.fixture
def serial_record(_serial_once):
    """The serial run's record, ``_record(*_run(Layout()))``: run once per module (a few seconds), a copy
    for each test that compares with it."""
    import copy

    return copy.deepcopy(_serial_once)


@pytest.fixture
def local_ea(monkeypatch):
    """The EA phase on local processes whatever the layout (the fast tests start no Ray instance)."""
    from algorithms import ea as ea_mod

    local_eval = ea_mod.population_evaluator
    monkeypatch.setattr(ea_mod, "population_evaluator", lambda layout, *a: local_eval(Layout(), *a))


def test_candidates_on_budgets_of_their_own_replay_to_the_serial_record(local_ea, monkeypatch, serial_record):
    """The fast version (no Ray): each candidate's task run in this process on its own budget (meter at 0),
    replayed in order, gives the serial record bit for bit."""
    from algorithms import hybrid_ray

    serial = serial_record

    def in_process(run, cands, cores):
        job = hybrid_ray.make_job(run)
        for c in cands:
            yield hybrid_ray.replay(run, hybrid_ray._run_candidate(job, c), float(run.budget.elapsed()))
    monkeypatch.setattr(hybrid_ray, "run_candidates", in_process)
    replayed = _record(*_run(Layout("ray", cores=3)))
    for key in serial:
        assert replayed[key] == serial[key], key


@pytest.mark.slow
def test_parallel_candidates_give_the_serial_record_bit_for_bit(local_ray, monkeypatch, serial_record):
    from algorithms import hybrid_ray

    serial = serial_record
    assert len(serial["rows"]) == 3 and len({r["niche_id"] for r in serial["rows"]}) == 3
    calls = []
    real = hybrid_ray.run_candidates
    monkeypatch.setattr(hybrid_ray, "run_candidates", lambda *a: calls.append(a[2]) or real(*a))
    parallel = _record(*_run(Layout("ray", cores=3)))
    assert calls == [3], "the spread layout did not run the candidates as Ray tasks"
    for key in serial:
        assert parallel[key] == serial[key], key
    two = _record(*_run(Layout("ray", cores=2)))   # fewer tasks in flight than candidates: the same record
    assert two == serial


@pytest.mark.slow
def test_a_lone_candidate_spreads_its_rollouts_over_the_runs_cores_with_the_serial_record(local_ray):
    """More cores than candidates: a candidate's task spreads its PPO's rollouts over its share of them
    (here one candidate, so 2 rollout actors beside its task on the 3-CPU instance); the serial record."""
    one = {**CFG, "n_candidates": 1}
    serial = _record(*_run(Layout(), one))
    policy, rows, log, b = _run(Layout("ray", cores=3), one)   # its task and 2 rollout actors
    assert log.meta["ppo_rollout"]["actors"] == 2 and log.meta["ppo_rollout"]["spread_batches"] > 0
    parallel = _record(policy, rows, log, b)
    for key in serial:
        assert parallel[key] == serial[key], key


def test_shared_budget_and_a_wall_clock_limit_keep_the_serial_path(local_ea, monkeypatch):
    """'shared' allocations read the meter, and a wall-clock limit would cut a task where the serial run is
    not cut: both stay serial (no Ray needed)."""
    from algorithms import hybrid_ray

    def refuse(*a):
        raise AssertionError("ran the candidates in parallel")
    monkeypatch.setattr(hybrid_ray, "run_candidates", refuse)
    from algorithms import ppo_rollout_ray
    monkeypatch.setattr(ppo_rollout_ray, "spread_rows", lambda ppo, fixed: None)   # PPO's rollouts here: no Ray
    # 12k steps: P = 2400, S = 7200, R = 1600, one EA generation (3200): the candidates' phase is reached
    small = {**CFG, "n_candidates": 2}
    _run(Layout("ray", cores=2), {**small, "candidate_budget": "shared"}, steps=12_000)
    _run(Layout("ray", cores=2), small, steps=12_000, wall_s=1e6)
    _run(Layout("ray", cores=1), small, steps=12_000)   # one core: nothing to spread


# -- checkpoints: a hybrid interrupted after any of its checkpoints resumes to the uninterrupted record ---------

class _Interrupted(Exception):
    """Stands for a kill right after a checkpoint was written."""


def _checkpointed(path, every=1, after=None, mark=None):
    """A run's checkpoint on ``path``: ``after`` saves, an :class:`_Interrupted` right after the write;
    ``mark``: a line appended to that file after each save (for the SIGKILL test)."""
    from algorithms.checkpoint import Checkpoint
    from bench.run import store

    saves = []

    def write(p, data):
        store.atomic_write_bytes(p, data)
        saves.append(len(data))
        if mark is not None:
            with open(mark, "a") as f:
                f.write(f"{len(saves)}\n")
        if after is not None and len(saves) >= after:
            raise _Interrupted(f"after checkpoint {len(saves)}")
    return Checkpoint(path, every, run_id="hybrid-test", write=write)


def _run_checkpointed(ck, cfg=CFG):
    b = Budget(env_steps=STEPS, eval_every=EVAL_EVERY, eval_episodes=1)
    b.bind(lambda s: SHORT.make_env(s))
    log = RunLog(b, evaluator=lambda p: evaluate_policy(lambda s: SHORT.make_env(s), p, [EVAL_SEED_BASE]))
    log.checkpoint = ck.attach(log)
    with torch_scope(threads=1, seed=3):
        policy, rows = hybrid.run_hybrid(SHORT, b, 3, cfg, log)
    return policy, rows, log, b


def test_a_hybrid_interrupted_after_a_candidate_resumes_to_the_same_record(tmp_path, serial_record):
    """Interrupted right after the k-th checkpoint (every candidate's end is a boundary here), a fresh run on
    the same checkpoint file resumes from it and ends with the uninterrupted record."""
    import random

    assert hybrid.METHOD.checkpoints
    ref = serial_record
    for k in (random.Random(os.getpid()).randint(1, 2),):   # after the first or the second candidate
        path = tmp_path / f"ck{k}.pkl"
        with pytest.raises(_Interrupted):
            _run_checkpointed(_checkpointed(path, after=k))
        resumed_ck = _checkpointed(path)
        resumed = _record(*_run_checkpointed(resumed_ck))
        assert resumed_ck.resumed_at is not None and resumed_ck.resumed_at > 0
        assert resumed == ref, k


def test_a_hybrid_interrupted_in_its_ea_phase_resumes_through_the_ea_scope(tmp_path, serial_record):
    """The EA phase's ``run_ea`` restores and offers its generation state through ``log.checkpoint``, the scope
    'ea' of the run's checkpoint: interrupted right after the first save (a generation boundary of the EA
    phase), the resumed hybrid continues the EA phase there and ends with the uninterrupted record."""
    import pickle

    ref = serial_record
    path = tmp_path / "ck.pkl"
    with pytest.raises(_Interrupted):
        _run_checkpointed(_checkpointed(path, after=1))
    saved = pickle.loads(path.read_bytes())["method"]
    assert set(saved) >= {"ea", "ea_start"} and "g" in saved["ea"]   # saved mid-EA-phase, by run_ea itself
    assert _record(*_run_checkpointed(_checkpointed(path))) == ref


def test_a_scoped_checkpoint_stores_its_part_next_to_the_owners_state(tmp_path):
    """The hybrid's EA phase restores and offers through ``Checkpoint.scoped('ea', ...)``: its state is stored
    as {**also, 'ea': state}, and its restore gives that part once."""
    from algorithms.checkpoint import FILENAME, Checkpoint
    from bench.run import store

    b = Budget(env_steps=1000)
    log = RunLog(b)
    ck = Checkpoint(tmp_path / FILENAME, 10, run_id="r", write=store.atomic_write_bytes).attach(log)
    view = ck.scoped("ea", None, {"ea_start": 0})
    assert view.restore() is None and view.enabled
    assert not view.offer(lambda: {"generation": 0})   # the first boundary schedules the first save
    b.meter.add(20)
    assert view.offer(lambda: {"generation": 2})
    again = RunLog(Budget(env_steps=1000))
    saved = Checkpoint(tmp_path / FILENAME, 10, run_id="r", write=store.atomic_write_bytes).attach(again).restore()
    assert saved == {"ea_start": 0, "ea": {"generation": 2}} and again.budget.meter.count == 20
    part = Checkpoint().scoped("ea", saved)
    assert part.restore() == {"generation": 2} and part.restore() is None


def _main(ck_path, mark, out):
    """The SIGKILL test's run (a subprocess): the hybrid with checkpoints on ``ck_path``; its record (wall
    times dropped) pickled to ``out`` at the end."""
    import pickle

    rec = _record(*_run_checkpointed(_checkpointed(ck_path, mark=mark)))
    Path(out).write_bytes(pickle.dumps(rec))


def _start(tmp_path, name, mark=None):
    import subprocess
    import sys

    code = (f"import test_hybrid_parallel as t; t._main({str(tmp_path / 'ck.pkl')!r}, "
            f"{None if mark is None else str(mark)!r}, {str(tmp_path / name)!r})")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "tests")]), MUJOCO_GL="egl")
    return subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True)


@pytest.mark.slow
def test_a_hybrid_killed_at_a_random_point_resumes_to_identical_numbers(tmp_path, serial_record):
    """SIGKILL to a hybrid run's process after a random number of checkpoints and a random delay; the same
    run again resumes from its checkpoint and ends with the uninterrupted run's record."""
    import pickle
    import random

    from tests.test_checkpoint import kill_after_marks

    rng = random.Random(os.getpid())
    mark = tmp_path / "mark"
    p = _start(tmp_path, "killed.pkl", mark)
    kill_after_marks(p, mark, rng.randint(1, 2), rng.uniform(0.0, 0.5))
    assert (tmp_path / "ck.pkl").is_file() and not (tmp_path / "killed.pkl").exists()
    resumed = _start(tmp_path, "killed.pkl")
    assert resumed.wait(timeout=300) == 0, resumed.stderr.read().decode()
    ref = serial_record
    assert pickle.loads((tmp_path / "killed.pkl").read_bytes()) == ref


def test_the_planner_runs_each_budget_candidates_side_by_side():
    """bench.run.cluster's hybrid: the EA phase spread like the EA, then K candidates as parallel tasks
    (ceil(K / cores) waves), each a PPO run whose rollouts spread over its share of the cores; 'shared'
    candidates run one after another in one task."""
    from types import SimpleNamespace

    from bench.run.cluster import HybridModel, LayoutTable, model_run
    from bench.run.plan import RateTable

    t = "thesis/walker2d"   # horizon 2000
    lay = LayoutTable(ea_serial_share={t: 0.1}, ea_steps_per_generation={t: 1000.0}, ea_population={t: 480.0},
                      ppo_learner_share={t: 0.25}, rtt_s=0.0, bandwidth_bytes_s=1e12, actor_start_s=1.0,
                      ea_call_s=0.0, ppo_call_s=0.0)
    rates = RateTable(rates={t: {"ea": 1000.0, "ppo": 1000.0, "hybrid": 1000.0}}, machine={}, jobs=1)
    cfg = {"ea_fraction": 0.5, "n_candidates": 4, "candidate_budget": "each",
           "ea": {"population": 480, "lockstep_batch": 48}, "ppo": {"traj_per_batch": 32}}

    def spec(**over):
        return SimpleNamespace(run_id="h", task=t, label="hybrid", method="hybrid", budget={"env_steps": 2_000_000},
                               config={**cfg, **over})
    m = model_run(spec(), rates, lay)
    assert isinstance(m, HybridModel) and m.single_s == pytest.approx(2000.0)
    ea = lambda c: 100.0 + 900.0 / min(c, 10) + m.syncs * m.sync_at(min(c, 10)) + 1.0   # the EA phase: 1000 s, cap 10
    # a candidate: 250k steps, 250 s; serial its learner (25%) and its last 32 x 2000 steps (25.6% of the rest)
    serial = 250.0 * (0.25 + 0.75 * 64_000 / 250_000)
    sync = lambda c: m.candidate.syncs * m.candidate.sync_at(min(c, 32))
    cand = lambda c: 250.0 if c == 1 else serial + (250.0 - serial) / min(c, 32) + sync(c) + 1.0
    assert m.cap == 4 * (32 + 1) and m.seconds(1) == pytest.approx(2000.0)   # 4 tasks, 32 rollout actors each
    assert m.seconds(2) == pytest.approx(ea(2) + 2 * 250.0, abs=1e-3)    # 4 candidates, two at a time
    assert m.seconds(4) == pytest.approx(ea(4) + 250.0, abs=1e-3)
    assert m.seconds(64) == pytest.approx(ea(64) + cand(15), abs=1e-3)   # 4 at once, each its task + 15 actors
    assert m.seconds(1000) == m.seconds(132) == pytest.approx(ea(10) + cand(32), abs=1e-3)
    shared = model_run(spec(candidate_budget="shared"), rates, lay)
    serial = 1000.0 * (0.25 + 0.75 * 64_000 / 1_000_000)                # all four in one task: 1M steps
    assert shared.seconds(10) == pytest.approx(ea(10) + serial + (1000.0 - serial) / 9 + 1.0
                                               + shared.candidate.syncs * shared.candidate.sync_at(9), abs=1e-3)   # 1 + 9


HYBRID_EXPERIMENT = """
name: ray-hybrid
tasks: [thesis/walker2d]
methods:
  - method: hybrid
    config: {n_candidates: 2, validation_episodes: 1, burn_in_iterations: 1,
             ea: {population: 8, lockstep_batch: 8}, ppo: {traj_per_batch: 2, workers: 1}}
seeds: [2]
profiles:
  smoke:
    budget: {env_steps: 40000, eval_every: 20000, eval_episodes: 1}
"""


@pytest.mark.slow
def test_a_walker2d_hybrid_spread_through_the_runner_gives_the_local_record(local_ray, tmp_path):
    """`run --backend ray --run-cores 2` on a walker2d hybrid (its two candidates as parallel tasks): the
    record's fingerprint equals the local run's."""
    from bench.run import runner, store
    from bench.run.merge import fingerprint

    exp = tmp_path / "ray-hybrid.yaml"
    exp.write_text(HYBRID_EXPERIMENT)
    local = runner.run_matrix(exp, "smoke", results=tmp_path / "local", backend="local", jobs=1, progress=False)
    spread = runner.run_matrix(exp, "smoke", results=tmp_path / "ray", backend="ray", jobs=1, progress=False,
                               run_cores=2)
    assert set(local.states.values()) == set(spread.states.values()) == {"done"}
    (rid,) = spread.states
    rds = [store.run_dir(tmp_path / r, "ray-hybrid", "smoke", rid) for r in ("local", "ray")]
    assert fingerprint(rds[0]) == fingerprint(rds[1])


#: The CLI kill test's hybrid: population 4 (a generation's worst case 4 x 2000 steps) gives G = 2 EA generations
#: in 40k steps (S - R = 24000 - 8000), and checkpoint_every 1 saves at every boundary, however few steps the
#: walkers' falls took: 3 checkpoints, after EA generation 0 and after each of the 2 candidates (the last just
#: before the run ends; measured here under load: at 21, 26 and 31 s of a 33 s command).
CKPT_EXPERIMENT = HYBRID_EXPERIMENT.replace("population: 8,", "population: 4,").replace(
    "eval_episodes: 1}", "eval_episodes: 1, checkpoint_every: 1}")
CKPT_SAVES = 3


def _kill_after_checkpoint(p, path, want, delay, timeout=300.0):
    """SIGKILL ``p``'s process group ``delay`` seconds after the checkpoint file ``path`` was written ``want``
    times (each save replaces it atomically: a new (inode, mtime) each time); fails if ``p`` ended first."""
    import signal
    import time

    def stamp():
        try:
            st = path.stat()
        except FileNotFoundError:
            return None
        return st.st_ino, st.st_mtime_ns, st.st_size

    seen, last = 0, None
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and p.poll() is None and seen < want:
        now = stamp()
        if now is not None and now != last:
            seen, last = seen + 1, now
        time.sleep(0.002)
    time.sleep(delay)
    assert p.poll() is None, "the run ended before it could be killed: " + p.stderr.read().decode()[-2000:]
    os.killpg(p.pid, signal.SIGKILL)
    p.wait(timeout=30)


@pytest.mark.slow
def test_a_hybrid_run_of_the_cli_killed_after_a_checkpoint_resumes_to_the_same_fingerprint(tmp_path):
    """`locobench run` of a walker2d hybrid (checkpoints at its EA phase's generation boundary and after each
    candidate), SIGKILLed within 50 ms of its first or second checkpoint: at least one more checkpoint's work
    (an EA generation or a whole candidate) was still to come, so the kill lands mid-run whatever the
    machine's speed, and the checkpoint left is the one it was killed after. The same command again resumes
    from it and ends with the uninterrupted run's fingerprint."""
    import json
    import pickle
    import random
    import subprocess
    import sys

    from algorithms.checkpoint import FILENAME
    from bench.run import runner, store
    from bench.run.merge import fingerprint

    exp = tmp_path / "ray-hybrid.yaml"
    exp.write_text(CKPT_EXPERIMENT)
    env = dict(os.environ, PYTHONPATH=str(ROOT), MUJOCO_GL="egl")

    def cli(results):
        cmd = [sys.executable, "-m", "bench.cli", "run", str(exp), "--profile", "smoke", "--results", str(results),
               "--jobs", "1", "--no-progress"]
        return subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                start_new_session=True)
    (spec,) = runner.expand(exp, "smoke")
    split = hybrid.plan(get_task(spec.task), spec.config, spec.budget["env_steps"], spec.budget["eval_every"])
    assert split.generations == 2 and spec.config["n_candidates"] == CKPT_SAVES - 1   # the 3 saves above
    rd, ref_rd = (store.run_dir(tmp_path / r, spec.experiment, spec.profile, spec.run_id) for r in ("killed", "ref"))
    rng = random.Random(os.getpid())
    k = rng.randint(1, CKPT_SAVES - 1)   # never the last save: the run ends right after it
    p = cli(tmp_path / "killed")
    _kill_after_checkpoint(p, rd / FILENAME, k, rng.uniform(0.0, 0.05))
    assert (rd / FILENAME).is_file() and store.read_state(rd) == "pending"
    left = pickle.loads((rd / FILENAME).read_bytes())["method"]
    # the kill landed before the next save: checkpoint 1 is mid-EA-phase, checkpoint 2 after candidate 0
    done = left["candidates"].done if "candidates" in left else None
    assert ("ea" in left) if k == 1 else (done == 1), (k, sorted(left), done)
    resumed = cli(tmp_path / "killed")
    assert resumed.wait(timeout=300) == 0, resumed.stderr.read().decode()
    # the uninterrupted reference through the runner in this process (as the CLI's local backend)
    assert runner.run_matrix(exp, "smoke", results=tmp_path / "ref", backend="local", jobs=1, progress=False).ok
    assert store.read_state(rd) == "done" and not (rd / FILENAME).exists()
    assert fingerprint(rd) == fingerprint(ref_rd)
    assert json.loads((rd / "provenance.json").read_text())["checkpoint"]["resumed_at_env_steps"] > 0
