"""Lockstep batched evaluation of a population on a thesis :class:`~tasks.base.Body`.

Per control step there is one batched :func:`~algorithms.policies.forward_batch` (a
:func:`~algorithms.policies.forward_plan` made once per live-slot count)
for every live individual of a chunk, one ``mujoco.batch.Batch.step`` that runs
``mj_step2`` then ``mj_step1`` (:func:`tasks.base.physics_step`'s order) for
all of them in C, and the Body's vectorised ``observation/reward/terminated``
over the batch's stacked ``sensordata`` (one :meth:`~tasks.base.Body.lockstep_plan` call); there is
no Python per individual.
An individual that terminates leaves the batch and the next waiting one is
reset into its slot (so the batch stays full until the queue is empty). The
reset is :func:`tasks.base.reset_episode`, or the same minus its two
actuation-free ``mj_forward`` calls where :func:`fast_reset_is_exact` shows
they change nothing for the body; a worker takes and resets ``_PREFETCH``
waiting episodes at a time, back to back, and keeps their start states.
Persistent worker processes each hold one ``batch``-slot Batch and run whole
episodes. With several workers the population's weights and seeds go into one
shared-memory block (nothing is pickled) and the workers take episodes from a
shared counter as their slots free up, so they finish together whatever the
episode lengths; returns and lengths come back through the same block. There is
one short message per worker per generation.

Episode ``e`` of individual ``i`` in generation ``g`` of a run with seed ``s``
uses the Gym seed :func:`episode_seed` ``(s, g, i, e)``: its return is exactly
the return ``tasks.gym_env.BodyEnv`` gives that policy after ``reset(seed=...)``,
for any number of workers (each row's arithmetic is independent of the batch it
is in and of which worker runs it).

Motor noise: a body that keeps the default ``ctrl_from_action`` (clip) is
clipped in one vectorised call; a body whose ``ctrl_from_action`` is verified
(:func:`additive_gaussian_noise_std`) to be ``clip(a) + rng.normal(0, std, act_dim)``
gets its noise pre-drawn per episode in blocks (numpy draws the identical
sequence); any other body is called per individual with its own generator.
"""
from __future__ import annotations

import collections
import dataclasses
import itertools
import mmap
import multiprocessing as mp
import os
import tempfile
import time
import traceback
from collections.abc import Callable
from multiprocessing import resource_tracker, shared_memory
from typing import Any

import mujoco
import numpy as np

from algorithms.policies import PolicySpec, forward_plan
from tasks.base import Body, make_rng
from tasks.vector import (INTEGRATION as _INTEGRATION, NOISE_BLOCK as _NOISE_BLOCK, STAGE_VEL as _STAGE_VEL,
                          BatchedBody, additive_gaussian_noise_std, default_workers, fast_reset_is_exact)

__all__ = ["PopulationEvaluator", "LockstepRunner", "episode_seed", "job_order", "job_totals",
           "additive_gaussian_noise_std", "fast_reset_is_exact", "default_workers"]

_PREFETCH = 16  # episodes a worker takes and resets at a time (any number gives the same numbers)


def episode_seed(seed: int, generation: int, index: int, episode: int = 0) -> int:
    """The Gym reset seed of one training episode (below the evaluation seed range)."""
    state = np.random.SeedSequence([int(seed), int(generation), int(index), int(episode)]).generate_state(1)
    return int(state[0]) % 999_999_937


@dataclasses.dataclass
class ChunkResult:
    returns: np.ndarray            # (k,) summed over episodes
    lengths: np.ndarray            # (k,) steps summed over episodes
    observations: list[np.ndarray] | None  # per individual, recorded inputs of its first episode
    cpu_s: float = 0.0             # CPU seconds the evaluating process(es) spent


class LockstepRunner:
    """Runs whole episodes for a chunk of individuals in lockstep (one process).

    ``batch`` slots step together in one persistent :class:`mujoco.batch.Batch`
    on this thread: ``step(stage=mjSTAGE_VEL)`` is, for every slot in C, the
    ``mj_step2`` then ``mj_step1`` of :func:`tasks.base.physics_step` (the
    batch continues each step from the stages the last one computed, and its
    results are bit-identical to a loop over one MjData per simulation). When an
    episode ends, the next waiting one is reset into its slot; once the queue is
    empty, the last live slot moves into the hole, so the live slots are always
    ``0..n-1`` and every per-step operation works on prefix views.
    """

    def __init__(self, body: Body, spec: PolicySpec, horizon: int, batch: int = 48) -> None:
        self.body, self.spec, self.horizon = body, spec, int(horizon)
        self.batch = int(batch)
        if self.batch < 1:
            raise ValueError(f"lockstep 'batch'={batch!r} must be >= 1")
        bb = BatchedBody(body, self.batch)  # model, reset scratch, Batch, and which reset / noise path
        self.model, self.scratch, self.sim = bb.model, bb.scratch, bb.sim
        self.ctrl, self.sensordata = bb.ctrl, bb.sensordata
        self.ids = np.arange(self.batch, dtype=np.int32)
        self.reset, self.noise_std, self.plain_clip = bb.reset, bb.noise_std, bb.plain_clip
        #: perf only: keep (episode seed, applied controls) of every episode of the last run
        self.log_ctrl = False
        self.ctrl_log: list[tuple[int, np.ndarray]] = []

    def run(self, flats: np.ndarray, seeds: np.ndarray, record: tuple[int, int] | None = None,
            priority: np.ndarray | None = None) -> ChunkResult:
        """``flats`` (k, n_params); ``seeds`` (k, episodes). ``record`` = (max samples, stride);
        ``priority`` (k,): :func:`job_order`."""
        flats = np.asarray(flats, dtype=np.float64)
        seeds = np.asarray(seeds, dtype=np.int64).reshape(len(flats), -1)
        k, episodes = seeds.shape
        cpu0 = time.process_time()
        job_returns, job_lengths = np.zeros(k * episodes), np.zeros(k * episodes, dtype=np.int64)
        order = job_order(priority, k, episodes)
        counter = itertools.count()
        rec = self.run_jobs(flats, seeds, lambda: next(counter), job_returns, job_lengths, record, order)
        if self.log_ctrl:
            job_seeds = seeds.T.reshape(-1)
            self.ctrl_log = [(int(job_seeds[j]), self._ctrl_log[j]) for j in range(k * episodes)]
        returns, lengths = job_totals(job_returns, job_lengths, k)
        observations = None if record is None else [rec[i] for i in range(k)]  # every first episode ran here
        return ChunkResult(returns, lengths, observations, time.process_time() - cpu0)

    def run_jobs(self, flats: np.ndarray, seeds: np.ndarray, take: Callable[[], int], returns: np.ndarray,
                 lengths: np.ndarray, record: tuple[int, int] | None = None,
                 order: np.ndarray | None = None) -> dict[int, np.ndarray]:
        """Run the jobs at the positions that ``take()`` hands out (0, 1, ... from a counter shared by
        whoever runs the same jobs) until it gives one >= ``seeds.size``.

        Position ``c`` is job ``order[c]`` (:func:`job_order`; None: job ``c``). Job ``j`` is
        episode ``j // k`` of individual ``j % k`` (``k = len(flats)``; first episodes record
        inputs), seeded ``seeds[j % k, j // k]``; its return and length go to ``returns[j]`` and
        ``lengths[j]``. Returns the recorded inputs of the first episodes this call ran, by individual.
        """
        jobs = _Jobs(self, flats, seeds, take, returns, lengths, record, order)
        jobs.run()
        if jobs.ctrl_log is not None:
            self._ctrl_log = {j: np.asarray(c).reshape(len(c), -1) for j, c in jobs.ctrl_log.items()}
        return {j: np.asarray(v, dtype=np.float64).reshape(len(v), -1) for j, v in jobs.rec.items()}


def job_order(priority: np.ndarray | None, k: int, episodes: int) -> np.ndarray:
    """The order in which the ``k * episodes`` jobs are handed out: by the individual's ``priority``
    (e.g. its expected episode length), highest first, ties (and no priority) in job order.

    Longest first keeps the long episodes from starting last, when they would run on in part-empty
    batches while the other workers wait. The order changes no result: each job's return depends
    only on its weights and seed.
    """
    if priority is None:
        return np.arange(k * episodes)
    priority = np.asarray(priority, dtype=np.float64).reshape(-1)
    if priority.shape != (k,):
        raise ValueError(f"priority has shape {priority.shape}; expected ({k},), one value per individual")
    return np.argsort(-np.tile(priority, episodes), kind="stable")


def job_totals(job_returns: np.ndarray, job_lengths: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-individual return and length summed over its episodes (job ``j`` is individual ``j % k``)."""
    ind = np.arange(len(job_returns)) % k
    return (np.bincount(ind, weights=job_returns, minlength=k),
            np.bincount(ind, weights=job_lengths, minlength=k).astype(np.int64))


class _Jobs:
    """One :meth:`LockstepRunner.run`: the episode queue and the per-slot arrays (row = slot)."""

    def __init__(self, runner: LockstepRunner, flats: np.ndarray, seeds: np.ndarray, take: Callable[[], int],
                 returns: np.ndarray, lengths: np.ndarray, record: tuple[int, int] | None,
                 order: np.ndarray | None) -> None:
        body, spec = runner.body, runner.spec
        self.runner, self.seeds, self.take, self.order = runner, seeds, take, order
        self.k, self.n_jobs = len(flats), int(seeds.size)
        self.B = B = min(runner.batch, self.n_jobs)
        self.blocks = spec.unflatten(flats)
        dt = spec.np_dtype  # weights, inputs and recurrent state in the policy's inference precision
        self.params = {name: np.zeros((B,) + v.shape[1:], dtype=dt) for name, v in self.blocks.items()}
        self.obs = np.zeros((B, body.obs_dim), dtype=dt)
        self.h = np.zeros((B, spec.recurrent), dtype=dt) if spec.recurrent else None
        self.actions = np.zeros((B, body.act_dim))  # float64, as the Gym env casts them
        self.job = np.full(B, -1, dtype=np.int64)  # the job (episode) in each slot
        self.t = np.zeros(B, dtype=np.int64)       # steps taken in it
        self.ret = np.zeros(B)                     # its return so far, summed step by step as the Gym loop does
        self.rngs: list[Any] = [None] * B
        self.noise = None if runner.noise_std is None else np.zeros((B, _NOISE_BLOCK, body.act_dim))
        self.returns, self.lengths = returns, lengths
        self.record = record is not None
        self.rec: dict[int, list[np.ndarray]] = {}  # individual -> inputs of its first episode
        self.rec_n, self.rec_stride = (0, 1) if record is None else (int(record[0]), max(1, int(record[1])))
        self.ctrl_log: dict[int, list[np.ndarray]] | None = {} if runner.log_ctrl else None
        self.ready: collections.deque = collections.deque()  # reset episodes waiting for a slot
        self.exhausted = False

    def _prepare(self) -> None:
        """Take up to ``_PREFETCH`` waiting episodes and reset each in the scratch data, back to back
        (one warm code path instead of a reset between two physics steps); keep their start states."""
        r, nstate = self.runner, self.runner.sim.state.shape[1]
        for _ in range(_PREFETCH):
            c = int(self.take())
            if c >= self.n_jobs:
                self.exhausted = True
                return
            j = c if self.order is None else int(self.order[c])
            rng = make_rng(int(self.seeds[j % self.k, j // self.k]))
            r.reset(r.body, r.model, r.scratch, rng)
            state = np.empty(nstate)
            mujoco.mj_getState(r.model, r.scratch, state, _INTEGRATION)
            obs = r.body.observation(r.scratch.sensordata)
            # the first motor-noise block is drawn right after the reset noise, as the Gym env does
            noise = None if r.noise_std is None else rng.normal(0.0, r.noise_std, size=(_NOISE_BLOCK, r.body.act_dim))
            self.ready.append((j, state, obs, rng, noise))

    def start(self, slot: int) -> bool:
        """Put the next waiting episode, reset, into ``slot`` (False if none is left)."""
        if not self.ready and not self.exhausted:
            self._prepare()
        if not self.ready:
            return False
        j, state, obs, rng, noise = self.ready.popleft()
        i = j % self.k
        self.runner.sim.state[slot] = state
        for name, v in self.blocks.items():
            self.params[name][slot] = v[i]
        if self.record and j < self.k:
            self.rec[i] = []
        if self.ctrl_log is not None:
            self.ctrl_log[j] = []
        self.obs[slot] = obs
        if self.h is not None:
            self.h[slot] = 0.0
        self.job[slot], self.t[slot], self.ret[slot], self.rngs[slot] = j, 0, 0.0, rng
        if noise is not None:
            self.noise[slot] = noise
        return True

    def move(self, src: int, dst: int) -> None:
        """Move the episode in slot ``src`` to slot ``dst``, physics state included."""
        state = self.runner.sim.state
        state[dst] = state[src]
        for arr in (self.obs, self.h, self.noise, self.job, self.t, self.ret, *self.params.values()):
            if arr is not None:
                arr[dst] = arr[src]
        self.rngs[dst] = self.rngs[src]

    def controls(self, a: np.ndarray, n: int) -> np.ndarray:
        """``data.ctrl`` of slots ``0..n-1`` from their clipped actions (module doc: motor noise)."""
        r = self.runner
        if r.plain_clip:
            return a
        if self.noise is not None:
            t = self.t[:n]
            jj = t % _NOISE_BLOCK
            for sl in np.flatnonzero((jj == 0) & (t > 0)).tolist():  # next block of this episode's draws
                self.noise[sl] = self.rngs[sl].normal(0.0, r.noise_std, size=(_NOISE_BLOCK, r.body.act_dim))
            return a + self.noise[np.arange(n), jj]
        return np.stack([np.asarray(r.body.ctrl_from_action(a[sl], self.rngs[sl]), dtype=np.float64).reshape(-1)
                         for sl in range(n)])

    def end(self, ended: np.ndarray, n: int) -> int:
        """Book the episodes in slots ``ended``, refill or compact; returns the new live count."""
        for sl in ended.tolist():
            j = self.job[sl]
            self.returns[j], self.lengths[j] = self.ret[sl], self.t[sl]
        holes = [sl for sl in ended.tolist() if not self.start(sl)]
        if holes:
            live = np.ones(n, dtype=bool)
            live[holes] = False
            n -= len(holes)
            for dst, src in zip([s for s in holes if s < n], np.flatnonzero(live[n:]) + n):
                self.move(int(src), dst)
        return n

    def run(self) -> None:
        r = self.runner
        body, spec, T, sim = r.body, r.spec, r.horizon, r.sim
        n = sum(self.start(slot) for slot in range(self.B))
        size = -1
        while n:
            if n != size:  # prefix views of the live slots, remade only when the live count changes
                size = n
                params = {k: v[:n] for k, v in self.params.items()}
                obs, t, ret, ctrl_out, sd = self.obs[:n], self.t[:n], self.ret[:n], r.ctrl[:n], r.sensordata[:n]
                # a plain clip writes the actions straight into the batch's controls
                actions = ctrl_out if r.plain_clip else self.actions[:n]
                h = None if self.h is None else self.h[:n]
                forward = forward_plan(spec, params, obs, h, out=actions)
                outputs = body.lockstep_plan(sd, actions, obs)
                ids = None if n == sim.nsim else r.ids[:n]
            if self.record:
                for sl in np.flatnonzero(t % self.rec_stride == 0).tolist():
                    lst = self.rec.get(int(self.job[sl]))  # first episodes only: job == individual
                    if lst is not None and len(lst) < self.rec_n:
                        lst.append(obs[sl].copy())
            a, h_new = forward()  # = forward_batch(spec, params, obs, h, out=actions): clipped, float64
            ctrl = self.controls(a, n)
            if self.ctrl_log is not None:
                for sl in range(n):
                    self.ctrl_log[self.job[sl]].append(ctrl[sl].copy())
            if ctrl is not ctrl_out:
                ctrl_out[:] = ctrl
            sim.step(ids, 1, _STAGE_VEL)  # per slot in C: mj_step2, then mj_step1 at the new state
            reward, term = outputs()  # observation written into obs
            ret += reward
            t += 1
            if h is not None:
                h[:] = h_new
            term |= t >= T
            ended = term.nonzero()[0]
            if ended.size:
                n = self.end(ended, n)


def _layout(P: int, episodes: int, spec: PolicySpec) -> tuple[list[tuple[str, Any, tuple[int, ...], int]], int]:
    """(name, dtype, shape, byte offset) of the shared block's arrays, and its size in bytes. The weights
    are stored in the policy's inference dtype (the workers' slots copy them without a cast)."""
    out, off = [], 0
    for name, dtype, shape in (("flats", spec.np_dtype, (P, spec.n_params)), ("seeds", np.int64, (P, episodes)),
                               ("order", np.int64, (P * episodes,)),
                               ("returns", np.float64, (P * episodes,)), ("lengths", np.int64, (P * episodes,))):
        out.append((name, dtype, shape, off))
        off += -(-int(np.prod(shape)) * np.dtype(dtype).itemsize // 8) * 8  # 8-byte aligned
    return out, max(off, 8)


def _views(buf: Any, P: int, episodes: int, spec: PolicySpec) -> dict[str, np.ndarray]:
    return {name: np.ndarray(shape, dtype=dtype, buffer=buf, offset=off)
            for name, dtype, shape, off in _layout(P, episodes, spec)[0]}


def _free_bytes(path: str) -> int:
    try:
        st = os.statvfs(path)
    except OSError:
        return 0
    return int(st.f_bavail) * int(st.f_frsize)


class _Block:
    """The parent's shared block: POSIX shared memory where ``/dev/shm`` has room for it, else a
    memory-mapped file in the temp directory (a container's ``/dev/shm`` is often 64 MB, and writing
    past a full tmpfs kills the process with SIGBUS). ``ref`` is what a worker attaches with."""

    def __init__(self, nbytes: int) -> None:
        self.size = int(nbytes)
        self.shm: shared_memory.SharedMemory | None = None
        self.mm: mmap.mmap | None = None
        self.path: str | None = None
        if _free_bytes("/dev/shm") > self.size + (64 << 20):
            self.shm = shared_memory.SharedMemory(create=True, size=self.size)
            self.buf: Any = self.shm.buf
            self.ref = ("shm", self.shm.name)
        else:
            tmp = tempfile.gettempdir()
            if _free_bytes(tmp) < self.size:
                raise MemoryError(f"population evaluation needs {self.size / 2**20:.0f} MB of shared memory for "
                                  f"the population's weights; neither /dev/shm nor {tmp} has that much free")
            fd, self.path = tempfile.mkstemp(prefix="locobench-population-", dir=tmp)
            try:
                os.ftruncate(fd, self.size)
                self.mm = mmap.mmap(fd, self.size)
            finally:
                os.close(fd)
            self.buf = self.mm
            self.ref = ("file", self.path)

    @staticmethod
    def attach(ref: tuple[str, str]) -> Any:
        """A worker's view of the block: (an object to keep alive and close, its buffer)."""
        kind, name = ref
        if kind == "shm":
            shm = shared_memory.SharedMemory(name=name)  # registers with the parent's tracker: a no-op
            return shm, shm.buf
        with open(name, "r+b") as f:
            mm = mmap.mmap(f.fileno(), 0)
        return mm, mm

    def release(self) -> None:
        self.buf = None
        if self.shm is not None:
            self.shm.close()
            self.shm.unlink()
        if self.mm is not None:
            self.mm.close()
            os.unlink(self.path)


def _worker_main(conn, counter, body: Body, spec: PolicySpec, horizon: int, batch: int) -> None:
    """A persistent worker: per message, take jobs from the shared counter until none is left."""
    try:
        runner = LockstepRunner(body, spec, horizon, batch)
    except Exception:
        conn.send(("error", traceback.format_exc()))
        return
    conn.send(("ready", None))

    def take() -> int:
        with counter.get_lock():
            c = counter.value
            counter.value = c + 1
        return c

    ref, handle, buf = None, None, None
    while True:
        msg = conn.recv()
        if msg is None:
            break
        v = None  # views of the block from a call that failed must not keep it open
        try:
            block_ref, P, episodes, record = msg
            if block_ref != ref:  # the parent grew the block
                buf = None
                if handle is not None:
                    handle.close()
                handle, buf = _Block.attach(block_ref)
                ref = block_ref
            v = _views(buf, P, episodes, spec)
            cpu0 = time.process_time()
            rec = runner.run_jobs(v["flats"], v["seeds"], take, v["returns"], v["lengths"], record, v["order"])
            v = None
            conn.send(("ok", (rec, time.process_time() - cpu0)))
        except Exception:
            conn.send(("error", traceback.format_exc()))


class PopulationEvaluator:
    """Evaluates populations with ``workers`` persistent processes (1 = in this process).

    With several workers, weights and seeds are written once into a shared-memory
    block (grown as the population grows) and each worker takes the next waiting
    episode from a shared counter whenever one of its slots frees up; use as a
    context manager or call :meth:`close`.
    """

    def __init__(self, body: Body, spec: PolicySpec, horizon: int, workers: int | None = None,
                 batch: int = 48) -> None:
        self.body, self.spec, self.horizon = body, spec, int(horizon)
        self.workers = default_workers() if workers is None else int(workers)
        if self.workers < 1:
            raise ValueError(f"config 'workers'={workers!r} must be >= 1 (or null for all cores)")
        self._local: LockstepRunner | None = None
        self._procs: list[Any] = []
        self._conns: list[Any] = []
        self._shared: _Block | None = None
        if self.workers == 1:
            self._local = LockstepRunner(body, spec, horizon, batch)
        else:
            # fork: no re-import of the caller's __main__ and nothing to pickle; spawn elsewhere
            ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
            # the workers must share this process's resource tracker: one started by a worker would
            # unlink the shared block when that worker exits
            resource_tracker.ensure_running()
            self._counter = ctx.Value("q", 0)
            for _ in range(self.workers):
                parent, child = ctx.Pipe()
                p = ctx.Process(target=_worker_main, args=(child, self._counter, body, spec, horizon, batch),
                                daemon=True)
                p.start()
                self._procs.append(p)
                self._conns.append(parent)
            self._replies()

    def _replies(self) -> list[Any]:
        """One reply from every worker (all are read before an error is raised, to stay in step)."""
        msgs = [c.recv() for c in self._conns]
        errors = [payload for kind, payload in msgs if kind == "error"]
        if errors:
            raise RuntimeError(f"population evaluation worker failed:\n{errors[0]}")
        return [payload for _, payload in msgs]

    def _block(self, nbytes: int) -> _Block:
        if self._shared is None or self._shared.size < nbytes:
            self._release_block()
            self._shared = _Block(nbytes + nbytes // 4)
        return self._shared

    def _release_block(self) -> None:
        if self._shared is not None:
            self._shared.release()
            self._shared = None

    def evaluate(self, flats: np.ndarray, seeds: np.ndarray, record: tuple[int, int] | None = None,
                 priority: np.ndarray | None = None) -> ChunkResult:
        """Returns/lengths for every row of ``flats``; ``seeds`` is (P,) or (P, episodes); ``priority``
        (P,), e.g. expected episode lengths, sets the hand-out order (:func:`job_order`), not the results."""
        flats = np.asarray(flats, dtype=np.float64)
        P = len(flats)
        seeds = np.asarray(seeds, dtype=np.int64).reshape(P, -1)
        if self._local is not None:
            return self._local.run(flats, seeds, record, priority)
        order = job_order(priority, P, seeds.shape[1])  # checked before any work
        episodes = seeds.shape[1]
        block = self._block(_layout(P, episodes, self.spec)[1])
        v = _views(block.buf, P, episodes, self.spec)
        v["flats"][:], v["seeds"][:], v["order"][:] = flats, seeds, order  # flats cast as the slots would
        self._counter.value = 0
        for c in self._conns:
            c.send((block.ref, P, episodes, record))
        replies = self._replies()
        returns, lengths = job_totals(v["returns"].copy(), v["lengths"].copy(), P)
        del v
        obs: list[np.ndarray] | None = None
        if record is not None:
            rec = {i: o for r, _ in replies for i, o in r.items()}
            obs = [rec[i] for i in range(P)]
        return ChunkResult(returns, lengths, obs, float(sum(cpu for _, cpu in replies)))

    def close(self) -> None:
        for c in self._conns:
            try:
                c.send(None)
            except (BrokenPipeError, OSError):
                pass
        for p in self._procs:
            p.join(timeout=5)
            if p.is_alive():
                p.terminate()
        self._procs, self._conns = [], []
        self._release_block()

    def __enter__(self) -> "PopulationEvaluator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
