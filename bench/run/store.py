"""The results store: record layout, atomic writes, integrity checks, run locks.

Layout (docs/CONTRACTS.md)::

    <results>/<experiment>/<profile>/runs/<run_id>/
        spec.json provenance.json curve.parquet scalars.parquet extras/<name>.parquet
        policy.npz status.json (written last) .lock (the runner's flock)

Every file is written to a temporary file in the same directory, fsynced and
moved into place with ``os.replace``, so a killed runner never leaves a
half-written file under a final name. A run counts as done only when
``status.json`` says so and every file it lists parses.
"""
from __future__ import annotations

import errno
import fcntl
import io
import json
import math
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from algorithms.checkpoint import FILENAME as CHECKPOINT_FILE

STATES = ("done", "running", "failed", "pending", "corrupt")
STATUS = "status.json"
LOCK = ".lock"


def run_dir(results: str | Path, experiment: str, profile: str, run_id: str) -> Path:
    """``<results>/<experiment>/<profile>/runs/<run_id>``."""
    return Path(results) / experiment / profile / "runs" / run_id


# -- atomic writes ---------------------------------------------------------------
def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp file in the same dir, fsync, os.replace)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    _fsync_dir(path.parent)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (set, frozenset, tuple)):
        return list(o)
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"value {o!r} of type {type(o).__name__} is not JSON-serialisable")


def json_bytes(obj: Any) -> bytes:
    return (json.dumps(obj, indent=2, sort_keys=True, default=_json_default, allow_nan=True) + "\n").encode()


def parquet_bytes(rows: Iterable[Mapping[str, Any]], columns: Iterable[str] = ()) -> bytes:
    """Rows (dicts) as a Parquet file; ``columns`` come first and exist even when empty."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = [dict(r) for r in rows]
    names = list(dict.fromkeys([*columns, *(k for r in rows for k in r)]))
    arrays = {}
    for k in names:
        values = [_plain(r.get(k)) for r in rows]
        if not rows or all(v is None for v in values):
            arrays[k] = pa.array(values, type=pa.float64())
            continue
        try:
            arrays[k] = pa.array(values)
        except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed types: keep them readable as text
            arrays[k] = pa.array([None if v is None else str(v) for v in values])
    buf = io.BytesIO()
    pq.write_table(pa.table(arrays) if arrays else pa.table({}), buf)
    return buf.getvalue()


def _plain(v: Any) -> Any:
    return v.item() if isinstance(v, np.generic) else v


def npz_bytes(arrays: Mapping[str, Any]) -> bytes:
    """``np.savez`` of plain numeric arrays (refuses object arrays so loading needs no pickle)."""
    out = {}
    for k, v in arrays.items():
        a = np.asarray(v)
        if a.dtype == object:
            raise TypeError(f"policy array {k!r} has dtype object; to_arrays() must return numeric arrays")
        out[str(k)] = a
    buf = io.BytesIO()
    np.savez(buf, **out)
    return buf.getvalue()


def write_record(rd: Path, files: Mapping[str, bytes], status: Mapping[str, Any]) -> None:
    """Write every file atomically, then ``status.json`` (listing them) last."""
    for rel, data in files.items():
        atomic_write_bytes(rd / rel, data)
    st = dict(status)
    st["files"] = sorted(files)
    atomic_write_bytes(rd / STATUS, json_bytes(st))


#: a method's mid-run state: kept between attempts of a run
CHECKPOINT = CHECKPOINT_FILE


def clear_run_dir(rd: Path) -> None:
    """Remove everything of an earlier attempt except the lock file and its checkpoint (resumed from)."""
    if not rd.exists():
        return
    for p in rd.iterdir():
        if p.name in (LOCK, CHECKPOINT):
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()


def drop_checkpoint(rd: Path) -> None:
    """Remove a finished run's checkpoint (its record is complete)."""
    try:
        (Path(rd) / CHECKPOINT).unlink()
    except FileNotFoundError:
        pass


# -- locks -----------------------------------------------------------------------
class RunLocked(RuntimeError):
    """Another runner holds this run's lock."""


class RunLock:
    """An exclusive ``fcntl.flock`` on ``<run_dir>/.lock``; the OS drops it when the holder dies."""

    def __init__(self, rd: Path) -> None:
        self.rd = Path(rd)
        self._f = None

    def acquire(self, retries: int = 5, delay: float = 0.05) -> "RunLock":
        self.rd.mkdir(parents=True, exist_ok=True)
        f = open(self.rd / LOCK, "a+")
        for i in range(retries + 1):
            try:
                fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError as e:
                if e.errno not in (errno.EAGAIN, errno.EACCES) or i == retries:
                    f.close()
                    raise RunLocked(f"run {self.rd.name} is locked by another runner") from None
                time.sleep(delay)  # a status probe holds it for microseconds
        f.seek(0)
        f.truncate()
        f.write(f"{os.getpid()} {os.uname().nodename}\n")
        f.flush()
        self._f = f
        return self

    def release(self) -> None:
        if self._f is not None:
            fcntl.flock(self._f.fileno(), fcntl.LOCK_UN)
            self._f.close()
            self._f = None

    def __enter__(self) -> "RunLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def is_locked(rd: Path) -> bool:
    """True if a live runner holds the run's lock."""
    p = Path(rd) / LOCK
    if not p.exists():
        return False
    try:
        f = open(p, "r")
    except OSError:
        return False
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        f.close()  # closing drops a lock we took
    return False


# -- integrity -------------------------------------------------------------------
def _check_file(path: Path) -> None:
    """Parse one record file fully; raises on anything truncated or garbled."""
    if path.suffix == ".json":
        json.loads(path.read_text())
    elif path.suffix == ".parquet":
        import pyarrow.parquet as pq

        pq.read_table(path)
    elif path.suffix == ".npz":
        with np.load(path, allow_pickle=False) as z:
            for k in z.files:
                z[k]
    elif not path.is_file():
        raise FileNotFoundError(path)


def read_status(rd: Path) -> dict | None:
    """The parsed ``status.json``, or None if missing or not valid JSON."""
    try:
        st = json.loads((Path(rd) / STATUS).read_text())
    except (OSError, ValueError):
        return None
    return st if isinstance(st, dict) else None


def check_record(rd: Path) -> str | None:
    """None if the finished record is intact, else what is wrong with it."""
    rd = Path(rd)
    st = read_status(rd)
    if st is None:
        return "status.json missing or unreadable"
    if st.get("state") not in ("done", "failed"):
        return f"status.json state={st.get('state')!r}; allowed: 'done', 'failed'"
    files = st.get("files")
    if not isinstance(files, list):
        return "status.json has no 'files' list"
    needed = {"spec.json", "provenance.json"}
    if st["state"] == "done":
        needed |= {"curve.parquet", "scalars.parquet", "policy.npz"}
    missing = needed - set(files)
    if missing:
        return f"status.json does not list {sorted(missing)}"
    for rel in files:
        try:
            _check_file(rd / rel)
        except Exception as e:  # pyarrow, numpy and json raise several types for a damaged file: the reason
            return f"{rel} does not parse: {type(e).__name__}: {e}"
    try:
        spec = json.loads((rd / "spec.json").read_text())
    except (OSError, ValueError) as e:  # checked above; changed on disk since: the reason
        return f"spec.json: {e}"
    if spec.get("run_id") != rd.name:
        return f"spec.json run_id={spec.get('run_id')!r} does not match the directory {rd.name!r}"
    if st["state"] == "done":
        fr = st.get("final_return_mean")
        if not isinstance(fr, (int, float)) or not math.isfinite(fr):
            return f"status.json final_return_mean={fr!r} is not a finite number"
    return None


def unfinished_reason(rd: str | Path, check_lock: bool = True) -> str | None:
    """None when ``rd`` holds a finished, intact ``done`` record; else why it does not.

    The one definition of "finished": the runner skips exactly these runs and every
    reader (aggregate, leaderboard, claims, figures, report) scores only these.
    ``check_lock=False`` is for the runner, which holds the lock itself.
    """
    rd = Path(rd)
    if not rd.is_dir():
        return "pending: no run directory"
    if check_lock and is_locked(rd):
        return "running: a runner holds its lock"
    if not (rd / STATUS).exists():
        return "unfinished: no status.json (never finished or interrupted)"
    problem = check_record(rd)
    if problem is not None:
        return f"corrupt: {problem}"
    st = read_status(rd) or {}
    if st.get("state") != "done":
        err = st.get("error")
        return f"state={st.get('state')!r}" + (f": {err}" if err else "")
    return None


def read_state(rd: str | Path) -> str:
    """``"done" | "failed" | "running" | "pending" | "corrupt"`` of one run directory."""
    rd = Path(rd)
    if not rd.is_dir():
        return "pending"
    if is_locked(rd):
        return "running"
    if not (rd / STATUS).exists():
        # a killed run that left only its checkpoint is waiting to resume, not corrupt
        leftovers = [p for p in rd.iterdir() if p.name not in (LOCK, CHECKPOINT) and not p.name.endswith(".tmp")]
        return "corrupt" if leftovers else "pending"
    if check_record(rd) is not None:
        return "corrupt"
    return read_status(rd)["state"]
