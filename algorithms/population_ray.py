"""The EA's population evaluation spread over Ray actors, on one machine or many.

:class:`RayPopulationEvaluator` has :class:`~algorithms.population_eval.PopulationEvaluator`'s
interface. Each actor holds one :class:`~algorithms.population_eval.LockstepRunner` (its body's
``mujoco.batch`` slots) for the whole run. Per generation the weights go into Ray's object store
once; the episodes, in the hand-out order of :func:`~algorithms.population_eval.job_order`, are
cut into chunks that the actors take one at a time as they finish (so a slow node takes fewer),
and each chunk's returns and lengths come back. An episode's return depends only on its weights
and seed, not on the chunk, the actor or the node that ran it, so the results are those of the
local evaluator bit for bit, for any number and placement of actors (tests).

A lost actor (its node removed or dead) fails its chunk with an actor error: the chunk goes back
to the queue for the surviving actors, and a replacement actor is requested where the cluster
has room. Only when no actor is left and none can be placed does :meth:`evaluate` raise.
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np

from algorithms.policies import PolicySpec
from algorithms.population_eval import ChunkResult, LockstepRunner, job_order, job_totals
from algorithms.ray_pool import ActorPool
from tasks.base import Body

#: chunks per actor and generation: more balance the load at the end of a generation, fewer cost
#: fewer round trips (each chunk is one actor call)
CHUNKS_PER_ACTOR = 4


class _Actor:
    """One Ray actor: a lockstep runner that evaluates chunks of a generation's episodes."""

    def __init__(self, body: Body, spec: PolicySpec, horizon: int, batch: int) -> None:
        self.runner = LockstepRunner(body, spec, horizon, batch)

    def run_chunk(self, flats: np.ndarray, seeds: np.ndarray, jobs: np.ndarray,
                  record: tuple[int, int] | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict, float]:
        """Episodes ``jobs`` (job ``j``: episode ``j // k`` of individual ``j % k``): their returns and
        lengths, the recorded inputs of the first episodes among them, and the CPU seconds spent."""
        cpu0 = time.process_time()
        n = int(seeds.size)
        returns, lengths = np.zeros(n), np.zeros(n, dtype=np.int64)
        order = np.full(n, -1, dtype=np.int64)
        order[: len(jobs)] = jobs
        positions = iter(range(len(jobs)))
        rec = self.runner.run_jobs(flats, seeds, lambda: next(positions, n), returns, lengths, record, order)
        return returns[jobs], lengths[jobs], jobs, rec, time.process_time() - cpu0

    def pid(self) -> int:
        import os
        return os.getpid()


class RayPopulationEvaluator:
    """Evaluates populations on ``actors`` Ray actors (module doc); use as a context manager or call
    :meth:`close`. Connects to the running Ray instance (``ray.init`` must have been called, as the
    harness's Ray backend does)."""

    def __init__(self, body: Body, spec: PolicySpec, horizon: int, actors: int, batch: int = 48,
                 cpus_per_actor: float = 1.0) -> None:
        import ray

        self._ray = ray
        self.n_actors = int(actors)
        self.pool = ActorPool(_Actor, (body, spec, int(horizon), int(batch)), self.n_actors,
                              "population evaluation", cpus_per_actor)

    @property
    def lost(self) -> int:
        """Actors lost so far (their chunks were rerun elsewhere)."""
        return self.pool.lost

    def _chunks(self, order: np.ndarray) -> list[np.ndarray]:
        size = max(1, -(-len(order) // (CHUNKS_PER_ACTOR * self.n_actors)))
        return [order[i:i + size] for i in range(0, len(order), size)]

    def evaluate(self, flats: np.ndarray, seeds: np.ndarray, record: tuple[int, int] | None = None,
                 priority: np.ndarray | None = None) -> ChunkResult:
        """Returns/lengths for every row of ``flats`` (as :meth:`PopulationEvaluator.evaluate`)."""
        flats = np.asarray(flats, dtype=np.float64)
        P = len(flats)
        seeds = np.asarray(seeds, dtype=np.int64).reshape(P, -1)
        order = job_order(priority, P, seeds.shape[1])
        returns, lengths = np.zeros(seeds.size), np.zeros(seeds.size, dtype=np.int64)
        refs = (self._ray.put(flats), self._ray.put(seeds))
        rec: dict[int, np.ndarray] = {}
        cpu = [0.0]

        def take(jobs: np.ndarray, result: tuple) -> None:
            r, n, j, part, c = result
            returns[j], lengths[j] = r, n
            rec.update(part)
            cpu[0] += c

        self.pool.drain(self._chunks(order), lambda actor, jobs: actor.run_chunk.remote(*refs, jobs, record), take)
        tot_r, tot_l = job_totals(returns, lengths, P)
        obs = None if record is None else [rec[i] for i in range(P)]
        return ChunkResult(tot_r, tot_l, obs, cpu[0])

    def close(self) -> None:
        self.pool.close()

    def __enter__(self) -> "RayPopulationEvaluator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def population_evaluator(layout: Any, body: Body, spec: PolicySpec, horizon: int, workers: int | None,
                         batch: int) -> Any:
    """The evaluator a run's :class:`~algorithms.base.Layout` asks for: Ray actors when it spreads the run
    over a cluster, else the local :class:`~algorithms.population_eval.PopulationEvaluator` (``workers``
    processes; None: the layout's cores, else its default). The numbers are the same either way."""
    from algorithms.population_eval import PopulationEvaluator

    if layout is not None and layout.spread:
        return TimedEvaluator(RayPopulationEvaluator(body, spec, horizon, actors=int(layout.cores), batch=batch))
    if workers is None and layout is not None and layout.cores is not None:
        workers = int(layout.cores)
    return TimedEvaluator(PopulationEvaluator(body, spec, horizon, workers, batch))


class TimedEvaluator:
    """An evaluator that also sums the wall seconds of its :meth:`evaluate` calls (``seconds``), counts
    them (``calls``: each is one round trip to the actors of a spread run) and the individuals evaluated
    (``rows``): the parallel part of an EA run, which the cluster planner (bench.run.cluster) reads from
    provenance."""

    def __init__(self, inner: Any) -> None:
        self.inner, self.seconds, self.calls, self.rows = inner, 0.0, 0, 0

    def evaluate(self, flats: np.ndarray, *args: Any, **kwargs: Any) -> ChunkResult:
        t0 = time.perf_counter()
        try:
            return self.inner.evaluate(flats, *args, **kwargs)
        finally:
            self.seconds += time.perf_counter() - t0
            self.calls += 1
            self.rows += len(flats)

    def close(self) -> None:
        self.inner.close()

    def __enter__(self) -> "TimedEvaluator":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
