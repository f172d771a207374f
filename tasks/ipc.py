"""Shared memory and persistent worker processes for the lockstep loops (vector env, population evaluation).

Shared memory. :class:`Layout` packs named arrays (name, dtype, shape) into one block, each 8-byte
aligned; :class:`SharedBlock` is the block: anonymous ``MAP_SHARED`` memory that ``fork`` hands to the
workers (:meth:`SharedBlock.anonymous`), or one a worker opens by name (:meth:`SharedBlock.named`):
POSIX shared memory where ``/dev/shm`` has room, else a memory-mapped temp file (a container's
``/dev/shm`` is often 64 MB, and writing past a full tmpfs kills the process with SIGBUS).

Workers. :class:`WorkerPool` starts N persistent processes, each building a handler once
(``factory(index, *args)``, an object with ``handle(code, payload)`` and ``idle()``); then the parent
sends one command (an int code and an optional picklable payload) to every worker and every worker
replies (``None`` or a picklable payload; a failure is its traceback, raised in the parent after all
replies are read, so the pool stays in step). Two transports carry the commands and replies:

* ``"fast"`` (Linux on x86-64 with a working futex, ``fork``): per worker a command counter and a reply
  counter (32-bit words in a shared block); a waiting side first calls ``idle()`` once (work made
  ahead), busy-waits up to ``spin_s`` on the other's counter (saving a sleeping process's wake-up at
  every step), then blocks on it (futex; every ``WAIT_S`` it checks the other process lives). It relies
  on x86's store order: a counter seen implies the data written before it. Payloads, start-up replies
  and tracebacks go through a pipe.
* ``"portable"``: every command and reply is a message on a ``multiprocessing`` pipe, whose kernel
  locks order the memory on any CPU; any start method; only public APIs.

``ipc="auto"`` (the default) takes the fast transport where :func:`tasks.fastpath.fast_ipc_available`,
else the portable one; the environment variable ``LOCOBENCH_IPC`` (auto / fast / portable) overrides
the default for a whole test suite. The transport changes no number, only the time a round trip takes.
"""
from __future__ import annotations

import mmap
import multiprocessing as mp
import os
import tempfile
import traceback
from collections.abc import Callable, Iterable
from multiprocessing import shared_memory
from typing import Any

import numpy as np

from tasks import fastpath

ALIGN = 8  # bytes: every array of a block starts on a multiple (the widest dtype here, float64 / int64)
IPC_MODES = ("auto", "fast", "portable")
IPC_ENV = "LOCOBENCH_IPC"  # overrides the default ``ipc="auto"`` (tests run the suite on each transport)
SHM_HEADROOM = 64 << 20  # bytes /dev/shm must keep free beyond a block before one is made there
QUIT = -1  # the command code that ends a worker
_CTRL_WORDS = 16  # int32 words per worker's counter row: 64 bytes, so two workers' rows share no cache line


def aligned(nbytes: int) -> int:
    """``nbytes`` rounded up to a multiple of :data:`ALIGN`."""
    return -(-int(nbytes) // ALIGN) * ALIGN


class Layout:
    """Named arrays (name, dtype, shape) packed in one buffer, each :data:`ALIGN`-byte aligned."""

    def __init__(self, fields: Iterable[tuple[str, Any, tuple[int, ...]]]) -> None:
        self.fields, self.offsets, off = [], {}, 0
        for name, dtype, shape in fields:
            shape = tuple(int(s) for s in shape)
            self.fields.append((name, np.dtype(dtype), shape))
            self.offsets[name] = off
            off += aligned(int(np.prod(shape)) * np.dtype(dtype).itemsize)
        self.nbytes = max(ALIGN, off)

    def views(self, buf: Any) -> dict[str, np.ndarray]:
        """The arrays as views of ``buf`` (at least :attr:`nbytes` long)."""
        return {name: np.ndarray(shape, dtype=dtype, buffer=buf, offset=self.offsets[name])
                for name, dtype, shape in self.fields}


def _free_bytes(path: str) -> int:
    try:
        st = os.statvfs(path)
    except OSError:  # no such file system here (e.g. no /dev/shm): it has no room
        return 0
    return int(st.f_bavail) * int(st.f_frsize)


class SharedBlock:
    """A block of memory shared with worker processes; ``ref`` is what a worker opens it with
    (:meth:`attach`), ``buf`` the parent's buffer."""

    def __init__(self, size: int, buf: Any, ref: tuple[str, Any], owner: Any = None, path: str | None = None):
        self.size, self.buf, self.ref, self._owner, self._path = int(size), buf, ref, owner, path

    @classmethod
    def anonymous(cls, nbytes: int) -> "SharedBlock":
        """Anonymous ``MAP_SHARED`` memory: the workers ``fork`` started afterwards share it."""
        mm = mmap.mmap(-1, max(ALIGN, int(nbytes)))
        # no owner to close: the mapping lives as long as the arrays viewing it (closing it under them
        # would leave them pointing at unmapped memory)
        return cls(len(mm), mm, ("anon", mm))

    @classmethod
    def named(cls, nbytes: int, what: str = "shared data", prefix: str = "locobench-shared-") -> "SharedBlock":
        """Memory any process can open by name: POSIX shared memory where ``/dev/shm`` has room for it
        (and :data:`SHM_HEADROOM`), else a memory-mapped file ``prefix...`` in the temp directory; ``what``
        names the block's use in the error when neither has room."""
        size = max(ALIGN, int(nbytes))
        if _free_bytes("/dev/shm") > size + SHM_HEADROOM:
            shm = shared_memory.SharedMemory(create=True, size=size)
            return cls(size, shm.buf, ("shm", shm.name), shm)
        tmp = tempfile.gettempdir()
        if _free_bytes(tmp) < size:
            raise MemoryError(f"{what} needs {size / 2**20:.0f} MB of shared memory; neither /dev/shm nor "
                              f"{tmp} has that much free")
        fd, path = tempfile.mkstemp(prefix=prefix, dir=tmp)
        try:
            os.ftruncate(fd, size)
            mm = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        return cls(size, mm, ("file", path), mm, path)

    @staticmethod
    def attach(ref: tuple[str, Any]) -> tuple[Any, Any]:
        """A worker's view of a block: (an object to keep alive and close, its buffer)."""
        kind, name = ref
        if kind == "anon":   # inherited through fork: the very same mapping
            return None, name
        if kind == "shm":
            shm = shared_memory.SharedMemory(name=name)
            return shm, shm.buf
        with open(name, "r+b") as f:
            mm = mmap.mmap(f.fileno(), 0)
        return mm, mm

    def release(self) -> None:
        """Drop the parent's buffer; a named block is also unmapped and its name deleted (views of it must
        be gone)."""
        self.buf = None
        owner, self._owner = self._owner, None
        if isinstance(owner, shared_memory.SharedMemory):
            owner.close()
            owner.unlink()
        elif owner is not None:
            owner.close()
            if self._path is not None:
                os.unlink(self._path)


def resolve_ipc(ipc: str | None) -> str:
    """``"fast"`` or ``"portable"`` for an ``ipc`` argument (None: the ``LOCOBENCH_IPC`` variable, else
    auto). ``"fast"`` where the platform has no fast transport raises a ValueError naming the field."""
    choice = os.environ.get(IPC_ENV, "auto") if ipc is None else ipc
    if choice not in IPC_MODES:
        src = f"environment variable {IPC_ENV}" if ipc is None else "argument 'ipc'"
        raise ValueError(f"{src}={choice!r} is not allowed; allowed values: {list(IPC_MODES)}")
    if choice == "auto":
        return "fast" if fastpath.fast_ipc_available() else "portable"
    if choice == "fast" and not fastpath.fast_ipc_available():
        raise ValueError("argument 'ipc'='fast' needs Linux on x86-64 with a working futex and the 'fork' start "
                         "method; use 'portable' or 'auto'")
    return choice


def _next(count: int) -> int:
    return (count + 1) & 0x7FFFFFFF  # the counters are 32-bit futex words


def await_change(word: np.ndarray, old: int, seconds: float, futex: fastpath.Futex, alive: Callable[[], bool],
                 idle: Callable[[], None] | None = None) -> bool:
    """Wait until ``word[0] != old``: first ``idle()`` once (work made ahead), then busy-wait up to
    ``seconds``, then block on the futex. False if ``alive()`` turns False first."""
    if word[0] != old:
        return True
    if idle is not None:
        idle()
    if seconds > 0.0:
        fastpath.spin_until_changed(word, old, seconds)
    addr = word.__array_interface__["data"][0]
    while word[0] == old:
        futex.wait(addr, old)
        if word[0] == old and not alive():
            return False
    return True


def poll_or_dead(conn: Any, alive: Callable[[], bool], idle: Callable[[], None] | None = None) -> bool:
    """Wait until ``conn`` has a message (or is closed): ``idle()`` once first if none is there yet.
    False if ``alive()`` turns False first."""
    if conn.poll():
        return True
    if idle is not None:
        idle()
    while not conn.poll(fastpath.WAIT_S):
        if not alive():
            return False
    return True


# --- the worker side --------------------------------------------------------------------------------

class _FastWorkerEnd:
    """A worker's end of the fast transport: counters in the control block, payloads on the pipe."""

    def __init__(self, conn: Any, ctrl: dict[str, np.ndarray], w: int, spin_s: float, alive: Callable) -> None:
        self.conn, self.seq, self.ack, self.spin_s, self.alive = conn, ctrl["seq"][w], ctrl["ack"][w], spin_s, alive
        self.futex, self.done = fastpath.Futex(), 0
        self.ack_addr = self.ack.__array_interface__["data"][0]

    def receive(self, idle: Callable[[], None]) -> tuple[int, Any] | None:
        if not await_change(self.seq, self.done, self.spin_s, self.futex, self.alive, idle):
            return None
        self.done = _next(self.done)
        code = int(self.seq[1])
        return code, (self.conn.recv() if self.seq[2] else None)

    def reply(self, kind: str, payload: Any) -> None:
        if kind == "ok" and payload is None:
            self.ack[1] = 0
        else:   # on the pipe before the counter: the parent that sees the counter finds it
            self.conn.send((kind, payload))
            self.ack[1] = 1
        self.ack[0] = self.done
        self.futex.wake(self.ack_addr)


class _PortableWorkerEnd:
    """A worker's end of the portable transport: every command and reply a pipe message."""

    def __init__(self, conn: Any, alive: Callable) -> None:
        self.conn, self.alive = conn, alive

    def receive(self, idle: Callable[[], None]) -> tuple[int, Any] | None:
        if not poll_or_dead(self.conn, self.alive, idle):
            return None
        try:
            return self.conn.recv()
        except EOFError:   # the parent closed its end
            return None

    def reply(self, kind: str, payload: Any) -> None:
        self.conn.send((kind, payload))


def _worker_main(conn: Any, transport: str, ctrl_ref: Any, w: int, spin_s: float, factory: Callable,
                 args: tuple) -> None:
    """A worker process: build the handler, reply ready (or the traceback), then serve commands until
    :data:`QUIT` or the parent's death."""
    parent = os.getppid()

    def alive() -> bool:
        return os.getppid() == parent

    try:
        handler = factory(w, *args)
    except Exception:   # the traceback goes to the parent, which raises it
        conn.send(("error", traceback.format_exc()))
        return
    conn.send(("ok", None))
    if transport == "fast":
        ctrl = _ctrl_layout(ctrl_ref[0]).views(SharedBlock.attach(ctrl_ref[1])[1])
        end: Any = _FastWorkerEnd(conn, ctrl, w, spin_s, alive)
    else:
        end = _PortableWorkerEnd(conn, alive)
    idle = getattr(handler, "idle", None) or (lambda: None)
    while True:
        got = end.receive(idle)
        if got is None or got[0] == QUIT:
            return
        try:
            out = handler.handle(*got)
        except Exception:   # the traceback goes to the parent, which raises it
            end.reply("error", traceback.format_exc())
        else:
            end.reply("ok", out)


def _ctrl_layout(workers: int) -> Layout:
    """seq / ack rows per worker: [0] the count of commands sent / replies done (32-bit futex words),
    seq[1] the command code, seq[2] 1 if a payload is on the pipe, ack[1] 1 if a message is on the pipe."""
    return Layout([("seq", np.int32, (workers, _CTRL_WORDS)), ("ack", np.int32, (workers, _CTRL_WORDS))])


# --- the parent side --------------------------------------------------------------------------------

class WorkerPool:
    """``n`` persistent worker processes (see the module doc); ``factory(w, *args)`` builds worker ``w``'s
    handler in the worker. ``what`` names the pool in errors."""

    def __init__(self, n: int, factory: Callable, args: tuple = (), *, ipc: str | None = None,
                 spin_s: float = 0.0, what: str = "worker", start_method: str | None = None) -> None:
        self.n, self.transport, self.spin_s, self.what = int(n), resolve_ipc(ipc), float(spin_s), what
        methods = mp.get_all_start_methods()
        if start_method is None:
            start_method = "fork" if "fork" in methods else mp.get_start_method()
        if self.transport == "fast" and start_method != "fork":
            raise ValueError(f"argument 'start_method'={start_method!r}: the fast transport needs 'fork'")
        self.start_method = start_method
        ctx = mp.get_context(start_method)
        self.conns: list[Any] = []
        self.procs: list[Any] = []
        self._ctrl_block = None
        self._sent = self._acked = 0
        ctrl_ref = None
        if self.transport == "fast":
            self._ctrl_block = SharedBlock.anonymous(_ctrl_layout(self.n).nbytes)
            self._ctrl = _ctrl_layout(self.n).views(self._ctrl_block.buf)
            self._seq_addr = [row.__array_interface__["data"][0] for row in self._ctrl["seq"]]
            self._futex = fastpath.Futex()
            ctrl_ref = (self.n, self._ctrl_block.ref)
        for w in range(self.n):
            parent, child = ctx.Pipe()
            p = ctx.Process(target=_worker_main, daemon=True,
                            args=(child, self.transport, ctrl_ref, w, self.spin_s, factory, tuple(args)))
            p.start()
            child.close()
            self.procs.append(p)
            self.conns.append(parent)

    def started(self) -> None:
        """Every worker's start-up reply (raises the first failure after reading all)."""
        self._raise([self._recv(c) for c in self.conns])

    def send(self, code: int, payload: Any = None) -> None:
        """Command ``code`` (with ``payload``, picklable) to every worker."""
        if self.transport == "portable":
            for c in self.conns:
                try:
                    c.send((code, payload))
                except (BrokenPipeError, ConnectionResetError):   # that worker died: replies() reports it
                    pass
            return
        seq, futex = self._ctrl["seq"], self._futex
        self._sent = sent = _next(self._sent)
        for w in range(self.n):
            seq[w, 1] = code  # before the counter: a worker that sees the counter finds the command
            if payload is not None:
                self.conns[w].send(payload)
            seq[w, 2] = payload is not None
            seq[w, 0] = sent
            futex.wake(self._seq_addr[w])

    def replies(self, idle: Callable[[], None] | None = None) -> list[Any]:
        """Every worker's reply to the last command (``idle()`` runs once while the first is awaited)."""
        msgs = []
        if self.transport == "portable":
            for c, p in zip(self.conns, self.procs):
                msgs.append(self._recv(c) if poll_or_dead(c, p.is_alive, idle) else ("error", "worker process died"))
                idle = None
        else:
            ack = self._ctrl["ack"]
            for w, (c, p) in enumerate(zip(self.conns, self.procs)):
                if not await_change(ack[w], self._acked, self.spin_s, self._futex, p.is_alive, idle):
                    msgs.append(("error", "worker process died"))
                else:
                    msgs.append(self._recv(c) if ack[w, 1] else ("ok", None))
            self._acked = self._sent
        return self._raise(msgs)

    @staticmethod
    def _recv(conn: Any) -> tuple[str, Any]:
        try:
            return conn.recv()
        except EOFError:   # the worker's end closed: it died
            return "error", "worker process died"

    def _raise(self, msgs: list[tuple[str, Any]]) -> list[Any]:
        errors = [payload for kind, payload in msgs if kind != "ok"]
        if errors:
            raise RuntimeError(f"{self.what} failed:\n{errors[0]}")
        return [payload for _, payload in msgs]

    def close(self) -> None:
        """Ask every worker to quit, wait for it (terminate one that does not), close the pipes."""
        stop_pool(self.conns, self.procs, self.transport, getattr(self, "_ctrl", None))
        self.conns, self.procs = [], []
        self._ctrl_block = None


def stop_pool(conns: list[Any], procs: list[Any], transport: str, ctrl: dict[str, np.ndarray] | None) -> None:
    """Quit, join (terminate what lingers) and close a pool's workers; safe to call twice (a finalizer's)."""
    if procs:
        if transport == "portable":
            for c in conns:
                try:
                    c.send((QUIT, None))
                except (BrokenPipeError, OSError):   # that worker is gone already
                    pass
        elif ctrl is not None:
            futex = fastpath.Futex()
            for w, row in enumerate(ctrl["seq"][: len(procs)]):
                row[1], row[2] = QUIT, 0
                row[0] = _next(int(row[0]))
                futex.wake(row.ctypes.data)
    for p in procs:
        p.join(timeout=5)
        if p.is_alive():
            p.terminate()
            p.join(timeout=5)
    for c in conns:
        c.close()
    procs.clear()
    conns.clear()


__all__ = ["ALIGN", "IPC_ENV", "IPC_MODES", "Layout", "QUIT", "SharedBlock", "WorkerPool", "aligned",
           "await_change", "resolve_ipc", "stop_pool"]
