"""Lockstep batched evaluation of a population on a thesis :class:`~tasks.base.Body`.

Per control step there is one batched :func:`~algorithms.policies.forward_batch`
for every live individual of a chunk, one ``mujoco.batch.Batch.step`` that runs
``mj_step2`` then ``mj_step1`` (:func:`tasks.base.physics_step`'s order) for
all of them in C, and the Body's vectorised ``observation/reward/terminated``
over the batch's stacked ``sensordata``; there is no Python per individual.
An individual that terminates leaves the batch and the next waiting one is
reset into its slot (so the batch stays full until the queue is empty).
Persistent worker processes each hold one ``batch``-slot Batch and run whole
episodes for their chunk, so there is one message per worker per generation.

Episode ``e`` of individual ``i`` in generation ``g`` of a run with seed ``s``
uses the Gym seed :func:`episode_seed` ``(s, g, i, e)``: its return is exactly
the return ``tasks.gym_env.BodyEnv`` gives that policy after ``reset(seed=...)``,
for any number of workers (chunks are strided and each row's arithmetic is
independent of the batch it is in).

Motor noise: a body that keeps the default ``ctrl_from_action`` (clip) is
clipped in one vectorised call; a body whose ``ctrl_from_action`` is verified
(:func:`additive_gaussian_noise_std`) to be ``clip(a) + rng.normal(0, std, act_dim)``
gets its noise pre-drawn per episode in blocks (numpy draws the identical
sequence); any other body is called per individual with its own generator.
"""
from __future__ import annotations

import dataclasses
import multiprocessing as mp
import os
import time
import traceback
from typing import Any

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from algorithms.policies import PolicySpec, forward_batch
from tasks.base import Body, make_rng, reset_episode

_NOISE_BLOCK = 256  # motor-noise draws per block (any block size gives the same numbers)
_INTEGRATION = mujoco.mjtState.mjSTATE_INTEGRATION
_STAGE_VEL = mujoco.mjtStage.mjSTAGE_VEL


def episode_seed(seed: int, generation: int, index: int, episode: int = 0) -> int:
    """The Gym reset seed of one training episode (below the evaluation seed range)."""
    state = np.random.SeedSequence([int(seed), int(generation), int(index), int(episode)]).generate_state(1)
    return int(state[0]) % 999_999_937


def additive_gaussian_noise_std(body: Body) -> float | None:
    """``std`` if ``body.ctrl_from_action(a, rng)`` equals ``clip(a) + rng.normal(0, std, act_dim)``
    bit for bit (checked on random in- and out-of-range actions, generator states included), else None."""
    std = getattr(body, "motor_noise_std", None)
    if std is None or type(body).ctrl_from_action is Body.ctrl_from_action:
        return None
    probe = np.random.default_rng(12345)
    for trial in range(6):
        a = probe.uniform(-2.0, 2.0, size=body.act_dim)
        r1, r2 = make_rng(777 + trial), make_rng(777 + trial)
        c1 = np.asarray(body.ctrl_from_action(a.copy(), r1), dtype=np.float64).reshape(-1)
        c2 = np.clip(a, -1.0, 1.0) + r2.normal(0.0, std, size=body.act_dim)
        if c1.shape != c2.shape or not np.array_equal(c1, c2) or r1.bit_generator.state != r2.bit_generator.state:
            return None
    return float(std)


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
        self.model = body.make_model()
        self.scratch = mujoco.MjData(self.model)  # resets run here; the state is then copied into a slot
        self.sim = mjbatch.Batch(self.model, self.batch, nthread=1, persistent=True)
        self.ctrl, self.sensordata = self.sim.bind("ctrl"), self.sim.bind("sensordata")
        self.ids = np.arange(self.batch, dtype=np.int32)
        self.noise_std = additive_gaussian_noise_std(body)
        self.plain_clip = type(body).ctrl_from_action is Body.ctrl_from_action
        #: perf only: keep (episode seed, applied controls) of every episode of the last run
        self.log_ctrl = False
        self.ctrl_log: list[tuple[int, np.ndarray]] = []

    def run(self, flats: np.ndarray, seeds: np.ndarray, record: tuple[int, int] | None = None) -> ChunkResult:
        """``flats`` (k, n_params); ``seeds`` (k, episodes). ``record`` = (max samples, stride)."""
        flats = np.asarray(flats, dtype=np.float64)
        seeds = np.asarray(seeds, dtype=np.int64).reshape(len(flats), -1)
        k, episodes = seeds.shape
        cpu0 = time.process_time()
        # job j = episode j // k of individual j % k (first episodes first: they record inputs)
        ind = np.tile(np.arange(k), episodes)
        job_seeds = seeds.T.reshape(-1)
        jobs = _Jobs(self, flats, ind, job_seeds, record)
        jobs.run()
        if jobs.ctrl_log is not None:
            self.ctrl_log = [(int(job_seeds[j]), np.asarray(c).reshape(len(c), -1)) for j, c in enumerate(jobs.ctrl_log)]
        returns = np.bincount(ind, weights=jobs.returns, minlength=k)
        lengths = np.bincount(ind, weights=jobs.lengths, minlength=k).astype(np.int64)
        rec = jobs.rec
        observations = None if rec is None else [np.asarray(rec[j]).reshape(len(rec[j]), -1) for j in range(k)]
        return ChunkResult(returns, lengths, observations, time.process_time() - cpu0)


class _Jobs:
    """One :meth:`LockstepRunner.run`: the episode queue and the per-slot arrays (row = slot)."""

    def __init__(self, runner: LockstepRunner, flats: np.ndarray, ind: np.ndarray, job_seeds: np.ndarray,
                 record: tuple[int, int] | None) -> None:
        body, spec = runner.body, runner.spec
        self.runner, self.ind, self.job_seeds = runner, ind, job_seeds
        self.B = B = min(runner.batch, len(ind))
        self.blocks = spec.unflatten(flats)
        self.params = {name: np.zeros((B,) + v.shape[1:]) for name, v in self.blocks.items()}
        self.obs = np.zeros((B, body.obs_dim))
        self.h = np.zeros((B, spec.recurrent)) if spec.recurrent else None
        self.job = np.full(B, -1, dtype=np.int64)  # the job (episode) in each slot
        self.t = np.zeros(B, dtype=np.int64)       # steps taken in it
        self.ret = np.zeros(B)                     # its return so far, summed step by step as the Gym loop does
        self.rngs: list[Any] = [None] * B
        self.noise = None if runner.noise_std is None else np.zeros((B, _NOISE_BLOCK, body.act_dim))
        self.returns, self.lengths = np.zeros(len(ind)), np.zeros(len(ind), dtype=np.int64)
        self.rec = None if record is None else [[] for _ in ind]
        self.rec_n, self.rec_stride = (0, 1) if record is None else (int(record[0]), max(1, int(record[1])))
        self.ctrl_log = [[] for _ in ind] if runner.log_ctrl else None
        self.next_job = 0

    def start(self, slot: int) -> bool:
        """Reset the next waiting episode into ``slot`` (False if none is left)."""
        if self.next_job >= len(self.ind):
            return False
        r, j = self.runner, self.next_job
        self.next_job += 1
        rng = make_rng(int(self.job_seeds[j]))
        reset_episode(r.body, r.model, r.scratch, rng)
        mujoco.mj_getState(r.model, r.scratch, r.sim.state[slot], _INTEGRATION)
        for name, v in self.blocks.items():
            self.params[name][slot] = v[self.ind[j]]
        self.obs[slot] = r.body.observation(r.scratch.sensordata)
        if self.h is not None:
            self.h[slot] = 0.0
        self.job[slot], self.t[slot], self.ret[slot], self.rngs[slot] = j, 0, 0.0, rng
        if self.noise is not None:
            self.noise[slot] = rng.normal(0.0, r.noise_std, size=(_NOISE_BLOCK, r.body.act_dim))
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
                h = None if self.h is None else self.h[:n]
                ids = None if n == sim.nsim else r.ids[:n]
            if self.rec is not None:
                for sl in np.flatnonzero(t % self.rec_stride == 0).tolist():
                    lst = self.rec[self.job[sl]]
                    if len(lst) < self.rec_n:
                        lst.append(obs[sl].copy())
            a, h_new = forward_batch(spec, params, obs, h)
            ctrl = self.controls(a, n)  # forward_batch output is already clipped to [-1, 1]
            if self.ctrl_log is not None:
                for sl in range(n):
                    self.ctrl_log[self.job[sl]].append(ctrl[sl].copy())
            ctrl_out[:] = ctrl
            sim.step(ids, 1, _STAGE_VEL)  # per slot in C: mj_step2, then mj_step1 at the new state
            ret += body.reward(sd, a)
            t += 1
            obs[:] = body.observation(sd)
            if h is not None:
                h[:] = h_new
            ended = np.flatnonzero(np.asarray(body.terminated(sd), dtype=bool).reshape(-1) | (t >= T))
            if ended.size:
                n = self.end(ended, n)


def _worker_main(conn, body: Body, spec: PolicySpec, horizon: int, batch: int) -> None:
    try:
        runner = LockstepRunner(body, spec, horizon, batch)
    except Exception:
        conn.send(("error", traceback.format_exc()))
        return
    conn.send(("ready", None))
    while True:
        msg = conn.recv()
        if msg is None:
            break
        try:
            conn.send(("ok", runner.run(*msg)))
        except Exception:
            conn.send(("error", traceback.format_exc()))


def default_workers() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - non-Linux
        return os.cpu_count() or 1


class PopulationEvaluator:
    """Evaluates populations with ``workers`` persistent processes (1 = in this process).

    Individual ``i`` goes to worker ``i % workers``; use as a context manager or call :meth:`close`.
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
        if self.workers == 1:
            self._local = LockstepRunner(body, spec, horizon, batch)
        else:
            # fork: no re-import of the caller's __main__ and nothing to pickle; spawn elsewhere
            ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
            for _ in range(self.workers):
                parent, child = ctx.Pipe()
                p = ctx.Process(target=_worker_main, args=(child, body, spec, horizon, batch), daemon=True)
                p.start()
                self._procs.append(p)
                self._conns.append(parent)
            for c in self._conns:
                self._check(c.recv())

    @staticmethod
    def _check(msg):
        kind, payload = msg
        if kind == "error":
            raise RuntimeError(f"population evaluation worker failed:\n{payload}")
        return payload

    def evaluate(self, flats: np.ndarray, seeds: np.ndarray,
                 record: tuple[int, int] | None = None) -> ChunkResult:
        """Returns/lengths for every row of ``flats``; ``seeds`` is (P,) or (P, episodes)."""
        flats = np.asarray(flats, dtype=np.float64)
        P = len(flats)
        seeds = np.asarray(seeds, dtype=np.int64).reshape(P, -1)
        if self._local is not None:
            return self._local.run(flats, seeds, record)
        chunks = [np.arange(w, P, self.workers) for w in range(self.workers)]
        active = [(w, idx) for w, idx in enumerate(chunks) if idx.size]
        for w, idx in active:
            self._conns[w].send((flats[idx], seeds[idx], record))
        returns, lengths = np.zeros(P), np.zeros(P, dtype=np.int64)
        obs: list[np.ndarray | None] = [None] * P
        cpu = 0.0
        for w, idx in active:
            res: ChunkResult = self._check(self._conns[w].recv())
            returns[idx], lengths[idx] = res.returns, res.lengths
            cpu += res.cpu_s
            if res.observations is not None:
                for j, i in enumerate(idx):
                    obs[i] = res.observations[j]
        return ChunkResult(returns, lengths, obs if record is not None else None, cpu)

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

    def __enter__(self) -> "PopulationEvaluator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
