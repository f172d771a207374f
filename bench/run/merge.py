"""Gather the results folders of several shards or machines into one (``locobench merge``).

Each source is a results root, as ``locobench run --results`` writes it
(``<root>/<experiment>/<profile>/runs/<run_id>/``, docs/CONTRACTS.md). For every run id:

* a finished record (``done`` or ``failed``) is copied where the destination has none, or has
  only an unfinished or corrupt folder;
* a ``done`` record replaces a ``failed`` one (the runner would rerun the failed run anyway);
  a ``failed`` one never replaces anything;
* two ``done`` records of one run id must hold the same numbers: the same spec, the same
  final scores, the same policy arrays and the same curve, scalar and extra tables up to
  their wall-clock columns (a run's id fixes its numbers; only the time it took may differ).
  Records that differ are a conflict, and a merge with any conflict writes nothing;
* a folder a live runner holds (``running``) or that never finished is skipped and listed.

Records are copied into a temporary folder beside their final place and moved there with
one rename, so an interrupted merge leaves no half-copied record under a run id, and no
record already in the destination is lost: one is only replaced by a better one
(``failed`` or unfinished by ``done``) after the copy is complete.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from bench.run import store

#: curve / scalar columns that record when something happened, not what (may differ between
#: two executions of one run id on different machines)
WALL_COLUMNS = ("wall_s",)
#: spec.json fields that schedule a run's work, not its numbers (left out of the comparison)
SPEC_SCHEDULE = ("checkpoint_every",)
#: status.json fields compared between two ``done`` records of one run id
STATUS_NUMBERS = ("state", "final_return_mean", "final_return_std", "final_validation_mean", "env_steps_used",
                  "stopped_by")


class MergeError(ValueError):
    """A source that is not a results root, or records of one run id that disagree."""


@dataclasses.dataclass
class MergeResult:
    copied: list[str] = dataclasses.field(default_factory=list)      # run ids new in the destination
    replaced: list[str] = dataclasses.field(default_factory=list)    # a failed / unfinished folder replaced
    identical: list[str] = dataclasses.field(default_factory=list)   # already there with the same numbers
    kept: list[str] = dataclasses.field(default_factory=list)        # the destination's record was better
    skipped: dict[str, str] = dataclasses.field(default_factory=dict)  # source folder -> why not merged

    def summary(self) -> str:
        return (f"{len(self.copied)} copied, {len(self.replaced)} replaced, {len(self.identical)} identical, "
                f"{len(self.kept)} kept, {len(self.skipped)} skipped")


def run_folders(root: Path) -> dict[tuple[str, str, str], Path]:
    """``(experiment, profile, run_id) -> folder`` of every run folder under a results root."""
    out = {}
    for runs in sorted(Path(root).glob("*/*/runs")):
        if not runs.is_dir():
            continue
        exp, profile = runs.parent.parent.name, runs.parent.name
        for rd in sorted(runs.iterdir()):
            if rd.is_dir() and not rd.name.startswith("."):
                out[(exp, profile, rd.name)] = rd
    return out


def _table_digest(path: Path) -> str:
    """The exact content of a table without its wall-clock columns: column names, dtypes and every value's
    bits (pandas' per-row hashes of the values, not a rounded text form)."""
    import pandas as pd

    df = pd.read_parquet(path)
    df = df.drop(columns=[c for c in df.columns if c in WALL_COLUMNS])
    h = hashlib.sha256(json.dumps([[str(c), str(t)] for c, t in df.dtypes.items()]).encode())
    h.update(pd.util.hash_pandas_object(df, index=True).values.tobytes())
    return h.hexdigest()


def fingerprint(rd: Path) -> str:
    """A digest of what a ``done`` record says (module doc): equal digests, equal numbers."""
    h = hashlib.sha256()
    st = store.read_status(rd) or {}
    h.update(json.dumps({k: st.get(k) for k in STATUS_NUMBERS}, sort_keys=True).encode())
    spec = json.loads((rd / "spec.json").read_text())
    for key in SPEC_SCHEDULE:
        spec.pop(key, None)
    h.update(json.dumps(spec, sort_keys=True).encode())
    for rel in sorted(st.get("files", [])):
        path = rd / rel
        if rel.endswith(".parquet"):
            h.update(f"{rel}:{_table_digest(path)}".encode())
        elif rel.endswith(".npz"):
            with np.load(path, allow_pickle=False) as z:
                for k in sorted(z.files):
                    h.update(f"{rel}:{k}:{z[k].dtype}:{z[k].shape}".encode())
                    h.update(np.ascontiguousarray(z[k]).tobytes())
    return h.hexdigest()


@dataclasses.dataclass
class _Choice:
    src: Path
    state: str
    digest: str | None


def _rank(state: str) -> int:
    return {"done": 2, "failed": 1}.get(state, 0)


def _choose(sources: list[Path], result: MergeResult) -> tuple[dict, list[str]]:
    """The best finished record of every run id over the sources, and the conflicts."""
    chosen: dict[tuple[str, str, str], _Choice] = {}
    conflicts: list[str] = []
    for root in sources:
        for key, rd in run_folders(root).items():
            state = store.read_state(rd)
            if state not in ("done", "failed"):
                result.skipped[str(rd)] = state
                continue
            new = _Choice(rd, state, fingerprint(rd) if state == "done" else None)
            old = chosen.get(key)
            if old is None or _rank(new.state) > _rank(old.state):
                chosen[key] = new
            elif new.state == old.state == "done" and new.digest != old.digest:
                conflicts.append(f"{'/'.join(key)}: {old.src} and {rd} hold different numbers")
    return chosen, conflicts


def _copy_into(src: Path, dst: Path) -> None:
    """Copy record ``src`` to ``dst`` through a temporary sibling and one rename; an existing ``dst``
    (a worse record) is moved aside first and removed only after the new one is in place."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.parent / f".{dst.name}.merge-tmp"
    old = dst.parent / f".{dst.name}.merge-old"
    for p in (tmp, old):
        if p.exists():
            shutil.rmtree(p)
    shutil.copytree(src, tmp, ignore=shutil.ignore_patterns(store.LOCK, "*.tmp"))
    if dst.exists():
        os.replace(dst, old)
    os.replace(tmp, dst)
    if old.exists():
        shutil.rmtree(old)


def _copy_locked(src: Path, dst: Path) -> bool:
    """:func:`_copy_into` holding the destination run's lock (False: a runner holds it; nothing copied)."""
    try:
        lock = store.RunLock(dst).acquire()
    except store.RunLocked:
        return False
    try:
        _copy_into(src, dst)
    finally:
        lock.release()
    return True


def merge(dest: str | Path, sources: Iterable[str | Path]) -> MergeResult:
    """Merge every source results root into ``dest`` (module doc). Raises :class:`MergeError`, writing
    nothing, when a source is not a results root or two ``done`` records of one run id disagree."""
    dest = Path(dest)
    srcs = [Path(s) for s in sources]
    if not srcs:
        raise MergeError("merge: no source results folder given")
    for s in srcs:
        if not s.is_dir() or not run_folders(s):
            raise MergeError(f"merge: {s} holds no <experiment>/<profile>/runs/<run_id> folders; expected a "
                             "results root (the --results folder of locobench run)")
    result = MergeResult()
    others = [s for s in srcs if not (dest.is_dir() and s.resolve() == dest.resolve())]
    chosen, conflicts = _choose(others, result)
    existing = run_folders(dest) if dest.is_dir() else {}
    for key, rd in existing.items():   # the destination's own records take part in the comparison
        c = chosen.get(key)
        if c is not None and c.state == "done" and store.read_state(rd) == "done" and fingerprint(rd) != c.digest:
            conflicts.append(f"{'/'.join(key)}: {rd} and {c.src} hold different numbers")
    if conflicts:
        raise MergeError("merge: conflicting records, nothing was written:\n  " + "\n  ".join(sorted(set(conflicts))))
    for key, c in sorted(chosen.items()):
        rd = store.run_dir(dest, *key)
        state = store.read_state(rd) if key in existing else "pending"
        if state == "running":
            result.skipped[str(c.src)] = "a runner holds it in the destination"
        elif state == "done":
            (result.identical if c.state == "done" else result.kept).append(key[2])
        elif state == "failed" and c.state == "failed":
            result.kept.append(key[2])
        elif not _copy_locked(c.src, rd):
            result.skipped[str(c.src)] = "a runner holds it in the destination"
        else:
            (result.copied if state == "pending" else result.replaced).append(key[2])
    return result
