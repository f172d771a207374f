"""Lockstep batched evaluation of a population on a thesis :class:`~tasks.base.Body`.

Per control step there is one batched :func:`~algorithms.policies.forward_batch`
for every live individual of a chunk, MuJoCo stepping in C (``mj_step2`` then
``mj_step1``, :func:`tasks.base.physics_step`'s order), and the Body's
vectorised ``observation/reward/terminated`` over the stacked ``sensordata``.
An individual that terminates leaves the batch and the next waiting one is
reset into its slot (so the batch stays full until the queue is empty).
Persistent worker processes each hold ``batch`` MjData and run whole episodes
for their chunk, so there is one message per worker per generation.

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

from algorithms.policies import PolicySpec, forward_batch
from tasks.base import Body, make_rng, reset_episode

_NOISE_BLOCK = 256  # motor-noise draws per block (any block size gives the same numbers)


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

    ``batch`` slots step together; when an individual's episode ends, the next
    waiting one is reset into its slot, so the batch stays full until the queue
    is empty (the per-step Python cost is shared by ``batch`` individuals).
    """

    def __init__(self, body: Body, spec: PolicySpec, horizon: int, batch: int = 48) -> None:
        self.body, self.spec, self.horizon = body, spec, int(horizon)
        self.batch = int(batch)
        if self.batch < 1:
            raise ValueError(f"lockstep 'batch'={batch!r} must be >= 1")
        self.model = body.make_model()
        self.datas: list[mujoco.MjData] = []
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
        r, n, rec = self._jobs(flats, ind, job_seeds, record)
        returns = np.bincount(ind, weights=r, minlength=k)
        lengths = np.bincount(ind, weights=n, minlength=k).astype(np.int64)
        observations = None if rec is None else [np.asarray(rec[j]).reshape(len(rec[j]), -1) for j in range(k)]
        return ChunkResult(returns, lengths, observations, time.process_time() - cpu0)

    def _jobs(self, flats, ind, job_seeds, record):
        body, model, spec, T = self.body, self.model, self.spec, self.horizon
        J = len(ind)
        B = min(self.batch, J)
        while len(self.datas) < B:
            self.datas.append(mujoco.MjData(model))
        datas = self.datas[:B]
        ctrl_views = [d.ctrl for d in datas]
        sd_views = [d.sensordata for d in datas]
        sdbuf = np.empty((B, model.nsensordata))
        ctrl_log = None if not self.log_ctrl else [[] for _ in range(J)]
        step1, step2 = mujoco.mj_step1, mujoco.mj_step2
        act_dim, std, block = body.act_dim, self.noise_std, _NOISE_BLOCK
        returns, lengths = np.zeros(J), np.zeros(J, dtype=np.int64)
        rec = None
        if record is not None:
            rec_n, rec_stride = int(record[0]), max(1, int(record[1]))
            rec = [[] for _ in range(J)]
        blocks = spec.unflatten(flats)
        params = {name: np.zeros((B,) + v.shape[1:]) for name, v in blocks.items()}
        obs = np.zeros((B, body.obs_dim))
        h = np.zeros((B, spec.recurrent)) if spec.recurrent else None
        slot_job = np.full(B, -1, dtype=np.int64)
        slot_t = np.zeros(B, dtype=np.int64)
        rngs: list[Any] = [None] * B
        noise = np.zeros((B, block, act_dim)) if std is not None else None
        next_job = 0

        def start(slot: int) -> None:
            nonlocal next_job
            if next_job >= J:
                slot_job[slot] = -1
                return
            j = next_job
            next_job += 1
            rng = make_rng(int(job_seeds[j]))
            reset_episode(body, model, datas[slot], rng)
            for name, v in blocks.items():
                params[name][slot] = v[ind[j]]
            obs[slot] = body.observation(sd_views[slot])
            if h is not None:
                h[slot] = 0.0
            slot_job[slot], slot_t[slot], rngs[slot] = j, 0, rng
            if std is not None:
                noise[slot] = rng.normal(0.0, std, size=(block, act_dim))

        for slot in range(B):
            start(slot)
        live = np.flatnonzero(slot_job >= 0)
        while live.size:
            if rec is not None:
                for sl in live[slot_t[live] % rec_stride == 0]:
                    lst = rec[slot_job[sl]]
                    if len(lst) < rec_n:
                        lst.append(obs[sl].copy())
            if live.size == B:
                act, h_new = forward_batch(spec, params, obs, h)
            else:  # queue empty: only the live slots
                act, h_new = forward_batch(spec, {n: v[live] for n, v in params.items()}, obs[live],
                                           None if h is None else h[live])
                full = np.zeros((B, act.shape[1]))
                full[live] = act
                act = full
                if h is not None:
                    hf = np.zeros_like(h)
                    hf[live] = h_new
                    h_new = hf
            a = act if live.size == B else act[live]  # forward_batch output is already clipped to [-1, 1]
            lv = live.tolist()
            if self.plain_clip:
                ctrl = a
            elif std is not None:
                jj = slot_t[live] % block
                for sl in live[(jj == 0) & (slot_t[live] > 0)].tolist():  # next block of this episode's draws
                    noise[sl] = rngs[sl].normal(0.0, std, size=(block, act_dim))
                ctrl = a + noise[live, jj]
            else:
                ctrl = np.stack([np.asarray(body.ctrl_from_action(a[r], rngs[sl]), dtype=np.float64).reshape(-1)
                                 for r, sl in enumerate(lv)])
            if ctrl_log is not None:
                for r, sl in enumerate(lv):
                    ctrl_log[slot_job[sl]].append(ctrl[r].copy())
            for r, sl in enumerate(lv):  # the only per-individual Python: set ctrl, step2, step1, read sensors
                ctrl_views[sl][:] = ctrl[r]
                d = datas[sl]
                step2(model, d)
                step1(model, d)
                sdbuf[r] = sd_views[sl]
            sd = sdbuf[:len(lv)]
            rew = body.reward(sd, a)
            term = np.asarray(body.terminated(sd), dtype=bool).reshape(-1)
            jobs = slot_job[live]
            returns[jobs] += rew
            lengths[jobs] += 1
            slot_t[live] += 1
            obs[live] = body.observation(sd)
            if h is not None:
                h[live] = h_new[live]
            done = live[term | (slot_t[live] >= T)]
            for sl in done.tolist():
                start(sl)
            if done.size:
                live = np.flatnonzero(slot_job >= 0)
        if ctrl_log is not None:
            self.ctrl_log = [(int(job_seeds[j]), np.asarray(c).reshape(len(c), -1)) for j, c in enumerate(ctrl_log)]
        return returns, lengths, rec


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
