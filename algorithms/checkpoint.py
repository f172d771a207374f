"""Mid-run checkpoints: a run killed anywhere resumes from its last boundary to the same numbers.

A method that opts in (``Method(checkpoints=True)``, docs/CONTRACTS.md) asks ``log.checkpoint``
at the start of ``train`` for a saved state (:meth:`Checkpoint.restore`) and offers its state at
each generation / iteration boundary (:meth:`Checkpoint.offer`). The state is saved at the first
boundary after every ``every`` env steps, together with what the harness keeps for the run:
the curve, scalars and extra tables so far, the evaluation schedule, the step meter and the
elapsed wall time. A restart of the same run id restores all of that before the method
continues, so the run's tables and final policy are those of a run never interrupted (the
wall-clock columns aside: they record when, not what).

The state must hold everything the method's next steps read: weights, optimizer state, every
random generator (``numpy.random.Generator`` objects pickle with their state), schedules and
counters. It is written with :mod:`pickle` through the runner's atomic writer (a temporary file,
fsync, one rename), so a kill during a save leaves the previous checkpoint intact. A checkpoint is
read only from the run's own folder and only for the run id it was written for.
"""
from __future__ import annotations

import math
import pickle
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

#: the layout of the pickled dict; a checkpoint of another format is ignored (the run starts over)
FORMAT = 1
#: file name inside the run folder (kept by ``bench.run.store.clear_run_dir``)
FILENAME = "checkpoint.pkl"


class Checkpoint:
    """Where a run saves and finds its mid-run state (module doc). ``path`` None: checkpoints off
    (:meth:`offer` does nothing, :meth:`restore` returns None)."""

    def __init__(self, path: str | Path | None = None, every: int | None = None, *, run_id: str = "",
                 write: Callable[[Path, bytes], None] | None = None,
                 read: Callable[[Path], bytes | None] | None = None, code: str = "") -> None:
        if every is not None and int(every) < 1:
            raise ValueError(f"checkpoint_every={every!r} must be a positive number of env steps")
        self.path = None if path is None else Path(path)
        self.every = None if every is None else int(every)
        self.run_id = str(run_id)
        #: the code that writes it (the runner: the git commit); a checkpoint another code wrote is not resumed
        self.code = str(code)
        self.ignored: str | None = None   # why a checkpoint on disk was not resumed, if one was not
        self.unsupported: str | None = None   # why this run saves none although checkpoints are on (the method says)
        self.restored_elapsed = 0.0       # wall seconds of the attempts before this one (a resumed run)
        self._write = write
        self._read = read or _read_file   # the runner's Ray backend reads and writes through the head node
        self._next: int | None = None
        self._log: Any = None
        self.saves = 0          # checkpoints written by this process
        self.save_s = 0.0       # seconds they took
        self.resumed_at: int | None = None   # env steps of the state restored, if any
        self.last_bytes = 0     # size of the last checkpoint written

    @property
    def enabled(self) -> bool:
        return self.path is not None and self.every is not None and self._write is not None

    def attach(self, log: Any) -> "Checkpoint":
        """Bind to the run's :class:`~algorithms.base.RunLog` (and through it, its budget)."""
        self._log = log
        return self

    def _schedule(self, count: int) -> None:
        self._next = (count // self.every + 1) * self.every

    def due(self) -> bool:
        """True at a boundary where a save is due (``every`` env steps since the last one)."""
        if not self.enabled:
            return False
        count = int(self._log.budget.meter.count)
        if self._next is None:
            self._schedule(count)
        return count >= self._next

    def offer(self, state: Callable[[], Any]) -> bool:
        """At a boundary: save ``state()`` if a save is due (``state`` is called only then). True if saved."""
        if not self.due():
            return False
        self.save(state())
        return True

    def save(self, method_state: Any) -> None:
        """Write the method's state and the run's harness state now."""
        if not self.enabled:
            return
        t0 = time.perf_counter()
        log, budget = self._log, self._log.budget
        blob = {"format": FORMAT, "run_id": self.run_id, "code": self.code, "method": method_state,
                "log": log.state_dict(),
                "meter": {"count": int(budget.meter.count), "closed": bool(budget.meter.closed)},
                "elapsed": float(budget.elapsed()), "stopped_by": budget._stopped_by}
        data = pickle.dumps(blob, protocol=pickle.HIGHEST_PROTOCOL)
        self._write(self.path, data)
        self.last_bytes = len(data)
        self._schedule(int(budget.meter.count))
        self.saves += 1
        self.save_s += time.perf_counter() - t0

    def restore(self) -> Any | None:
        """The method state of the last checkpoint of this run, with the run's harness state restored
        (curve, meter, wall clock); None when there is none (start from scratch)."""
        if not self.enabled:
            return None
        data = self._read(self.path)
        if data is None:
            return None
        try:
            blob = pickle.loads(data)
        except (pickle.UnpicklingError, EOFError, AttributeError, ImportError, ValueError) as e:
            raise RuntimeError(f"checkpoint {self.path} does not load ({type(e).__name__}: {e}); delete it to "
                               "start the run over") from None
        if not isinstance(blob, dict) or blob.get("format") != FORMAT or blob.get("run_id") != self.run_id:
            self.ignored = "another format or run id"
            return None
        if blob.get("code") != self.code:   # e.g. a failed run rerun after a fix: start over, not from its state
            self.ignored = f"written by code {blob.get('code')!r}, this is {self.code!r}"
            return None
        log, budget = self._log, self._log.budget
        log.load_state_dict(blob["log"])
        budget.meter.count = int(blob["meter"]["count"])
        budget.meter.closed = bool(blob["meter"]["closed"])
        budget._t0 = time.monotonic() - float(blob["elapsed"])
        self.restored_elapsed = float(blob["elapsed"])
        budget._stopped_by = blob["stopped_by"]
        self._schedule(budget.meter.count)
        self.resumed_at = int(budget.meter.count)
        return blob["method"]

    def scoped(self, name: str, restored: Mapping[str, Any] | None = None,
               also: Mapping[str, Any] | None = None) -> ScopedCheckpoint:
        """A view of this checkpoint for a part of a method that restores and offers its own state, as
        ``run_ea`` does inside the hybrid's EA phase: the view's :meth:`~ScopedCheckpoint.offer` saves
        ``{**also, name: state()}`` as the method state; its :meth:`~ScopedCheckpoint.restore` gives
        ``restored[name]`` -- the method state of the one :meth:`restore` its owner made at the run's start,
        which restored the run's harness state -- once, then None."""
        return ScopedCheckpoint(self, name, None if restored is None else restored.get(name), also)

    def summary(self) -> dict[str, Any]:
        """What the run's provenance records about its checkpoints."""
        return {"checkpoint_every": self.every, "checkpoints_saved": self.saves,
                "checkpoint_save_s": round(self.save_s, 4) if math.isfinite(self.save_s) else None,
                "checkpoint_bytes": self.last_bytes,
                "resumed_at_env_steps": self.resumed_at, "checkpoint_ignored": self.ignored,
                "checkpoint_unsupported": self.unsupported,
                "wall_s_before_resume": round(self.restored_elapsed, 3)}


class ScopedCheckpoint:
    """One part's view of a run's :class:`Checkpoint` (:meth:`Checkpoint.scoped`): the part's state is
    stored as ``{name: state}`` next to its owner's ``also`` in the one checkpoint of the run."""

    def __init__(self, parent: Checkpoint, name: str, state: Any, also: Mapping[str, Any] | None) -> None:
        self.parent, self.name, self._state, self.also = parent, str(name), state, dict(also or {})

    @property
    def enabled(self) -> bool:
        return self.parent.enabled

    def due(self) -> bool:
        return self.parent.due()

    def restore(self) -> Any | None:
        """The part's restored state (the owner's restore already set the harness state), once."""
        state, self._state = self._state, None
        return state

    def offer(self, state: Callable[[], Any]) -> bool:
        """At the part's boundary: save ``{**also, name: state()}`` if a save is due."""
        return self.parent.offer(lambda: {**self.also, self.name: state()})

    def save(self, method_state: Any) -> None:
        self.parent.save({**self.also, self.name: method_state})

    def summary(self) -> dict[str, Any]:
        return self.parent.summary()


def _read_file(path: Path) -> bytes | None:
    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        return None
