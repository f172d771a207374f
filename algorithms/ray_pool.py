"""Ray actors that join once started and whose lost work is redone by the others.

The EA's population evaluation (algorithms.population_ray) and PPO's rollouts
(algorithms.ppo_rollout_ray) hand out pure work items -- episodes whose results depend only on the
weights and seeds -- to actors of one class. :class:`ActorPool` holds those actors: each is asked
for at the start (or as a replacement) and joins once its first call (``pid()``) answers, so a
cluster without room for all of them leaves the work to those that started. :meth:`drain` gives
items to idle actors until every result is back; an item whose actor was lost (its node removed or
dead) goes back to the queue for the others, since rerunning it gives the same numbers.
"""
from __future__ import annotations

import collections
import time
from collections.abc import Callable, Iterable
from typing import Any

#: seconds to wait for an actor to start when none is running
REPLACEMENT_TIMEOUT_S = 60.0


class ActorPool:
    """``n`` actors of ``actor_cls`` (a plain class with a ``pid()`` method) built with ``args``; ``what``
    names the work in errors. Needs a running Ray instance."""

    def __init__(self, actor_cls: type, args: tuple, n: int, what: str, cpus_per_actor: float = 1.0) -> None:
        import ray

        if int(n) < 1:
            raise ValueError(f"actors={n!r} must be >= 1")
        if not ray.is_initialized():
            raise RuntimeError(f"{what} on Ray actors needs a running Ray instance (ray.init)")
        self._ray, self.what, self.n = ray, what, int(n)
        self._cls = ray.remote(num_cpus=cpus_per_actor, max_restarts=0)(actor_cls)
        self._args = args
        self.actors: list[Any] = []
        self.pending: dict[Any, Any] = {}   # actors not yet started: their first call -> actor
        self.lost = 0                       # actors lost so far (their items were redone elsewhere)
        self.get_s = 0.0                    # seconds spent fetching results (the gather's share)
        for _ in range(self.n):
            self.request()

    def request(self) -> None:
        """Ask the cluster for one more actor; it joins once it has started."""
        actor = self._cls.remote(*self._args)
        self.pending[actor.pid.remote()] = actor

    def arrived(self) -> list:
        """Actors that have started since the last look."""
        if not self.pending:
            return []
        ready, _ = self._ray.wait(list(self.pending), num_returns=len(self.pending), timeout=0)
        out = [self.pending.pop(r) for r in ready]
        self.actors.extend(out)
        return out

    def wait_for_one(self, timeout: float = REPLACEMENT_TIMEOUT_S) -> list:
        """No actor is running (none started yet, or every one was lost): wait for one to start."""
        ready, _ = self._ray.wait(list(self.pending), num_returns=1, timeout=timeout)
        if not ready:
            raise RuntimeError(f"{self.what}: no Ray actor started within {timeout:.0f} s ({self.lost} lost so "
                               "far); does the cluster have a free CPU?")
        return self.arrived()

    def lose(self, actor: Any) -> None:
        """Forget a lost actor and request a replacement."""
        self.lost += 1
        self.actors = [a for a in self.actors if a is not actor]
        self.request()

    def drain(self, items: Iterable[Any], submit: Callable[[Any, Any], Any], take: Callable[[Any, Any], None]) -> None:
        """``submit(actor, item)`` (an object ref) for every item on idle actors, ``take(item, result)`` for
        each result as it comes back; a lost actor's item is queued again for the others."""
        queue = collections.deque(items)
        inflight: dict[Any, tuple[Any, Any]] = {}
        idle = collections.deque(self.actors or self.wait_for_one())
        while queue or inflight:
            idle.extend(self.arrived())
            while queue and idle:
                actor, item = idle.popleft(), queue.popleft()
                inflight[submit(actor, item)] = (actor, item)
            if not inflight:
                idle.extend(self.wait_for_one())
                continue
            (done,), _ = self._ray.wait(list(inflight), num_returns=1)
            actor, item = inflight.pop(done)
            t0 = time.perf_counter()
            try:
                result = self._ray.get(done)
            except self._ray.exceptions.RayActorError:
                queue.appendleft(item)   # redone elsewhere: the same item gives the same result
                self.lose(actor)
                continue
            self.get_s += time.perf_counter() - t0
            take(item, result)
            idle.append(actor)

    def close(self) -> None:
        """End every actor, started or not."""
        if not self._ray.is_initialized():
            return
        for a in self.actors + list(self.pending.values()):
            self._ray.kill(a)
        self.actors, self.pending = [], {}
