"""Lockstep batched evaluation of a population on a thesis :class:`~tasks.base.Body`.

Per control step there is one batched :func:`~algorithms.policies.forward_batch`
for every live individual of a chunk, MuJoCo stepping in C (``mj_step2`` then
``mj_step1``, :func:`tasks.base.physics_step`'s order), and the Body's
vectorised ``observation/reward/terminated`` over the stacked ``sensordata``.
Individuals that terminate leave the batch (the batch is compacted when a
quarter of it is dead). Persistent worker processes each hold MjData for their
chunk and run whole episodes, so there is one message per chunk per generation.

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
import traceback
from typing import Any

import mujoco
import numpy as np

from algorithms.policies import PolicySpec, forward_batch
from tasks.base import Body, make_rng, reset_episode

_NOISE_BLOCK = 256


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


class LockstepRunner:
    """Runs whole episodes for a chunk of individuals in lockstep (one process)."""

    def __init__(self, body: Body, spec: PolicySpec, horizon: int, max_batch: int = 512) -> None:
        self.body, self.spec, self.horizon = body, spec, int(horizon)
        self.max_batch = int(max_batch)
        self.model = body.make_model()
        self.datas: list[mujoco.MjData] = []
        self.noise_std = additive_gaussian_noise_std(body)
        self.plain_clip = type(body).ctrl_from_action is Body.ctrl_from_action

    def _ensure(self, k: int) -> None:
        while len(self.datas) < k:
            self.datas.append(mujoco.MjData(self.model))

    def run(self, flats: np.ndarray, seeds: np.ndarray, record: tuple[int, int] | None = None) -> ChunkResult:
        """``flats`` (k, n_params); ``seeds`` (k, episodes). ``record`` = (max samples, stride)."""
        flats = np.asarray(flats, dtype=np.float64)
        seeds = np.asarray(seeds, dtype=np.int64).reshape(len(flats), -1)
        k = len(flats)
        returns, lengths = np.zeros(k), np.zeros(k, dtype=np.int64)
        observations: list[np.ndarray] | None = [] if record is not None else None
        for lo in range(0, k, self.max_batch):  # bounded MjData count per process
            sl = slice(lo, min(k, lo + self.max_batch))
            for e in range(seeds.shape[1]):
                r, n, obs = self._episodes(flats[sl], seeds[sl, e], record if e == 0 else None)
                returns[sl] += r
                lengths[sl] += n
                if e == 0 and observations is not None:
                    observations.extend(obs)
        return ChunkResult(returns, lengths, observations)

    def _episodes(self, flats, seeds, record):
        body, model, spec, T = self.body, self.model, self.spec, self.horizon
        k = len(flats)
        self._ensure(k)
        datas = self.datas[:k]
        rngs = [make_rng(int(s)) for s in seeds]
        for d, rng in zip(datas, rngs):
            reset_episode(body, model, d, rng)
        ctrl_views = [d.ctrl for d in datas]
        sd_views = [d.sensordata for d in datas]
        step1, step2 = mujoco.mj_step1, mujoco.mj_step2
        obs = body.observation(np.stack(sd_views))
        returns, lengths = np.zeros(k), np.zeros(k, dtype=np.int64)
        rec = None
        if record is not None:
            rec_n, rec_stride = int(record[0]), max(1, int(record[1]))
            rec = [[] for _ in range(k)]
        noise = None
        if self.noise_std is not None:
            noise = [rng.normal(0.0, self.noise_std, size=(_NOISE_BLOCK, body.act_dim)) for rng in rngs]

        batch = np.arange(k)                  # individual of each batch row
        params = {n: np.ascontiguousarray(v) for n, v in spec.unflatten(flats).items()}  # rows = batch
        live = np.arange(k)                   # live batch rows
        h = np.zeros((k, spec.recurrent)) if spec.recurrent else None
        t = 0
        while live.size and t < T:
            if rec is not None and t % rec_stride == 0:
                for row in live:
                    lst = rec[batch[row]]
                    if len(lst) < rec_n:
                        lst.append(obs[row].copy())
            act, h_new = forward_batch(spec, params, obs, h)
            ids = batch[live]
            a = np.clip(act[live], -1.0, 1.0)
            if self.plain_clip:
                ctrl = a
            elif noise is not None:
                j = t % _NOISE_BLOCK
                if j == 0 and t > 0:
                    for i in ids:
                        noise[i] = rngs[i].normal(0.0, self.noise_std, size=(_NOISE_BLOCK, body.act_dim))
                ctrl = a + np.stack([noise[i][j] for i in ids])
            else:
                ctrl = np.stack([np.asarray(body.ctrl_from_action(a[r], rngs[i]), dtype=np.float64).reshape(-1)
                                 for r, i in enumerate(ids)])
            for r, i in enumerate(ids.tolist()):
                ctrl_views[i][:] = ctrl[r]
                d = datas[i]
                step2(model, d)
                step1(model, d)
            sd = np.stack([sd_views[i] for i in ids.tolist()])
            rew = body.reward(sd, a)
            term = np.asarray(body.terminated(sd), dtype=bool).reshape(-1)
            returns[ids] += rew
            lengths[ids] += 1
            t += 1
            obs[live] = body.observation(sd)
            if h is not None:
                h[live] = h_new[live]
            live = live[~(term | (t >= T))]
            if live.size and live.size < 0.75 * len(batch):  # compact the batch
                batch, obs = batch[live], obs[live]
                params = {name: v[live] for name, v in params.items()}
                h = None if h is None else h[live]
                live = np.arange(len(batch))
        observations = None if rec is None else [np.asarray(r).reshape(len(r), -1) for r in rec]
        return returns, lengths, observations


def _worker_main(conn, body: Body, spec: PolicySpec, horizon: int) -> None:
    try:
        runner = LockstepRunner(body, spec, horizon)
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

    def __init__(self, body: Body, spec: PolicySpec, horizon: int, workers: int | None = None) -> None:
        self.body, self.spec, self.horizon = body, spec, int(horizon)
        self.workers = default_workers() if workers is None else int(workers)
        if self.workers < 1:
            raise ValueError(f"config 'workers'={workers!r} must be >= 1 (or null for all cores)")
        self._local: LockstepRunner | None = None
        self._procs: list[Any] = []
        self._conns: list[Any] = []
        if self.workers == 1:
            self._local = LockstepRunner(body, spec, horizon)
        else:
            # fork: no re-import of the caller's __main__ and nothing to pickle; spawn elsewhere
            ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
            for _ in range(self.workers):
                parent, child = ctx.Pipe()
                p = ctx.Process(target=_worker_main, args=(child, body, spec, horizon), daemon=True)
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
        for w, idx in active:
            res: ChunkResult = self._check(self._conns[w].recv())
            returns[idx], lengths[idx] = res.returns, res.lengths
            if res.observations is not None:
                for j, i in enumerate(idx):
                    obs[i] = res.observations[j]
        return ChunkResult(returns, lengths, obs if record is not None else None)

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
