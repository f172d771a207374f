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
one short message per worker per generation (:class:`tasks.ipc.WorkerPool`, either transport). The
slots, the episode queue and the noise blocks are :mod:`tasks.lockstep`'s.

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

import dataclasses
import itertools
import multiprocessing as mp
import time
from collections.abc import Callable
from multiprocessing import resource_tracker
from typing import Any

import numpy as np

from algorithms.policies import PolicySpec, forward_plan
from tasks.base import Body, make_rng
from tasks.ipc import Layout, SharedBlock, WorkerPool
from tasks.lockstep import EpisodeQueue, NoiseBlocks, Slots, StepTimer, motor_noise, timed
from tasks.vector import (STAGE_VEL as _STAGE_VEL, BatchedBody, additive_gaussian_noise_std, default_workers,
                          fast_reset_is_exact)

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

    def __init__(self, body: Body, spec: PolicySpec, horizon: int, batch: int = 48,
                 timer: StepTimer | None = None) -> None:
        self.body, self.spec, self.horizon, self.timer = body, spec, int(horizon), timer
        self.batch = int(batch)
        if self.batch < 1:
            raise ValueError(f"lockstep 'batch'={batch!r} must be >= 1")
        self.bb = bb = BatchedBody(body, self.batch)  # model, reset scratch, Batch, and which reset / noise path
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
        noise = None if runner.noise_std is None else NoiseBlocks(B, body.act_dim, motor_noise(runner.noise_std))
        self.slots = Slots(B, EpisodeQueue(self._next_job, self._prepare, _PREFETCH), noise, self._place, self._move)
        self.returns, self.lengths = returns, lengths
        self.record = record is not None
        self.rec: dict[int, list[np.ndarray]] = {}  # individual -> inputs of its first episode
        self.rec_n, self.rec_stride = (0, 1) if record is None else (int(record[0]), max(1, int(record[1])))
        self.ctrl_log: dict[int, list[np.ndarray]] | None = {} if runner.log_ctrl else None

    def _next_job(self) -> int | None:
        """The next job handed out (None once every job is)."""
        c = int(self.take())
        if c >= self.n_jobs:
            return None
        return c if self.order is None else int(self.order[c])

    def _prepare(self, j: int) -> tuple:
        """Reset job ``j`` in the scratch data: (j, its generator, its first noise block, start state, obs)."""
        r = self.runner
        rng = make_rng(int(self.seeds[j % self.k, j // self.k]))
        state, obs = r.bb.reset_state(rng)
        # the first motor-noise block is drawn right after the reset noise, as the Gym env does
        noise = None if self.slots.noise is None else self.slots.noise.new(rng)
        return j, rng, noise, state, obs

    def _place(self, slot: int, rest: tuple) -> None:
        """The user part of :meth:`Slots.start`: the job's start state, weights, observation, hidden state."""
        state, obs = rest
        j = int(self.slots.episode[slot])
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

    def _move(self, src: int, dst: int) -> None:
        """Move the user part of slot ``src`` to slot ``dst``, physics state included."""
        state = self.runner.sim.state
        state[dst] = state[src]
        for arr in (self.obs, self.h, *self.params.values()):
            if arr is not None:
                arr[dst] = arr[src]

    def controls(self, a: np.ndarray, n: int) -> np.ndarray:
        """``data.ctrl`` of slots ``0..n-1`` from their clipped actions (module doc: motor noise)."""
        r, sl = self.runner, self.slots
        if r.plain_clip:
            return a
        if sl.noise is not None:
            t = sl.t[:n]
            jj = t % sl.noise.block
            sl.noise.refill((jj == 0) & (t > 0), sl.rngs)  # the next block of these episodes' draws
            return a + sl.noise.buf[np.arange(n), jj]
        return np.stack([np.asarray(r.body.ctrl_from_action(a[s], sl.rngs[s]), dtype=np.float64).reshape(-1)
                         for s in range(n)])

    def end(self, ended: np.ndarray, n: int) -> int:
        """Book the episodes in slots ``ended``, refill or compact; returns the new live count."""
        sl = self.slots
        for s in ended.tolist():
            j = sl.episode[s]
            self.returns[j], self.lengths[j] = sl.ret[s], sl.t[s]
        holes = sl.refill(ended.tolist())
        return sl.compact(holes, n) if holes else n

    def _record(self, obs: np.ndarray, t: np.ndarray) -> None:
        """Keep every ``rec_stride``-th input of the first episodes (job == individual), up to ``rec_n``."""
        for s in np.flatnonzero(t % self.rec_stride == 0).tolist():
            lst = self.rec.get(int(self.slots.episode[s]))
            if lst is not None and len(lst) < self.rec_n:
                lst.append(obs[s].copy())

    def _plans(self, n: int) -> tuple:
        """Prefix views of the live slots ``0..n-1`` and the plans on them (remade when ``n`` changes)."""
        r, sl, timer = self.runner, self.slots, self.runner.timer
        params = {k: v[:n] for k, v in self.params.items()}
        obs, ctrl_out = self.obs[:n], r.ctrl[:n]
        # a plain clip writes the actions straight into the batch's controls
        actions = ctrl_out if r.plain_clip else self.actions[:n]
        h = None if self.h is None else self.h[:n]
        forward = timed(timer, forward_plan(r.spec, params, obs, h, out=actions), "forward")
        outputs = timed(timer, r.body.lockstep_plan(r.sensordata[:n], actions, obs), "body_functions")
        ids = None if n == r.sim.nsim else r.ids[:n]
        return obs, sl.t[:n], sl.ret[:n], ctrl_out, h, forward, outputs, ids

    def run(self) -> None:
        r, T = self.runner, self.runner.horizon
        step = timed(r.timer, r.sim.step, "mujoco_step")
        end = timed(r.timer, self.end, "resets_and_refills")
        n = sum(self.slots.start(slot) for slot in range(self.B))
        size = -1
        while n:
            if n != size:
                size = n
                obs, t, ret, ctrl_out, h, forward, outputs, ids = self._plans(n)
            if self.record:
                self._record(obs, t)
            a, h_new = forward()  # = forward_batch(spec, params, obs, h, out=actions): clipped, float64
            ctrl = self.controls(a, n)
            if self.ctrl_log is not None:
                for s in range(n):
                    self.ctrl_log[self.slots.episode[s]].append(ctrl[s].copy())
            if ctrl is not ctrl_out:
                ctrl_out[:] = ctrl
            step(ids, 1, _STAGE_VEL)  # per slot in C: mj_step2, then mj_step1 at the new state
            reward, term = outputs()  # observation written into obs
            ret += reward
            t += 1
            if h is not None:
                h[:] = h_new
            term |= t >= T
            ended = term.nonzero()[0]
            if ended.size:
                n = end(ended, n)


def _layout(P: int, episodes: int, spec: PolicySpec) -> Layout:
    """The shared block's arrays. The weights are stored in the policy's inference dtype (the workers'
    slots copy them without a cast)."""
    return Layout([("flats", spec.np_dtype, (P, spec.n_params)), ("seeds", np.int64, (P, episodes)),
                   ("order", np.int64, (P * episodes,)), ("returns", np.float64, (P * episodes,)),
                   ("lengths", np.int64, (P * episodes,))])


class _EvalWorker:
    """A worker process's handler (:class:`tasks.ipc.WorkerPool`): per command, take jobs from the shared
    counter until none is left; the payload names the block and its shape, the reply is (recorded inputs,
    CPU seconds)."""

    def __init__(self, w: int, counter: Any, body: Body, spec: PolicySpec, horizon: int, batch: int) -> None:
        self.runner, self.counter, self.spec = LockstepRunner(body, spec, horizon, batch), counter, spec
        self.ref, self.keep, self.buf = None, None, None   # the block's name, its handle, its buffer

    def take(self) -> int:
        with self.counter.get_lock():
            c = self.counter.value
            self.counter.value = c + 1
        return c

    def handle(self, code: int, payload: Any) -> tuple[dict[int, np.ndarray], float]:
        block_ref, P, episodes, record = payload
        if block_ref != self.ref:  # the parent grew the block
            self.buf = None
            if self.keep is not None:
                self.keep.close()
            self.keep, self.buf = SharedBlock.attach(block_ref)
            self.ref = block_ref
        v = _layout(P, episodes, self.spec).views(self.buf)
        cpu0 = time.process_time()
        try:
            rec = self.runner.run_jobs(v["flats"], v["seeds"], self.take, v["returns"], v["lengths"], record,
                                       v["order"])
        finally:
            v = None  # views of the block must not keep it open
        return rec, time.process_time() - cpu0


_EVALUATE = 1  # the workers' one command: run the jobs of the block named in the payload


class PopulationEvaluator:
    """Evaluates populations with ``workers`` persistent processes (1 = in this process).

    With several workers, weights and seeds are written once into a shared-memory
    block (grown as the population grows) and each worker takes the next waiting
    episode from a shared counter whenever one of its slots frees up; use as a
    context manager or call :meth:`close`. ``ipc``: the workers' transport, "auto" / "fast" /
    "portable" (:mod:`tasks.ipc`; None: the ``LOCOBENCH_IPC`` variable, else auto).
    """

    def __init__(self, body: Body, spec: PolicySpec, horizon: int, workers: int | None = None,
                 batch: int = 48, ipc: str | None = None) -> None:
        self.body, self.spec, self.horizon = body, spec, int(horizon)
        self.workers = default_workers() if workers is None else int(workers)
        if self.workers < 1:
            raise ValueError(f"config 'workers'={workers!r} must be >= 1 (or null for all cores)")
        self._local: LockstepRunner | None = None
        self._pool: WorkerPool | None = None
        self._shared: SharedBlock | None = None
        if self.workers == 1:
            self._local = LockstepRunner(body, spec, horizon, batch)
        else:
            # fork: no re-import of the caller's __main__ and nothing to pickle; spawn elsewhere
            start = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
            # the workers must share this process's resource tracker: one started by a worker would
            # unlink the shared block when that worker exits
            resource_tracker.ensure_running()
            self._counter = mp.get_context(start).Value("q", 0)
            self._pool = WorkerPool(self.workers, _EvalWorker, (self._counter, body, spec, horizon, batch), ipc=ipc,
                                    what="population evaluation worker", start_method=start)
            self._pool.started()

    def _block(self, nbytes: int) -> SharedBlock:
        if self._shared is None or self._shared.size < nbytes:
            self._release_block()
            self._shared = SharedBlock.named(nbytes + nbytes // 4, "population evaluation (the population's weights)",
                                             "locobench-population-")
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
        layout = _layout(P, episodes, self.spec)
        block = self._block(layout.nbytes)
        v = layout.views(block.buf)
        v["flats"][:], v["seeds"][:], v["order"][:] = flats, seeds, order  # flats cast as the slots would
        self._counter.value = 0
        self._pool.send(_EVALUATE, (block.ref, P, episodes, record))
        replies = self._pool.replies()
        returns, lengths = job_totals(v["returns"].copy(), v["lengths"].copy(), P)
        del v
        obs: list[np.ndarray] | None = None
        if record is not None:
            rec = {i: o for r, _ in replies for i, o in r.items()}
            obs = [rec[i] for i in range(P)]
        return ChunkResult(returns, lengths, obs, float(sum(cpu for _, cpu in replies)))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None
        self._release_block()

    def __enter__(self) -> "PopulationEvaluator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
