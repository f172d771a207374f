"""The lockstep mechanics shared by the vector env, the population evaluation and PPO's episode collection.

Many episodes step together, one per slot of a batched simulation (or of a vector env). This module
holds what every such loop needs, once:

* :class:`NoiseBlocks` -- per slot a block of noise pre-drawn from the slot's episode generator
  (``draw(rng, (block, dim))``: motor noise ``rng.normal(0, std, ...)`` or PPO's exploration noise
  ``rng.standard_normal(...)``), so a step reads one row instead of one generator call per slot; numpy
  draws the identical numbers in a block as one at a time. :class:`RewindableNoise` can put a
  generator back where it would be without the unused rest of its block (the vector env's resets
  continue the stream, as the single env's do).
* :class:`EpisodeQueue` -- the waiting episodes, taken in order from a source and prepared (reset)
  ``prefetch`` at a time, back to back: one warm code path instead of a reset between two physics steps.
* :class:`Slots` -- per slot the episode, its step count ``t``, its return so far and its generator
  (and noise block); :meth:`Slots.refill` puts waiting episodes into the slots whose episode ended,
  :meth:`Slots.compact` moves the live slots to a prefix ``0..n-1`` once the queue is empty.
* :class:`StepTimer` -- an injectable timer for ``locobench perf --breakdown``: the loops wrap their
  parts with it only when one is given, so an untimed run calls exactly what it would without it.

None of these changes a number: each slot's arithmetic and generator are its own.
"""
from __future__ import annotations

import collections
import time
from collections.abc import Callable
from typing import Any

import numpy as np

NOISE_BLOCK = 256  # noise draws per block and slot (any block size gives the same numbers)


def motor_noise(std: float) -> Callable[[np.random.Generator, tuple[int, int]], np.ndarray]:
    """The draw of additive Gaussian motor noise: ``rng.normal(0, std, size)``, as ``ctrl_from_action``."""
    return lambda rng, size: rng.normal(0.0, std, size=size)


def standard_normal(rng: np.random.Generator, size: tuple[int, int]) -> np.ndarray:
    """The draw of PPO's exploration noise: ``rng.standard_normal(size)``."""
    return rng.standard_normal(size)


class NoiseBlocks:
    """``buf[slot]``: the next ``block`` noise rows of the slot's episode, drawn with ``draw``."""

    def __init__(self, slots: int, dim: int, draw: Callable[[Any, tuple[int, int]], np.ndarray],
                 block: int = NOISE_BLOCK) -> None:
        self.block, self.dim, self.draw = int(block), int(dim), draw
        self.buf = np.zeros((int(slots), self.block, self.dim))

    def new(self, rng: np.random.Generator) -> np.ndarray:
        """The next block of ``rng``'s draws."""
        return self.draw(rng, (self.block, self.dim))

    def refill(self, slots: Any, rngs: list[Any]) -> None:
        """The next block for every slot in ``slots`` (a bool mask or indices), from its generator."""
        idx = np.flatnonzero(slots) if getattr(slots, "dtype", None) == np.bool_ else slots
        for s in idx.tolist():
            self.buf[s] = self.draw(rngs[s], (self.block, self.dim))


class RewindableNoise(NoiseBlocks):
    """Noise blocks that remember each generator's state before its block and the rows used, so
    :meth:`rewind` can leave the generator exactly where drawing one row per step would have."""

    def __init__(self, slots: int, dim: int, draw: Callable, block: int = NOISE_BLOCK) -> None:
        super().__init__(slots, dim, draw, block)
        self.state: list[Any] = [None] * int(slots)
        self.used = np.zeros(int(slots), dtype=np.int64)

    def start(self, slot: int, rng: np.random.Generator) -> None:
        """A fresh block for ``slot``, remembering the generator state before it."""
        self.state[slot] = rng.bit_generator.state
        self.buf[slot] = self.draw(rng, (self.block, self.dim))
        self.used[slot] = 0

    def rewind(self, slot: int, rng: np.random.Generator) -> None:
        """Put ``rng`` back before the block, then redraw the rows used."""
        if self.state[slot] is not None:
            rng.bit_generator.state = self.state[slot]
            if self.used[slot]:
                self.draw(rng, (int(self.used[slot]), self.dim))
            self.state[slot] = None

    def forget(self, slot: int) -> None:
        """The slot's generator is replaced: nothing to rewind."""
        self.state[slot] = None

    def rows(self, idx: np.ndarray, rngs: list[Any]) -> np.ndarray:
        """The next row of every slot in ``idx`` (a new block first where one is used up)."""
        for r in idx[self.used[idx] >= self.block].tolist():
            self.start(r, rngs[r])
        out = self.buf[idx, self.used[idx]]
        self.used[idx] += 1
        return out


class EpisodeQueue:
    """Waiting episodes: ``take()`` gives the next one (None: none left), ``prepare(e)`` resets it; up to
    ``prefetch`` are prepared at a time, when the queue runs dry (or one by one with :meth:`ahead`)."""

    def __init__(self, take: Callable[[], Any], prepare: Callable[[Any], Any], prefetch: int) -> None:
        self.take, self.prepare, self.prefetch = take, prepare, int(prefetch)
        self.ready: collections.deque = collections.deque()
        self.exhausted = False

    def pop(self) -> Any:
        """The next prepared episode, or None when none is left."""
        if not self.ready and not self.exhausted:
            for _ in range(self.prefetch):
                e = self.take()
                if e is None:
                    self.exhausted = True
                    break
                self.ready.append(self.prepare(e))
        return self.ready.popleft() if self.ready else None

    def ahead(self) -> bool:
        """Prepare one more episode if fewer than ``prefetch`` are ready; True once that many are."""
        if len(self.ready) < self.prefetch and not self.exhausted:
            e = self.take()
            if e is None:
                self.exhausted = True
                return True
            self.ready.append(self.prepare(e))
        return len(self.ready) >= self.prefetch or self.exhausted

    def clear(self) -> None:
        self.ready.clear()


class Slots:
    """Per slot of a lockstep batch: its episode, steps ``t`` taken in it, return ``ret`` so far (summed
    step by step, as the Gym loop does) and generator, and the episodes waiting for a slot.

    ``queue.pop()`` gives ``(episode, rng, noise block or None, *rest)``; ``place(slot, rest)`` puts the
    user's part (reset state, observation, ...) into the slot; ``move(src, dst)`` moves it."""

    def __init__(self, n: int, queue: EpisodeQueue, noise: NoiseBlocks | None = None,
                 place: Callable[[int, tuple], None] | None = None,
                 move: Callable[[int, int], None] | None = None) -> None:
        self.n, self.queue, self.noise = int(n), queue, noise
        self.place, self.user_move = place, move
        self.episode = np.full(self.n, -1, dtype=np.int64)
        self.t = np.zeros(self.n, dtype=np.int64)
        self.ret = np.zeros(self.n)
        self.rngs: list[Any] = [None] * self.n

    def start(self, slot: int) -> bool:
        """Put the next waiting episode into ``slot`` (False if none is left)."""
        item = self.queue.pop()
        if item is None:
            return False
        e, rng, block, *rest = item
        self.episode[slot], self.t[slot], self.ret[slot], self.rngs[slot] = e, 0, 0.0, rng
        if self.noise is not None:
            self.noise.buf[slot] = self.noise.new(rng) if block is None else block
        if self.place is not None:
            self.place(slot, rest)
        return True

    def refill(self, ended: list[int]) -> list[int]:
        """Start the next waiting episodes in the ``ended`` slots; the slots left empty."""
        return [s for s in ended if not self.start(s)]

    def compact(self, holes: list[int], n: int) -> int:
        """Move the live slots past ``n - len(holes)`` into the ``holes``: the live slots are then a prefix;
        returns their count."""
        live = np.ones(n, dtype=bool)
        live[holes] = False
        n -= len(holes)
        for dst, src in zip([s for s in holes if s < n], np.flatnonzero(live[n:]) + n):
            self._move(int(src), dst)
        return n

    def _move(self, src: int, dst: int) -> None:
        for arr in (self.episode, self.t, self.ret, None if self.noise is None else self.noise.buf):
            if arr is not None:
                arr[dst] = arr[src]
        self.rngs[dst] = self.rngs[src]
        if self.user_move is not None:
            self.user_move(src, dst)


class StepTimer:
    """Seconds spent per part of a lockstep step, for ``locobench perf --breakdown``: :meth:`wrap` returns
    ``fn`` timed into ``spent[key]``. The loops take ``timer=None`` (the default: nothing is wrapped)."""

    def __init__(self) -> None:
        self.spent: dict[str, float] = {}

    def wrap(self, fn: Callable, key: str) -> Callable:
        spent = self.spent

        def timed(*a: Any, **k: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[key] = spent.get(key, 0.0) + time.perf_counter() - t0
        return timed

    def plan(self, make_plan: Callable, key: str) -> Callable:
        """``make_plan(...)`` whose returned plan (a callable) is timed into ``key``."""
        return lambda *a, **k: self.wrap(make_plan(*a, **k), key)


def timed(timer: StepTimer | None, fn: Callable, key: str) -> Callable:
    """``fn`` itself without a timer, else ``fn`` timed into ``key``."""
    return fn if timer is None else timer.wrap(fn, key)


__all__ = ["EpisodeQueue", "NOISE_BLOCK", "NoiseBlocks", "RewindableNoise", "Slots", "StepTimer", "motor_noise",
           "standard_normal", "timed"]
