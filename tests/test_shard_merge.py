"""``--shard I/N`` splits a matrix deterministically and evenly; ``locobench merge`` gathers the folders."""
from __future__ import annotations

import random
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bench.run import runner, store
from bench.run.merge import MergeError, fingerprint, merge
from bench.run.plan import RateTable, load_rates, lpt_makespan
from bench.run.shard import ShardError, assign, expected_seconds, parse_shard, select_shard, shard_loads
from tests.synthetic import SynthRun, write_run

THESIS = Path(__file__).resolve().parents[1] / "bench" / "experiments" / "thesis.yaml"


def test_parse_shard_accepts_i_of_n_and_names_the_rule():
    assert parse_shard("1/4") == (1, 4)
    assert parse_shard(" 4 / 4 ") == (4, 4)
    for bad in ("0/4", "5/4", "1/0", "a/4", "3", "1/4/2", "-1/4"):
        with pytest.raises(ShardError, match="I/N|1..N"):
            parse_shard(bad)


@pytest.mark.parametrize("n", [1, 2, 3, 7, 16])
def test_shards_partition_the_thesis_matrix(n):
    specs = runner.expand(runner.load_experiment(THESIS), "thesis")
    table = load_rates()
    parts = [select_shard(specs, i, n, table) for i in range(1, n + 1)]
    ids = [s.run_id for p in parts for s in p]
    assert sorted(ids) == sorted(s.run_id for s in specs)   # every run exactly once
    assert len(set(ids)) == len(ids)
    # each shard keeps the matrix's order
    pos = {s.run_id: k for k, s in enumerate(specs)}
    for p in parts:
        assert [pos[s.run_id] for s in p] == sorted(pos[s.run_id] for s in p)


def test_shards_do_not_depend_on_the_order_of_the_runs():
    specs = runner.expand(runner.load_experiment(THESIS), "quick")
    table = load_rates()
    shuffled = list(specs)
    random.Random(3).shuffle(shuffled)
    assert assign(specs, 5, table) == assign(shuffled, 5, table)


def test_shards_are_balanced_by_expected_time():
    """LPT: no shard exceeds the lightest by more than the longest single run (the bound of the rule)."""
    specs = runner.expand(runner.load_experiment(THESIS), "thesis")
    table = load_rates()
    w = expected_seconds(specs, table)
    for n in (2, 4, 8):
        loads = shard_loads(specs, n, table)
        assert max(loads) - min(loads) <= max(w.values()) + 1e-6
        assert max(loads) == pytest.approx(lpt_makespan(w.values(), n))
        assert sum(loads) == pytest.approx(sum(w.values()))


def test_unknown_cells_weigh_as_the_slowest_known_rate():
    class S:
        def __init__(self, rid, task, steps):
            self.run_id, self.task, self.label, self.method, self.budget = rid, task, "m", "m", {"env_steps": steps}

    table = RateTable(rates={"a": {"m": 100.0}, "b": {"m": 10.0}}, machine={}, jobs=1)
    w = expected_seconds([S("1", "a", 1000), S("2", "b", 1000), S("3", "c", 1000)], table)
    assert w == {"1": 10.0, "2": 100.0, "3": 100.0}


def _runs(n: int = 4, **kw) -> list[SynthRun]:
    return [SynthRun("thesis/double_pendulum", "ea", seed=s, final=7000.0 + s, **kw) for s in range(n)]


def _ids(root: Path) -> set[str]:
    return {p.name for p in (root / "synthetic" / "smoke" / "runs").iterdir() if not p.name.startswith(".")}


def test_merge_gathers_disjoint_shards(tmp_path):
    runs = _runs(4)
    for k, r in enumerate(runs):
        write_run(tmp_path / f"shard{k % 2}", r)
    res = merge(tmp_path / "all", [tmp_path / "shard0", tmp_path / "shard1"])
    assert sorted(res.copied) == sorted(_ids(tmp_path / "shard0") | _ids(tmp_path / "shard1"))
    assert len(_ids(tmp_path / "all")) == 4
    for rid in _ids(tmp_path / "all"):
        rd = store.run_dir(tmp_path / "all", "synthetic", "smoke", rid)
        assert store.unfinished_reason(rd) is None
    again = merge(tmp_path / "all", [tmp_path / "shard0", tmp_path / "shard1"])
    assert len(again.identical) == 4 and not again.copied


def test_merge_takes_equal_numbers_with_other_wall_times(tmp_path):
    r = _runs(1)[0]
    a = write_run(tmp_path / "a", r)
    b = write_run(tmp_path / "b", SynthRun(**{**r.__dict__, "wall_s": 999.0}))   # same numbers, slower machine
    assert fingerprint(a) == fingerprint(b)
    res = merge(tmp_path / "a", [tmp_path / "b"])
    assert res.identical == [a.name]


def test_merge_refuses_conflicting_records_and_writes_nothing(tmp_path):
    r0, r1 = _runs(2)
    write_run(tmp_path / "a", r0)
    write_run(tmp_path / "b", r0)
    write_run(tmp_path / "b", r1)
    rd = store.run_dir(tmp_path / "b", "synthetic", "smoke", _ids(tmp_path / "a").pop())
    curve = pd.read_parquet(rd / "curve.parquet")
    curve.loc[curve.index[-1], "return_mean"] += 1e-9   # one number differs
    store.atomic_write_bytes(rd / "curve.parquet", curve.to_parquet())
    with pytest.raises(MergeError, match="different numbers"):
        merge(tmp_path / "dest", [tmp_path / "a", tmp_path / "b"])
    assert not (tmp_path / "dest").exists()   # nothing written, not even the run without a conflict
    with pytest.raises(MergeError, match="different numbers"):
        merge(tmp_path / "a", [tmp_path / "b"])   # against the destination's own record too
    assert len(_ids(tmp_path / "a")) == 1


def test_merge_prefers_done_and_keeps_what_is_there(tmp_path):
    r = _runs(1)[0]
    write_run(tmp_path / "dest", SynthRun(**{**r.__dict__, "state": "failed"}))
    write_run(tmp_path / "src", r)
    res = merge(tmp_path / "dest", [tmp_path / "src"])
    (rid,) = res.replaced
    assert store.read_state(store.run_dir(tmp_path / "dest", "synthetic", "smoke", rid)) == "done"
    write_run(tmp_path / "src2", SynthRun(**{**r.__dict__, "state": "failed"}))
    res = merge(tmp_path / "dest", [tmp_path / "src2"])   # a failed record never replaces a done one
    assert res.kept == [rid]
    assert store.read_state(store.run_dir(tmp_path / "dest", "synthetic", "smoke", rid)) == "done"


def test_merge_skips_unfinished_folders(tmp_path):
    r0, r1 = _runs(2)
    write_run(tmp_path / "src", r0)
    d = write_run(tmp_path / "src", SynthRun(**{**r1.__dict__, "corrupt": "no-status"}))
    res = merge(tmp_path / "dest", [tmp_path / "src"])
    assert len(res.copied) == 1 and str(d) in res.skipped
    assert _ids(tmp_path / "dest") == {store.run_dir(tmp_path / "src", "synthetic", "smoke", res.copied[0]).name}


def test_merge_refuses_a_folder_that_is_not_a_results_root(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(MergeError, match="results root"):
        merge(tmp_path / "dest", [tmp_path / "empty"])


def test_cli_shard_and_merge(tmp_path):
    """``run --shard`` refuses a bad value before any compute; ``merge`` reports and exits 2 on a conflict."""
    cli = [sys.executable, "-m", "bench.cli"]
    out = subprocess.run(cli + ["run", "thesis", "--profile", "quick", "--shard", "3/2", "--dry-run"],
                         capture_output=True, text=True)
    assert out.returncode == 2 and "1..N" in out.stderr
    out = subprocess.run(cli + ["run", "thesis", "--profile", "quick", "--shard", "1/3", "--dry-run"],
                         capture_output=True, text=True)
    assert out.returncode == 0 and "shard 1/3:" in out.stdout and "(split " in out.stdout
    n_runs = int(out.stdout.split("shard 1/3:")[1].split()[0])
    assert n_runs == len(select_shard(runner.expand(runner.load_experiment(THESIS), "quick"), 1, 3, load_rates()))
    for k, r in enumerate(_runs(2)):
        write_run(tmp_path / f"s{k}", r)
    out = subprocess.run(cli + ["merge", str(tmp_path / "s0"), str(tmp_path / "s1"), "--into", str(tmp_path / "m")],
                         capture_output=True, text=True)
    assert out.returncode == 0 and "2 copied" in out.stdout


def test_the_checkpoint_interval_is_not_a_number_of_the_record(tmp_path):
    """Two records of one run id saved at other checkpoint intervals hold the same numbers: no conflict."""
    import json

    r = _runs(1)[0]
    a, b = write_run(tmp_path / "a", r), write_run(tmp_path / "b", r)
    spec = json.loads((b / "spec.json").read_text())
    store.atomic_write_bytes(b / "spec.json", store.json_bytes({**spec, "checkpoint_every": 12345}))
    assert fingerprint(a) == fingerprint(b)
    spec["seed"] = 99
    store.atomic_write_bytes(b / "spec.json", store.json_bytes(spec))
    assert fingerprint(a) != fingerprint(b)   # another spec field does count


def test_records_one_ulp_apart_in_a_small_column_conflict(tmp_path):
    """Values near 1e-12 that differ in their last bit are different numbers (no rounded text comparison)."""
    r0 = _runs(1)[0]
    a, b = write_run(tmp_path / "a", r0), write_run(tmp_path / "b", r0)
    curve = pd.read_parquet(b / "curve.parquet")
    col = curve["return_std"].to_numpy().copy()
    col[-1] = 1.2345678912345e-12
    curve["return_std"] = col
    store.atomic_write_bytes(b / "curve.parquet", curve.to_parquet())
    curve_a = pd.read_parquet(a / "curve.parquet")
    curve_a["return_std"] = np.nextafter(col, 1.0)   # one ulp above b's values
    store.atomic_write_bytes(a / "curve.parquet", curve_a.to_parquet())
    assert fingerprint(a) != fingerprint(b)
    with pytest.raises(MergeError, match="different numbers"):
        merge(tmp_path / "a", [tmp_path / "b"])
