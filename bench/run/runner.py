"""The matrix runner: expand an experiment into runs, execute them, record the results.

* :func:`expand` turns (experiment, profile) into :class:`RunSpec` s, one per
  (seed, task, method row); each has a content-addressed :func:`run_id`.
* :func:`compute_record` executes one run (the same function on every backend)
  and returns its record files as bytes; the *driver* holds the run's lock and
  writes the record (:mod:`bench.run.store`), status.json last. A killed driver thus
  leaves at most an incomplete record, which the next invocation redoes.
* :func:`run_matrix` skips finished runs, runs the rest on a local process pool
  or on Ray, and shows progress.

Concurrency: ``jobs`` runs execute at once, each in a fresh process (forked from a
forkserver that preloaded numpy/torch/mujoco) with
``torch.set_num_threads(1)`` and ``OMP_NUM_THREADS=1``. A method that starts its
own workers (the EA's population evaluation) adds those on top; the
environment variable ``LOCOBENCH_JOBS`` tells it how many runs share the machine,
and ``--jobs 1`` gives one run the whole machine. The runner sets that variable (and
:data:`WORKER_ENV`) only in the run processes' environment and, for the time of one
:func:`run_specs` call, in its own (:func:`scoped_environ`): the caller's ``os.environ`` is
the same after the call as before.
"""
from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import os
import random
import sys
import threading
import time
import traceback
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

from bench.run import store
from bench.run.spec import (
    Experiment,
    ExperimentError,
    all_seeds,
    budget_for,
    load_experiment,
    profile_seeds,
)

BACKENDS = ("local", "ray", "inline")
CURVE_COLUMNS = ("curve", "env_steps", "wall_s", "return_mean", "return_std", "return_min", "return_max",
                 "length_mean")
SCALAR_COLUMNS = ("env_steps", "wall_s")
#: Environment every run process gets (set before numpy/torch load in the worker).
WORKER_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One run: a cell (task x method row) at one seed and budget."""

    run_id: str
    experiment: str
    profile: str
    task: str
    method: str
    label: str
    variant: str | None
    seed: int
    config: dict
    budget: dict
    versions: dict
    overrides: dict = dataclasses.field(default_factory=dict)
    #: env steps between mid-run checkpoints (methods that opt in); not in the run id: a resumed run
    #: ends with the numbers of an uninterrupted one
    checkpoint_every: int | None = None

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "RunSpec":
        return cls(**{f.name: d[f.name] for f in dataclasses.fields(cls) if f.name in d})

    def short(self) -> str:
        return f"{self.task} {self.label} s{self.seed}"


def canonical(obj: Any) -> Any:
    """JSON-normal form (tuples -> lists, numpy -> Python) for hashing and spec.json."""
    return json.loads(json.dumps(obj, sort_keys=True, default=store._json_default))


def run_id(task: str, method: str, label: str, config: dict, seed: int, budget: dict, versions: dict) -> str:
    """16 hex digits of sha256 over the resolved spec and the versions that change its numbers."""
    key = {"task": task, "method": method, "label": label, "config": config, "seed": int(seed),
           "budget": budget, "versions": versions}
    blob = json.dumps(canonical(key), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def versions_for(task_spec: Any, method: Any) -> dict:
    from bench.run.provenance import locobench_version, mujoco_version

    return {"locobench": locobench_version(), "mujoco": mujoco_version(),
            "task": str(task_spec.version), "method": str(method.version)}


def _experiment(exp: Experiment | str | Path) -> Experiment:
    return exp if isinstance(exp, Experiment) else load_experiment(exp)


def expand(experiment: Experiment | str | Path, profile: str) -> list[RunSpec]:
    """All runs of ``experiment`` at ``profile``, seed-major (every cell gets seed 0 first)."""
    from algorithms.registry import get_method
    from tasks.registry import get_task

    exp = _experiment(experiment)
    prof = exp.profile(profile)
    tasks = [t for t in exp.tasks if prof.tasks is None or t in prof.tasks]
    rows = [m for m in exp.methods if prof.methods is None or m.row in prof.methods]
    task_specs = {t: get_task(t) for t in tasks}
    methods = {m.method: get_method(m.method) for m in rows}
    out = []
    for seed in all_seeds(exp, prof):
        for t in tasks:
            for m in rows:
                if m.tasks is not None and t not in m.tasks:
                    continue
                if seed not in profile_seeds(exp, prof, t, m.row):
                    continue
                method = methods[m.method]
                config = canonical(method.resolve_config(task_specs[t], m.config))
                budget = budget_for(prof, t, m.row)
                vers = versions_for(task_specs[t], method)
                variant = config.get("policy") if isinstance(config.get("policy"), str) else None
                id_cfg = config if method.run_id_config is None else canonical(method.run_id_config(config))
                rid = run_id(t, m.method, m.row, id_cfg, seed, budget, vers)
                out.append(RunSpec(run_id=rid, experiment=exp.name, profile=profile, task=t, method=m.method,
                                   label=m.row, variant=variant, seed=seed, config=config, budget=budget,
                                   versions=vers, overrides=canonical(m.config),
                                   checkpoint_every=checkpoint_every(prof, t, m.row, budget)))
    return out


def select(specs: list[RunSpec], only_task: Iterable[str] | None = None,
           only_method: Iterable[str] | None = None) -> list[RunSpec]:
    """Restrict to tasks / method rows (label or registry name); unknown names are errors."""
    only_task, only_method = list(only_task or []), list(only_method or [])
    tasks = sorted({s.task for s in specs})
    names = sorted({s.label for s in specs} | {s.method for s in specs})
    bad = [f"--only-task={t!r} is not a task of this profile; allowed: {tasks}" for t in only_task if t not in tasks]
    bad += [f"--only-method={m!r} is not a method label or name of this profile; allowed: {names}"
            for m in only_method if m not in names]
    if bad:
        raise ExperimentError("selection", bad)
    return [s for s in specs if (not only_task or s.task in only_task)
            and (not only_method or s.label in only_method or s.method in only_method)]


# -- executing one run -------------------------------------------------------------
#: Imported once by the forkserver, so each fresh run process starts in milliseconds.
PRELOAD = ["numpy", "torch", "pandas", "pyarrow.parquet", "gymnasium", "mujoco", "stable_baselines3",
           "tasks.registry", "algorithms.registry", "bench.run.runner"]


#: Seconds between a run process's checks that its parent is alive (how late an orphan exits).
PARENT_POLL_S = 0.5
#: Exit status of a run process whose parent died (distinct from a failed run, which exits normally).
ORPHAN_EXIT = 3
#: Seconds the driver waits for a finished run before it redraws the progress bar's running list.
PROGRESS_POLL_S = 2.0


def _watch_parent(ppid: int) -> None:
    """Exit this run process once its parent (driver or forkserver) is gone."""
    while True:
        time.sleep(PARENT_POLL_S)
        if os.getppid() != ppid:  # the driver died (kill -9): its record will be redone
            os._exit(ORPHAN_EXIT)


def run_environ(jobs: int) -> dict[str, str]:
    """The environment variables a run process needs: one BLAS thread, and ``LOCOBENCH_JOBS`` = the
    number of runs sharing the machine (read by :func:`tasks.vector.default_workers`)."""
    return dict(WORKER_ENV, LOCOBENCH_JOBS=str(int(jobs)))


@contextmanager
def scoped_environ(values: dict[str, str], override: Iterable[str] = ()) -> Iterator[None]:
    """Set ``values`` in ``os.environ`` for the ``with`` block, then restore what was there before.

    Keys in ``override`` are always set; the others only where unset (a user's ``OMP_NUM_THREADS``
    wins). Spawned processes and a forkserver started inside the block inherit the values.
    """
    before = {k: os.environ.get(k) for k in values}
    for k, v in values.items():
        if k in override:
            os.environ[k] = v
        else:
            os.environ.setdefault(k, v)
    try:
        yield
    finally:
        for k, old in before.items():
            if old is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = old


def worker_init(watch_parent: bool = True, jobs: int | None = None) -> None:
    """Per-process setup: one thread for BLAS/torch, the runs sharing the machine (``jobs``, when given,
    into this run process's ``LOCOBENCH_JOBS``), and exit if the parent (driver or forkserver) dies."""
    for k, v in WORKER_ENV.items():
        os.environ.setdefault(k, v)
    if jobs is not None:  # this process runs one run and exits: setting its environment is scoped to it
        os.environ["LOCOBENCH_JOBS"] = str(int(jobs))
    if watch_parent:
        threading.Thread(target=_watch_parent, args=(os.getppid(),), daemon=True).start()


@contextmanager
def seeded_run(seed: int) -> Iterator[None]:
    """Seed Python's, numpy's and torch's global generators and give torch one thread for the ``with``
    block (:func:`_seed_everything`), then restore the states and thread count found before.

    Run processes are fresh and exit after one run; the restore matters for the inline backend,
    whose runs execute in the caller's process.
    """
    import numpy as np

    saved = random.getstate(), np.random.get_state()
    try:
        import torch
    except ImportError:
        torch = None
    torch_saved = (torch.get_rng_state(), torch.get_num_threads()) if torch is not None else None
    _seed_everything(seed)
    try:
        yield
    finally:
        random.setstate(saved[0])
        np.random.set_state(saved[1])
        if torch_saved is not None:
            torch.set_rng_state(torch_saved[0])
            torch.set_num_threads(torch_saved[1])


def _seed_everything(seed: int) -> None:
    """Seed Python's, numpy's and torch's global generators with ``seed``; one torch thread."""
    import numpy as np

    random.seed(seed)
    np.random.seed(seed)
    try:
        import torch
    except ImportError:
        return
    torch.manual_seed(seed)
    torch.set_num_threads(1)


def checkpoint_every(profile: Any, task: str, label: str, budget: dict) -> int:
    """Env steps between a run's checkpoints: the profile's ``checkpoint_every`` for the cell, else
    :data:`CHECKPOINT_WORK_S` seconds of work at the committed rate table's rate for the cell (the same
    on every host), else a tenth of the budget."""
    from bench.run import plan
    from bench.run.spec import checkpoint_every_for

    chosen = checkpoint_every_for(profile, task, label)
    if chosen:
        return chosen
    try:
        rate = plan.load_rates().rate(task, label)
    except plan.RateTableError:
        rate = None
    steps = int(rate * CHECKPOINT_WORK_S) if rate else int(budget["env_steps"]) // 10
    return max(1, steps)


#: times Ray reruns a run whose node was lost before it is recorded as failed
RAY_NODE_RETRIES = 3
#: work a killed run may lose at most, in seconds at the committed rates (the default interval)
CHECKPOINT_WORK_S = 600.0


def _checkpoint(spec: RunSpec, method: Any, run_dir: str | None, io: Any = None) -> Any:
    """The run's :class:`algorithms.checkpoint.Checkpoint`: on for a method that opts in and a run folder.
    ``io``: a :class:`_RecordIO` actor on the head node (Ray backend: no shared file system needed)."""
    from algorithms.checkpoint import FILENAME, Checkpoint

    if run_dir is None or not getattr(method, "checkpoints", False) or not spec.checkpoint_every:
        return Checkpoint()
    from bench.run.provenance import git_state

    path, git = Path(run_dir) / FILENAME, git_state()
    code = f"{git.get('commit')}{'+dirty' if git.get('dirty') else ''}"   # a dirty tree's own state is unknown
    if io is None:
        return Checkpoint(path, spec.checkpoint_every, run_id=spec.run_id, write=store.atomic_write_bytes, code=code)
    import ray
    return Checkpoint(path, spec.checkpoint_every, run_id=spec.run_id, code=code,
                      write=lambda p, data: ray.get(io.write.remote(str(p), data)),
                      read=lambda p: ray.get(io.read.remote(str(p))))


class _RecordIO:
    """The Ray backend's file access on the head node (where the results folder is): checkpoints of runs
    on other nodes are written and read through it."""

    def write(self, path: str, data: bytes) -> None:
        store.atomic_write_bytes(path, data)

    def read(self, path: str) -> bytes | None:
        try:
            return Path(path).read_bytes()
        except FileNotFoundError:
            return None


@dataclasses.dataclass
class _Attempt:
    """One run's record while it is made: the files and status so far, and what training left behind
    (the log, the metered budget, what stopped it) for the parts written even when training failed."""

    files: dict[str, bytes]
    status: dict[str, Any]
    log: Any = None
    budget: Any = None
    stopped_by: str | None = None


def compute_record(spec_d: dict, run_dir: str | None = None, layout: dict | None = None, io: Any = None) -> dict:
    """Execute one run; return ``{"files": {relpath: bytes}, "status": {...}}`` (never raises).

    ``run_dir`` (the run's folder, on a file system this process can write): where a method that
    opts in saves its mid-run checkpoints and finds the last one after a restart. ``layout``: the
    :class:`algorithms.base.Layout` fields of the run (how many cores, on which backend); ``io``: where
    checkpoints are read and written when the run executes on another node (:class:`_RecordIO`)."""
    from algorithms.base import TrainingDiverged
    from bench.run.provenance import Clock, collect

    spec = RunSpec.from_dict(spec_d)
    clock = Clock()
    run = _Attempt(files={"spec.json": store.json_bytes(spec.to_dict())},
                   status={"state": "failed", "error": None, "traceback": None, "final_return_mean": None,
                           "diverged": False})
    try:
        with seeded_run(spec.seed):
            _train_and_evaluate(spec, run, run_dir, layout, io)
    except Exception as e:  # a failed run is recorded (error and traceback in status.json), the matrix goes on
        run.status.update(state="failed", error=f"{type(e).__name__}: {e}", traceback=traceback.format_exc(),
                          diverged=isinstance(e, TrainingDiverged))
        _drop(run.files, ".npz")
    clock.stop()
    if run.log is not None:
        _add_tables(run)
    budget, status = run.budget, run.status
    steps = budget.meter.count if budget is not None else 0
    # what ended training: "env_steps" (the meter reached the budget), "wall_s" (the wall-clock limit
    # fired), "method" (the method returned before either); a failed run: the limit that fired, or None
    status.update(env_steps_used=int(steps),
                  stopped_by=run.stopped_by if status["state"] == "done" else (budget.stopped_by if budget else None))
    prov = collect(clock, steps)
    if run.log is not None and run.log.meta:   # what the method reports about how it ran (e.g. PPO's learner)
        prov["method"] = dict(run.log.meta)
    if run.log is not None and run.log.checkpoint.enabled:
        prov["checkpoint"] = ck = run.log.checkpoint.summary()
        if ck["resumed_at_env_steps"]:   # the run's wall time and rate over every attempt, not this one alone
            prov["wall_s_this_attempt"] = prov["wall_s"]
            prov["wall_s"] = prov["wall_s"] + ck["wall_s_before_resume"]
            prov["steps_per_s"] = steps / prov["wall_s"] if prov["wall_s"] > 0 else None
    run.files["provenance.json"] = store.json_bytes(prov)
    return {"files": run.files, "status": status, "wall_s": clock.wall_s, "env_steps": steps}


def _checked_config(spec: RunSpec, task: Any, method: Any) -> dict:
    """The method's config resolved here; RuntimeError if it differs from the one the spec was expanded with."""
    config = method.resolve_config(task, spec.overrides)
    here = canonical(config)
    if here != spec.config:
        diff = sorted(k for k in set(here) | set(spec.config)
                      if here.get(k, "<missing>") != spec.config.get(k, "<missing>"))
        raise RuntimeError(f"method {spec.method!r}: config resolved in the worker differs from the spec's in "
                           f"keys {diff} (the method's code changed after the matrix was expanded? rerun)")
    return config


def _train_and_evaluate(spec: RunSpec, run: _Attempt, run_dir: str | None, layout: dict | None, io: Any) -> None:
    """Train, then the harness's final evaluation and the validation episodes; the policies into ``run``
    (``run_dir``, ``layout``, ``io``: :func:`compute_record`'s)."""
    from algorithms.base import (
        VALIDATION_EPISODES_MAX,
        Budget,
        Layout,
        RunLog,
        eval_seeds,
        evaluate_policy,
        validation_seeds,
    )
    from algorithms.registry import get_method
    from tasks.registry import get_task

    task = get_task(spec.task)
    method = get_method(spec.method)
    config = _checked_config(spec, task, method)
    budget = run.budget = Budget(**spec.budget, layout=Layout(**(layout or {}))).bind(lambda s: task.make_env(s))
    seeds = eval_seeds(spec.seed, int(spec.budget["eval_episodes"]))
    log = run.log = RunLog(budget, lambda pol: evaluate_policy(lambda s: task.make_env(s), pol, seeds))
    log.checkpoint = _checkpoint(spec, method, run_dir, io).attach(log)
    policy = method.train(task, budget, spec.seed, copy.deepcopy(config), log)
    run.stopped_by = budget.stopped_by or "method"   # read before the final evaluation's wall time
    final = log.evaluate(policy)  # the harness's final point: last row of curve "main"
    # the final policy on validation seeds too (disjoint from the evaluation seeds): what a selection
    # among runs may look at, e.g. the best of K PPO runs (bench.analysis.claims.candidate_scores)
    n_val = min(int(spec.budget["eval_episodes"]), VALIDATION_EPISODES_MAX)
    val = evaluate_policy(lambda s: task.make_env(s), policy, validation_seeds(spec.seed, n_val))
    run.status["final_validation_mean"] = float(val.summary()["return_mean"])
    run.files["policy.npz"] = store.npz_bytes(policy.to_arrays())
    # per-niche / per-candidate weights a method attaches (EA niches, hybrid candidates): filmstrips
    for name, extra in (getattr(policy, "extra_policies", None) or {}).items():
        run.files[f"policy-{_safe(name)}.npz"] = store.npz_bytes(extra.to_arrays())
    run.status.update(state="done", final_return_mean=float(final["return_mean"]))


def _add_tables(run: _Attempt) -> None:
    """The curve, scalars and extras tables of the run's log; if one cannot be written the run fails
    (with the reason) and no table or policy file is kept."""
    log = run.log
    try:
        run.files["curve.parquet"] = store.parquet_bytes(log.curve, CURVE_COLUMNS)
        run.files["scalars.parquet"] = store.parquet_bytes(log.scalar_rows, SCALAR_COLUMNS)
        for name, rows in log.extras.items():
            run.files[f"extras/{_safe(name)}.parquet"] = store.parquet_bytes(rows)
    except Exception as e:  # recorded as the run's failure, with the traceback
        _drop(run.files, ".parquet", ".npz")
        run.status.update(state="failed", error=f"writing the run's tables failed: {type(e).__name__}: {e}",
                          traceback=traceback.format_exc(), final_return_mean=None)


def _drop(files: dict[str, bytes], *suffixes: str) -> None:
    """Remove the files whose name ends with one of ``suffixes``."""
    for k in [k for k in files if k.endswith(suffixes)]:
        files.pop(k)


def _safe(name: str) -> str:
    from bench.run.spec import safe_name

    return safe_name(str(name))


def crashed_record(spec: RunSpec, error: str) -> dict:
    """The record of a run whose worker process died (segfault, OOM kill)."""
    status = {"state": "failed", "error": error, "traceback": None, "final_return_mean": None, "diverged": False}
    return {"files": {"spec.json": store.json_bytes(spec.to_dict())}, "status": status, "wall_s": 0.0,
            "env_steps": 0}


# -- the matrix ---------------------------------------------------------------------
@dataclasses.dataclass
class MatrixResult:
    """What one invocation did: final state per run and the runs it executed."""

    states: dict[str, str]
    executed: list[str]
    failed: list[str]
    skipped_running: list[str]

    @property
    def ok(self) -> bool:
        return not self.failed


def states(specs: list[RunSpec], results: str | Path) -> dict[str, str]:
    """``run_id -> state`` for every spec."""
    return {s.run_id: store.read_state(store.run_dir(results, s.experiment, s.profile, s.run_id)) for s in specs}


class _Driver:
    """Holds locks of in-flight runs and writes their records."""

    def __init__(self, results: str | Path, bar: Any, say: Callable[[str], None]) -> None:
        self.results, self.bar, self.say = results, bar, say
        self.locks: dict[str, store.RunLock] = {}
        self.started: dict[str, float] = {}
        self.names: dict[str, str] = {}
        self.res = MatrixResult({}, [], [], [])
        self.layout: dict = {}   # algorithms.base.Layout fields every run gets (run_specs' run_cores)

    def run_args(self, spec: RunSpec) -> tuple[str, dict]:
        """:func:`compute_record`'s arguments beside the spec: the run's folder and its layout."""
        return str(store.run_dir(self.results, spec.experiment, spec.profile, spec.run_id)), dict(self.layout)

    def claim(self, spec: RunSpec) -> bool:
        """Lock the run dir and clear an earlier attempt; False if done or locked elsewhere."""
        rd = store.run_dir(self.results, spec.experiment, spec.profile, spec.run_id)
        try:
            lock = store.RunLock(rd).acquire()
        except store.RunLocked:
            self.res.skipped_running.append(spec.run_id)
            self.res.states[spec.run_id] = "running"
            self.say(f"skip    {spec.short()} [{spec.run_id}]: another runner holds it")
            self.bar.update(1)
            return False
        if store.unfinished_reason(rd, check_lock=False) is None:
            lock.release()  # finished meanwhile by another runner
            self.res.states[spec.run_id] = "done"
            self.bar.update(1)
            return False
        store.clear_run_dir(rd)
        self.locks[spec.run_id] = lock
        self.started[spec.run_id] = time.monotonic()
        self.names[spec.run_id] = spec.short()
        self._postfix()
        return True

    def finish(self, spec: RunSpec, record: dict) -> None:
        rd = store.run_dir(self.results, spec.experiment, spec.profile, spec.run_id)
        try:
            store.write_record(rd, record["files"], record["status"])
            if record["status"]["state"] == "done":
                store.drop_checkpoint(rd)   # nothing to resume; a failed run's attempt again resumes from it
        finally:
            self.locks.pop(spec.run_id).release()
            self.started.pop(spec.run_id, None)
        st = record["status"]
        self.res.states[spec.run_id] = st["state"]
        self.res.executed.append(spec.run_id)
        if st["state"] == "done":
            self.say(f"done    {spec.short()} [{spec.run_id}] return {st['final_return_mean']:.4g} "
                     f"({record['env_steps']} steps, {record['wall_s']:.1f} s)")
        else:
            self.res.failed.append(spec.run_id)
            self.say(f"FAILED  {spec.short()} [{spec.run_id}]: {st['error']}")
        self.bar.update(1)
        self._postfix()

    def abandon(self, spec: RunSpec) -> None:
        """Release a claimed run without writing its record (its worker was lost with a broken pool)."""
        self.locks.pop(spec.run_id).release()
        self.started.pop(spec.run_id, None)

    def mark_done(self, run_ids: Iterable[str]) -> None:
        """Count runs finished by an earlier invocation as done."""
        self.res.states.update({r: "done" for r in run_ids})

    def refresh(self) -> None:
        """Redraw the progress bar's list of running runs and their elapsed times."""
        self._postfix()

    def release_all(self) -> None:
        for lock in self.locks.values():
            lock.release()
        self.locks.clear()

    def _postfix(self) -> None:
        now = time.monotonic()
        cur = [f"{self.names.get(r, r)} {now - t0:.0f}s" for r, t0 in self.started.items()]
        self.bar.set_postfix_str(("running: " + ", ".join(cur)) if cur else "", refresh=True)


def _run_local(todo: list[RunSpec], jobs: int, drv: _Driver, share: int | None = None) -> None:
    """A pool of ``jobs`` fresh processes (one per run); a dead worker's runs are retried alone.

    ``share``: the runs sharing the machine, passed to each run process (``LOCOBENCH_JOBS``); ``jobs``
    when None.
    """
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    if "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(PRELOAD)  # failing imports are skipped by the forkserver
    else:
        ctx = mp.get_context("spawn")
    queue, suspects = list(todo), []
    while queue or suspects:
        # After a worker died, each run that was in flight is retried alone: a crash then is its own.
        solo = bool(suspects)
        batch = [suspects.pop(0)] if solo else queue
        inflight: dict[Any, RunSpec] = {}
        broken = False
        pool = ProcessPoolExecutor(max_workers=1 if solo else jobs, mp_context=ctx, max_tasks_per_child=1,
                                   initializer=worker_init, initargs=(True, share or jobs))
        try:
            while (batch or inflight) and not broken:
                while batch and len(inflight) < (1 if solo else jobs):
                    spec = batch.pop(0)
                    if drv.claim(spec):
                        inflight[pool.submit(compute_record, spec.to_dict(), *drv.run_args(spec))] = spec
                if not inflight:
                    continue
                done, _ = wait(list(inflight), timeout=PROGRESS_POLL_S, return_when=FIRST_COMPLETED)
                drv.refresh()
                for fut in done:
                    spec = inflight.pop(fut)
                    try:
                        record = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        if not solo:
                            inflight[fut] = spec  # requeued below with the others
                            continue
                        record = crashed_record(spec, "the run's worker process died (segfault, or killed, "
                                                      "e.g. out of memory)")
                    except Exception as e:
                        record = crashed_record(spec, f"{type(e).__name__}: {e}")
                    drv.finish(spec, record)
        except BaseException:  # Ctrl-C: drop queued work; in-flight records stay incomplete and are redone
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown(wait=True)
        for spec in inflight.values():  # lost with a broken pool
            drv.abandon(spec)
            suspects.append(spec)


def _import_ray():
    try:
        import ray
    except ImportError:
        raise RuntimeError("--backend ray needs the optional dependency ray: pip install 'locobench[ray]'") from None
    return ray


def _run_ray(todo: list[RunSpec], jobs: int, drv: _Driver, address: str | None) -> None:
    ray = _import_ray()
    owned = False
    if not ray.is_initialized():
        env = run_environ(jobs)
        if address is None:
            paths = [str(Path(__file__).resolve().parents[2]), os.getcwd()] + \
                [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
            env["PYTHONPATH"] = os.pathsep.join(dict.fromkeys(paths))
            ray.init(num_cpus=jobs, include_dashboard=False, log_to_driver=False, runtime_env={"env_vars": env})
        else:
            ray.init(address=address, log_to_driver=False, runtime_env={"env_vars": env})
        owned = True
    # a task whose node is lost is retried elsewhere (Ray's system-failure retries; exceptions are not
    # retried): it resumes from its last checkpoint
    remote = ray.remote(num_cpus=1, max_calls=1, max_retries=RAY_NODE_RETRIES)(_ray_compute)
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy
    here = NodeAffinitySchedulingStrategy(node_id=ray.get_runtime_context().get_node_id(), soft=False)
    io = ray.remote(num_cpus=0, max_restarts=-1, max_task_retries=-1)(_RecordIO).options(
        scheduling_strategy=here).remote()   # on this (the head) node; restarted if it dies
    queue = list(todo)
    inflight: dict[Any, RunSpec] = {}
    try:
        while queue or inflight:
            while queue and len(inflight) < jobs:
                spec = queue.pop(0)
                if drv.claim(spec):
                    inflight[remote.remote(spec.to_dict(), *drv.run_args(spec), io)] = spec
            if not inflight:
                continue
            ready, _ = ray.wait(list(inflight), num_returns=1, timeout=PROGRESS_POLL_S)
            drv.refresh()
            for ref in ready:
                spec = inflight.pop(ref)
                try:
                    record = ray.get(ref)
                except Exception as e:  # worker crashed / node lost
                    record = crashed_record(spec, f"ray task failed: {type(e).__name__}: {e}")
                drv.finish(spec, record)
    finally:
        if owned:
            ray.shutdown()


def _ray_compute(spec_d: dict, run_dir: str | None = None, layout: dict | None = None, io: Any = None) -> dict:
    worker_init(False)
    return compute_record(spec_d, run_dir, layout, io)


def _run_inline(todo: list[RunSpec], drv: _Driver) -> None:
    for spec in todo:
        if drv.claim(spec):
            drv.finish(spec, compute_record(spec.to_dict(), *drv.run_args(spec)))


def run_matrix(experiment: Experiment | str | Path, profile: str, results: str | Path = "results",
               jobs: int | None = None, backend: str = "local", address: str | None = None,
               only_task: Iterable[str] | None = None, only_method: Iterable[str] | None = None,
               progress: bool = True, log: Callable[[str], None] | None = None,
               run_cores: int | None = None) -> MatrixResult:
    """Run every unfinished run of (experiment, profile); finished ones are skipped.

    ``backend``: ``local`` (process pool of ``jobs`` spawn workers, one fresh
    process per run), ``ray`` (``address`` or a local instance with ``jobs``
    CPUs), or ``inline`` (this process, for debugging). Failed runs are redone.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend={backend!r}; allowed: {list(BACKENDS)}")
    jobs = int(jobs or os.cpu_count() or 1)
    if jobs < 1:
        raise ValueError(f"jobs={jobs} must be >= 1")
    exp = _experiment(experiment)
    specs = select(expand(exp, profile), only_task, only_method)
    return run_specs(specs, results, jobs, backend, address, desc=f"{exp.name}/{profile}", progress=progress, log=log,
                     run_cores=run_cores)


def run_specs(specs: list[RunSpec], results: str | Path, jobs: int, backend: str = "local",
              address: str | None = None, desc: str = "runs", progress: bool = True,
              log: Callable[[str], None] | None = None, run_cores: int | None = None) -> MatrixResult:
    """Compute every run of ``specs`` not yet done under ``results`` on ``backend`` (``run_matrix``'s engine).

    ``run_cores``: cores each run may use for its parallel parts (with ``backend="ray"``: Ray actors on
    the cluster, e.g. the EA's population evaluation; local: its worker processes); None: the methods'
    defaults. It changes no number (:class:`algorithms.base.Layout`)."""
    from tqdm import tqdm

    before = states(specs, results)
    todo = [s for s in specs if before[s.run_id] != "done"]
    bar = tqdm(total=len(specs), initial=len(specs) - len(todo), desc=desc, unit="run",
               file=sys.stderr, disable=not progress, dynamic_ncols=True)
    say = log or (lambda m: tqdm.write(m, file=sys.stderr))
    drv = _Driver(results, bar, say)
    drv.mark_done(r for r, s in before.items() if s == "done")
    if run_cores is not None:
        drv.layout = {"backend": "ray" if backend == "ray" else "local", "cores": int(run_cores)}
    try:
        # inherited by spawned workers (and the forkserver) before they import numpy; the inline
        # backend's runs read LOCOBENCH_JOBS here; restored when the runs are done
        with scoped_environ(run_environ(jobs), override=("LOCOBENCH_JOBS",)):
            if todo:
                if backend == "local":
                    _run_local(todo, min(jobs, len(todo)), drv, share=jobs)
                elif backend == "ray":
                    _run_ray(todo, jobs, drv, address)
                else:
                    _run_inline(todo, drv)
    finally:
        drv.release_all()
        bar.close()
    return drv.res
