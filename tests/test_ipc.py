"""tasks/ipc.py and tasks/fastpath.py: the shared-memory layout and blocks, the worker pool on both
transports (replies, payloads, errors, a dead worker, the spawn start method), the transport choice,
and the public fallbacks of the guarded private calls."""
import multiprocessing as mp
import os
import signal

import numpy as np
import pytest

from tasks import fastpath, ipc
from tasks.ipc import Layout, SharedBlock, WorkerPool

TRANSPORTS = ["portable"] + (["fast"] if fastpath.fast_ipc_available() else [])


def test_layout_aligns_every_array_to_8_bytes_and_packs_them_in_order():
    lay = Layout([("a", np.bool_, (3,)), ("b", np.float64, (2, 2)), ("c", np.int32, (5,)), ("d", np.int64, ())])
    assert lay.offsets == {"a": 0, "b": 8, "c": 40, "d": 64} and lay.nbytes == 72
    buf = bytearray(lay.nbytes)
    v = lay.views(buf)
    v["b"][:] = 1.5
    v["c"][:] = 7
    v["d"][...] = -1
    assert not v["a"].any() and v["b"].sum() == 6.0 and v["c"].sum() == 35 and int(v["d"]) == -1
    assert Layout([]).nbytes == ipc.ALIGN and ipc.aligned(9) == 16 and ipc.aligned(16) == 16


def _read_block(ref, q):
    _keep, buf = SharedBlock.attach(ref)
    q.put(float(np.ndarray((4,), dtype=np.float64, buffer=buf).sum()))


@pytest.mark.parametrize("where", ["shm", "file"])
def test_a_named_block_is_seen_by_another_process_and_released(monkeypatch, where):
    if where == "file":
        real = ipc._free_bytes
        monkeypatch.setattr(ipc, "_free_bytes", lambda path: 0 if path == "/dev/shm" else real(path))
    block = SharedBlock.named(32, prefix="locobench-test-")
    assert block.ref[0] == where
    np.ndarray((4,), dtype=np.float64, buffer=block.buf)[:] = [1.0, 2.0, 3.0, 4.5]
    ctx = mp.get_context("spawn")   # opened by name: no memory inherited
    q = ctx.Queue()
    p = ctx.Process(target=_read_block, args=(block.ref, q))
    p.start()
    assert q.get(timeout=60) == 10.5
    p.join()
    block.release()
    if where == "file":
        assert not os.path.exists(block.ref[1])


def test_no_room_for_a_named_block_names_the_size_and_use(monkeypatch):
    monkeypatch.setattr(ipc, "_free_bytes", lambda path: 0)
    with pytest.raises(MemoryError, match="the demo needs 3 MB of shared memory"):
        SharedBlock.named(3 << 20, "the demo")


class _Echo:
    """A test handler: replies (worker, code, payload) or None; code 9 fails, code 8 kills the worker."""

    def __init__(self, w, offset):
        if offset < 0:
            raise ValueError("a handler that cannot start")
        self.w, self.offset, self.idled = w, offset, 0

    def idle(self):
        self.idled += 1

    def handle(self, code, payload):
        if code == 9:
            raise KeyError(f"worker {self.w} failed")
        if code == 8:
            os.kill(os.getpid(), signal.SIGKILL)
        if code == 7:
            return None
        return self.w, code + self.offset, payload


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_every_worker_replies_to_every_command_in_order(transport):
    pool = WorkerPool(3, _Echo, (100,), ipc=transport, spin_s=0.0, what="echo worker")
    try:
        pool.started()
        for k in range(5):
            pool.send(k, None if k % 2 else {"k": k})
            assert pool.replies() == [(w, k + 100, None if k % 2 else {"k": k}) for w in range(3)]
        pool.send(7)
        assert pool.replies() == [None, None, None]
        pool.send(9)
        with pytest.raises(RuntimeError, match="(?s)echo worker failed:.*KeyError: 'worker 0 failed'"):
            pool.replies()
        pool.send(1, "after")   # still in step after a failure
        assert [r[2] for r in pool.replies()] == ["after"] * 3
    finally:
        pool.close()
    assert pool.procs == []


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_a_worker_that_fails_to_start_or_dies_is_reported(transport):
    pool = WorkerPool(2, _Echo, (-1,), ipc=transport, what="echo worker")
    with pytest.raises(RuntimeError, match="ValueError: a handler that cannot start"):
        pool.started()
    pool.close()
    pool = WorkerPool(2, _Echo, (0,), ipc=transport, what="echo worker")
    try:
        pool.started()
        pool.send(8)
        with pytest.raises(RuntimeError, match="worker process died"):
            pool.replies()
    finally:
        pool.close()


def test_the_portable_transport_runs_with_the_spawn_start_method():
    pool = WorkerPool(2, _Echo, (5,), ipc="portable", start_method="spawn")
    try:
        pool.started()
        pool.send(1, [1, 2])
        assert pool.replies() == [(0, 6, [1, 2]), (1, 6, [1, 2])]
    finally:
        pool.close()


@pytest.mark.skipif(len(TRANSPORTS) < 2, reason="no fast transport on this platform")
def test_the_fast_transport_refuses_another_start_method():
    with pytest.raises(ValueError, match="the fast transport needs 'fork'"):
        WorkerPool(1, _Echo, (0,), ipc="fast", start_method="spawn")


def test_the_transport_choice(monkeypatch):
    monkeypatch.delenv(ipc.IPC_ENV, raising=False)
    assert ipc.resolve_ipc("portable") == "portable"
    assert ipc.resolve_ipc(None) == ipc.resolve_ipc("auto") == ("fast" if fastpath.fast_ipc_available() else "portable")
    monkeypatch.setenv(ipc.IPC_ENV, "portable")
    assert ipc.resolve_ipc(None) == "portable" and ipc.resolve_ipc("auto") in ("fast", "portable")
    monkeypatch.setenv(ipc.IPC_ENV, "bogus")
    with pytest.raises(ValueError, match="environment variable LOCOBENCH_IPC='bogus' is not allowed"):
        ipc.resolve_ipc(None)
    with pytest.raises(ValueError, match="argument 'ipc'='quick' is not allowed"):
        ipc.resolve_ipc("quick")
    monkeypatch.setattr(fastpath, "fast_ipc_available", lambda: False)   # e.g. macOS, an ARM machine
    assert ipc.resolve_ipc("auto") == "portable"
    with pytest.raises(ValueError, match="'fast' needs Linux on x86-64"):
        ipc.resolve_ipc("fast")


def test_the_fast_path_is_detected_only_with_its_conditions():
    import platform
    want = (os.uname().sysname == "Linux" and platform.machine().lower() in ("x86_64", "amd64")
            and "fork" in mp.get_all_start_methods())
    assert fastpath.fast_ipc_available() == want


def test_private_calls_have_public_fallbacks():
    """The clip ufunc equals np.clip; a Batch without the private C step is stepped by Batch.step."""
    a = np.random.default_rng(0).uniform(-3, 3, (5, 4))
    o1, o2 = np.empty_like(a), np.empty_like(a)
    fastpath.clip(a, -1.0, 1.0, out=o1)
    np.clip(a, -1.0, 1.0, out=o2)
    assert np.array_equal(o1, o2)

    class PublicOnly:
        calls = []

        def step(self, ids, nstep, stage):
            self.calls.append((ids, nstep, stage))

    sim = PublicOnly()
    assert fastpath.raw_step(sim)(None, 1, 3) == 0 and sim.calls == [(None, 1, 3)]
