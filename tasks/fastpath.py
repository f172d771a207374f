"""The private and platform-specific calls the fast lockstep path uses, each checked once, with its public fallback.

The fast path of :mod:`tasks.ipc` and :mod:`tasks.vector` saves Python overhead per step with calls that
are not public API: numpy's ``clip`` ufunc (``np.clip`` wraps it in two Python-level functions),
``mujoco.batch.Batch``'s C step without its argument checks (``Batch._b.step`` then ``Batch._check`` for the
status), and the Linux futex syscall (wait / wake on a 32-bit word of shared memory), whose syscall
number depends on the architecture. Every one is looked up here, only here; where one is missing the
public call (``np.clip``, ``Batch.step``) or the portable transport is used. The results are the same:
each private call computes exactly what its public wrapper computes.
"""
from __future__ import annotations

import errno
import os
import platform
import time
from typing import Any, Callable

import numpy as np

try:
    from numpy._core.umath import clip as _umath_clip
except ImportError:  # numpy 1.x spells the module without the underscore
    try:
        from numpy.core.umath import clip as _umath_clip
    except ImportError:  # pragma: no cover - a numpy without the ufunc
        _umath_clip = None

#: the clip ufunc (same arguments and results as ``np.clip(a, lo, hi, out=...)``), or ``np.clip``
clip: Callable[..., Any] = _umath_clip if _umath_clip is not None else np.clip

#: Linux futex syscall numbers by machine (``SYS_futex``); the fast transport runs only where one is known
_FUTEX_NR = {"x86_64": 202, "amd64": 202}
#: CPUs whose stores become visible to other cores in program order (x86 TSO): a counter seen in shared
#: memory implies the data written before it, which the fast transport's protocol relies on
_TSO_MACHINES = ("x86_64", "amd64")
WAIT_S = 0.5  # a blocked side wakes this often to check that the other process is alive


def raw_step(sim: Any) -> Callable[[Any, int, int], int]:
    """``step(ids, nstep, stage) -> failures``: ``Batch.step`` without its Python argument checks where this
    mujoco.batch has the C call (``sim._b.step``); raise the status with :func:`check_step` when nonzero."""
    fn = getattr(getattr(sim, "_b", None), "step", None)
    if fn is not None and callable(getattr(sim, "_check", None)):
        return fn
    return lambda ids, nstep, stage: sim.step(ids, nstep, stage) or 0


def check_step(sim: Any, ids: Any, nfail: int) -> None:
    """Raise the failure a :func:`raw_step` reported, as ``Batch.step`` does (``mujoco.batch.SimulationError``)."""
    sim._check(ids, nfail)


class Futex:
    """Linux futex wait/wake on 32-bit words of shared memory (``syscall(SYS_futex)`` through ctypes): a
    blocked process sleeps in the kernel until the other side changes the word and wakes it."""

    def __init__(self) -> None:
        import ctypes
        self.nr = _FUTEX_NR[platform.machine().lower()]
        libc = ctypes.CDLL(None, use_errno=True)
        self.call = libc.syscall
        self.call.restype = ctypes.c_long
        self.call.argtypes = [ctypes.c_long, ctypes.c_void_p, ctypes.c_int, ctypes.c_int, ctypes.c_void_p,
                              ctypes.c_void_p, ctypes.c_int]
        self.ts = (ctypes.c_long * 2)(int(WAIT_S), int((WAIT_S % 1) * 1e9))
        self.ts_p = ctypes.addressof(self.ts)

    def wait(self, addr: int, value: int) -> None:
        """Sleep while the word at ``addr`` equals ``value`` (at most ``WAIT_S``; may return early)."""
        self.call(self.nr, addr, 0, value, self.ts_p, None, 0)  # FUTEX_WAIT (shared: no PRIVATE flag)

    def wake(self, addr: int) -> None:
        self.call(self.nr, addr, 1, 1, None, None, 0)  # FUTEX_WAKE one waiter


def _futex_works() -> bool:
    """True if a futex wake and a timed-out wait on a private word return as the kernel documents."""
    import ctypes
    try:
        fx = Futex()
    except (KeyError, OSError, AttributeError):
        return False
    word = np.zeros(1, dtype=np.int32)
    addr = word.ctypes.data
    if fx.call(fx.nr, addr, 1, 1, None, None, 0) < 0:   # FUTEX_WAKE: 0 woken
        return False
    zero = (ctypes.c_long * 2)(0, 0)
    # FUTEX_WAIT with the word != value returns at once (EAGAIN): proves the call reaches the futex code
    return fx.call(fx.nr, addr, 0, 1, ctypes.addressof(zero), None, 0) == -1 and ctypes.get_errno() == errno.EAGAIN


_FAST: bool | None = None


def fast_ipc_available() -> bool:
    """The fast transport's conditions: Linux, an x86-64 CPU (store order), a working futex, ``fork``."""
    global _FAST
    if _FAST is None:
        import multiprocessing as mp
        _FAST = (os.uname().sysname == "Linux" and platform.machine().lower() in _TSO_MACHINES
                 and "fork" in mp.get_all_start_methods() and _futex_works())
    return _FAST


def spin_until_changed(word: np.ndarray, old: int, seconds: float) -> None:
    """Busy-wait up to ``seconds`` while ``word[0] == old``, yielding the core to any waiting process."""
    deadline = time.perf_counter() + seconds
    while word[0] == old and time.perf_counter() < deadline:
        os.sched_yield()


__all__ = ["Futex", "WAIT_S", "check_step", "clip", "fast_ipc_available", "raw_step", "spin_until_changed"]
