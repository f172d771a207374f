"""The results store: atomic writes, record integrity, run locks, states."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from bench.run import store  # noqa: E402


def make_record(rd: Path, state: str = "done", final=1.5) -> None:
    files = {
        "spec.json": store.json_bytes({"run_id": rd.name}),
        "provenance.json": store.json_bytes({"wall_s": 1.0}),
        "curve.parquet": store.parquet_bytes([{"curve": "main", "env_steps": 10, "return_mean": final}],
                                             ["curve", "env_steps"]),
        "scalars.parquet": store.parquet_bytes([], ["env_steps", "wall_s"]),
        "extras/niches.parquet": store.parquet_bytes([{"generation": 0, "niche_id": 3}]),
        "policy.npz": store.npz_bytes({"w0": np.arange(6.0).reshape(2, 3)}),
    }
    store.write_record(rd, files, {"state": state, "error": None, "traceback": None, "final_return_mean": final})


def test_run_dir_layout(tmp_path):
    assert store.run_dir(tmp_path, "thesis", "quick", "ab" * 8) == tmp_path / "thesis" / "quick" / "runs" / ("ab" * 8)


def test_atomic_write_replaces_and_leaves_no_temp(tmp_path):
    p = tmp_path / "d" / "x.json"
    store.atomic_write_bytes(p, b"one")
    store.atomic_write_bytes(p, b"two")
    assert p.read_bytes() == b"two" and os.listdir(p.parent) == ["x.json"]

    with pytest.raises(TypeError):
        store.atomic_write_bytes(p, 12345)  # write fails -> old content stays, temp removed
    assert p.read_bytes() == b"two" and os.listdir(p.parent) == ["x.json"]


def test_record_round_trip_and_states(tmp_path):
    rd = tmp_path / "runs" / "0123456789abcdef"
    assert store.read_state(rd) == "pending"
    make_record(rd)
    assert store.read_state(rd) == "done" and store.check_record(rd) is None
    st = json.loads((rd / "status.json").read_text())
    assert st["files"] == sorted(["spec.json", "provenance.json", "curve.parquet", "scalars.parquet",
                                  "extras/niches.parquet", "policy.npz"])
    with np.load(rd / "policy.npz", allow_pickle=False) as z:
        np.testing.assert_array_equal(z["w0"], np.arange(6.0).reshape(2, 3))
    assert list(pd.read_parquet(rd / "scalars.parquet").columns) == ["env_steps", "wall_s"]
    assert list(pd.read_parquet(rd / "curve.parquet").columns)[:3] == ["curve", "env_steps", "return_mean"]
    # damage one listed file at a time
    for rel, damage in (("extras/niches.parquet", b"PAR1xx"), ("provenance.json", b"{"), ("policy.npz", b"")):
        good = (rd / rel).read_bytes()
        (rd / rel).write_bytes(damage)
        assert store.read_state(rd) == "corrupt", rel
        assert rel in store.check_record(rd)
        (rd / rel).write_bytes(good)
        assert store.read_state(rd) == "done"
    (rd / "curve.parquet").unlink()
    assert store.read_state(rd) == "corrupt"
    store.clear_run_dir(rd)
    assert store.read_state(rd) == "pending"


def test_status_variants(tmp_path):
    rd = tmp_path / "aaaaaaaaaaaaaaaa"
    make_record(rd, state="failed", final=None)
    assert store.read_state(rd) == "failed"
    make_record(rd, state="done", final=float("nan"))
    assert store.read_state(rd) == "corrupt"  # a done run must have a finite final return
    make_record(rd)
    (rd / "status.json").write_text(json.dumps({"state": "weird", "files": []}))
    assert "weird" in store.check_record(rd)
    (rd / "status.json").write_text("[1, 2]")
    assert store.read_state(rd) == "corrupt"
    other = tmp_path / "bbbbbbbbbbbbbbbb"
    make_record(other)
    (other / "spec.json").write_bytes(store.json_bytes({"run_id": "cccccccccccccccc"}))
    assert "does not match" in store.check_record(other)


def test_npz_refuses_object_arrays():
    with pytest.raises(TypeError, match="'bad'.*object"):
        store.npz_bytes({"bad": np.array([{"a": 1}], dtype=object)})


def test_lock_is_exclusive_across_processes_and_dies_with_holder(tmp_path):
    rd = tmp_path / "r"
    with store.RunLock(rd):
        assert store.is_locked(rd) and store.read_state(rd) == "running"
        code = ("import sys; sys.path.insert(0, %r); from pathlib import Path; from bench.run.store import RunLock, "
                "RunLocked\ntry:\n    RunLock(Path(%r)).acquire(retries=1)\n    print('got')\nexcept RunLocked:\n"
                "    print('locked')") % (str(REPO), str(rd))
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
        assert out.stdout.strip() == "locked", out.stderr
        with pytest.raises(store.RunLocked):
            store.RunLock(rd).acquire(retries=1)
    assert not store.is_locked(rd) and store.read_state(rd) == "pending"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "got"
