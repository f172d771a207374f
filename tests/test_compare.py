"""Reference folders (``locobench report --reference-out``) and ``locobench compare``, on synthetic runs."""
from __future__ import annotations

import hashlib
import json
import shutil

import pandas as pd
import pytest
from synthetic import write_spec_runs

from bench.analysis import aggregate, leaderboard
from bench.cli import main as cli_main
from bench.report import figures, reference
from bench.run import spec

SPEC = """
name: cmp
tasks: [thesis/double_pendulum, thesis/walker2d]
methods:
  - {method: ea, label: ea}
  - {method: ppo, label: ppo}
seeds: 5
profiles:
  smoke:
    budget: {env_steps: 40_000, eval_every: 10_000, eval_episodes: 2}
"""
DP, W = "thesis/double_pendulum", "thesis/walker2d"
#: both reach the double pendulum's 7200 (the one claim decided at any budget with 5 seeds a side)
FINALS = {(DP, "ea"): 7200.0, (DP, "ppo"): 7150.0, (W, "ea"): 3000.0, (W, "ppo"): 5000.0}
REPS = 30
REACH = "EA and PPO both reach the double pendulum's theoretical maximum"


@pytest.fixture(scope="module")
def ref(tmp_path_factory):
    """(yaml, results root, reference folder, report's stderr) of one synthetic 5-seed matrix."""
    d = tmp_path_factory.mktemp("cmp")
    exp = d / "cmp.yaml"
    exp.write_text(SPEC)
    write_spec_runs(d / "results", exp, "smoke", FINALS)
    rc = cli_main(["report", str(exp), "--profile", "smoke", "--results", str(d / "results"), "--reports",
                   str(d / "reports"), "--reps", str(REPS), "--no-filmstrips", "--reference-out", str(d / "ref")])
    assert rc == 0
    return exp, d / "results", d / "ref"


def _copy(ref, tmp_path):
    """A copy of the reference's results root to perturb."""
    return shutil.copytree(ref[1], tmp_path / "results")


def _compare(capsys, results, ref_dir, *extra):
    capsys.readouterr()
    rc = cli_main(["compare", str(results), "--reference", str(ref_dir), "--json", *extra])
    out = capsys.readouterr().out
    return rc, json.loads(out)


def _cell(c, task, label):
    return next(x for x in c["cells"] if (x["task"], x["label"]) == (task, label))


def _claim(c, name):
    return next(x for x in c["claims"] if x["claim"] == name)


def test_reference_folder_holds_every_output(ref, capsys):
    exp, results, d = ref
    figs = {f"figures/{n}.png" for n in figures.FIGURES}
    meta = json.loads((d / "meta.json").read_text())
    assert set(meta["files"]) == {"report.pdf", "leaderboard.md", "leaderboard.csv", "claims.json",
                                  "meta.json"} | figs
    for f in meta["files"]:
        assert (d / f).stat().st_size > 100, f
    assert (d / "report.pdf").read_bytes() == (d.parent / "reports" / "cmp-smoke.pdf").read_bytes()
    assert meta["experiment"] == "cmp" and meta["profile"] == "smoke" and meta["experiment_file"] == str(exp)
    assert meta["runs"] == {"scored": 20, "not_scored": 0, "not_in_current_spec": 0, "expected": 20,
                            "first_start": "2024-01-01T00:00:00", "last_end": "2024-01-01T00:01:00",
                            "total_wall_s": 1200.0}
    assert meta["git"] == {"commit": "0" * 40, "dirty": False}  # the runs' provenance, not the reader's checkout
    assert meta["machine"]["host"] == "synthetic-host" and meta["packages"]["mujoco"] == "synthetic"
    assert meta["lock_drift"] is None  # synthetic provenance records none: said as "not recorded"
    assert meta["scoring"] == {"reps": REPS, "bootstrap_seed": 0, "normalization": "v1",
                               "ci": "95% percentile bootstrap"}
    # claims.json is byte for byte what `locobench claims --json` prints
    capsys.readouterr()
    assert cli_main(["claims", str(exp), "--profile", "smoke", "--results", str(results), "--json",
                     "--reps", str(REPS)]) == 0
    assert (d / "claims.json").read_text() == capsys.readouterr().out
    # leaderboard.csv: one row per task x label, the leaderboard's own numbers
    cells = pd.read_csv(d / "leaderboard.csv")
    assert list(cells.columns) == reference.CELL_COLUMNS and len(cells) == 4
    board, _ = leaderboard.leaderboard_table(aggregate.load_for_spec(results, str(exp), "smoke"), reps=REPS)
    for r in cells.itertuples():
        row = board[board.label == r.label].iloc[0]
        assert (r.n, r.statistic, r.budget_env_steps, r.env_steps_used) == (5, "IQM", 40_000, 40_000)
        assert (r.value, r.ci_low, r.ci_high) == pytest.approx(
            (row[f"{r.task} IQM"], row[f"{r.task} lo"], row[f"{r.task} hi"]), rel=1e-12)
        assert r.ci_low < r.value < r.ci_high
    assert cells.set_index(["task", "label"]).loc[(W, "ppo"), "rank"] == 1
    md = (d / "leaderboard.md").read_text()
    assert md.startswith("### common budget (double_pendulum 40,000, walker2d 40,000 env steps per run)")
    assert cli_main(["leaderboard", str(exp), "--profile", "smoke", "--results", str(results), "--reps", str(REPS),
                     "--reports", str(d.parent / "lb")]) == 0
    assert md == capsys.readouterr().out  # exactly `locobench leaderboard --format md`


def test_the_same_results_agree_everywhere(ref, capsys):
    rc, c = _compare(capsys, ref[1], ref[2])
    assert rc == 0 and c["agree"] and c["reps"] == REPS  # the reference's reps by default
    assert [x["status"] for x in c["cells"]] == ["agree"] * 4 and len(c["claims"]) == 11
    assert {x["status"] for x in c["claims"]} == {"agree"}
    assert _claim(c, REACH)["reason"] == "both reproduced"
    for x in c["cells"]:  # same data, same bootstrap: identical numbers
        assert x["new"] == x["reference"]
    assert c["summary"] == ("claims: 11 same verdict, 0 differ, 0 cannot compare; cells: 4 agree, 0 differ, "
                            "0 cannot compare -> AGREES with the reference")
    rc = cli_main(["compare", str(ref[1]), "--reference", str(ref[2])])
    text = capsys.readouterr().out
    assert rc == 0 and text.rstrip().endswith("-> AGREES with the reference")
    assert f"AGREE           {W} ppo: new IQM" in text


def test_a_cell_far_outside_differs(ref, capsys, tmp_path):
    root = _copy(ref, tmp_path)
    write_spec_runs(root, ref[0], "smoke", {(W, "ppo"): 9000.0})  # same run ids, returns near 9000 not 5000
    rc, c = _compare(capsys, root, ref[2])
    assert rc == 1 and not c["agree"]
    x = _cell(c, W, "ppo")
    assert x["status"] == "differs" and x["new"]["value"] > 9000 > x["reference"]["ci_high"]
    assert x["reason"].startswith(f"new {x['new']['value']:.4g} outside the reference CI")
    assert "reference 5" in x["reason"] and "outside the new CI" in x["reason"]
    assert [_cell(c, *k)["status"] for k in [(DP, "ea"), (DP, "ppo"), (W, "ea")]] == ["agree"] * 3
    assert c["summary"].endswith("cells: 3 agree, 1 differ, 0 cannot compare -> DIFFERS from the reference")


def test_fewer_seeds_change_a_verdict_and_the_claim_differs(ref, capsys, tmp_path):
    root = _copy(ref, tmp_path)
    t = aggregate.load_for_spec(root, str(ref[0]), "smoke")
    gone = t.runs[(t.runs.task == DP) & (t.runs.label == "ea") & (t.runs.seed == 4)].run_dir.iloc[0]
    shutil.rmtree(gone)
    rc, c = _compare(capsys, root, ref[2])
    assert rc == 1
    x = _claim(c, REACH)
    assert x["status"] == "differs" and x["reason"] == "reference reproduced, new inconclusive"
    assert "EA has 4 finished in-budget seed(s), needs >= 5" in x["new_reason"]
    assert [y["claim"] for y in c["claims"] if y["status"] != "agree"] == [REACH]
    assert _cell(c, DP, "ea")["new"]["n"] == 4
    assert c["new_runs"]["scored"] == 19


def test_cells_on_one_side_or_without_a_ci_cannot_be_compared(ref, capsys, tmp_path):
    root = _copy(ref, tmp_path)
    t = aggregate.load_for_spec(root, str(ref[0]), "smoke")
    for r in t.runs.itertuples():
        if (r.task, r.label) == (W, "ea") or ((r.task, r.label) == (W, "ppo") and r.seed > 0):
            shutil.rmtree(r.run_dir)
    ref_dir = shutil.copytree(ref[2], tmp_path / "ref")
    cells = pd.read_csv(ref_dir / "leaderboard.csv")
    cells[~((cells.task == DP) & (cells.label == "ppo"))].to_csv(ref_dir / "leaderboard.csv", index=False)
    rc, c = _compare(capsys, root, ref_dir)
    assert (_cell(c, W, "ea")["status"], _cell(c, W, "ea")["reason"]) == ("cannot compare", "only in the reference")
    assert _cell(c, W, "ea")["new"] is None
    assert (_cell(c, DP, "ppo")["status"], _cell(c, DP, "ppo")["reason"]) == ("cannot compare",
                                                                            "only in the new results")
    assert (_cell(c, W, "ppo")["status"], _cell(c, W, "ppo")["reason"]) == (
        "cannot compare", "no CI under 2 seeds (reference n=5, new n=1)")
    assert _cell(c, DP, "ea")["status"] == "agree"
    assert "cells: 1 agree, 0 differ, 3 cannot compare" in c["summary"]
    assert rc == 0  # everything comparable agrees (the walker2d claims stay inconclusive on both sides)


def test_compare_cell_by_hand():
    def side(v, lo, hi, n=5, b=1e5):
        return {"statistic": "IQM", "value": v, "ci_low": lo, "ci_high": hi, "n": n, "budget_env_steps": b,
                "env_steps_used": b}

    assert reference.compare_cell(side(10, 9, 11), side(10.5, 9.5, 12))[0] == "agree"
    assert reference.compare_cell(side(10, 9, 11), side(11, 10, 12))[0] == "agree"  # CI bounds are inside
    st, why = reference.compare_cell(side(10, 9, 11), side(11.5, 10.5, 12))  # both outside
    assert st == "differs" and why == ("new 11.5 outside the reference CI [9, 11]; reference 10 outside the new "
                                       "CI [10.5, 12]")
    st, why = reference.compare_cell(side(10, 9, 11), side(10.5, 10.2, 12))  # one way only is enough to differ
    assert st == "differs" and why == "reference 10 outside the new CI [10.2, 12]"
    assert reference.compare_cell(side(10, 9, 11, n=1), side(10, 9, 11)) == (
        "cannot compare", "no CI under 2 seeds (reference n=1, new n=5)")
    assert reference.compare_cell(side(10, 9, 11), side(10, 9, 11, b=2e5)) == (
        "cannot compare", "different budgets (reference 100,000, new 200,000 env steps)")


def test_empty_results_compare_nothing_and_exit_1(ref, capsys, tmp_path):
    (tmp_path / "empty").mkdir()
    rc, c = _compare(capsys, tmp_path / "empty", ref[2])
    assert rc == 1 and c["new_runs"]["scored"] == 0
    assert {x["status"] for x in c["cells"]} == {"cannot compare"}
    assert _claim(c, REACH)["status"] == "differs"


@pytest.mark.parametrize("break_it, culprit", [
    ("rm-meta", "meta.json: missing"),
    ("bad-meta", "meta.json: unreadable"),
    ("no-profile-field", "meta.json: field 'profile' is missing"),
    ("rm-claims", "claims.json: missing"),
    ("profile", "profile='quick' is not defined; defined profiles: ['smoke']"),
    ("experiment", "'nope'"),
    ("results", "RESULTS_DIR"),
    ("reference", "not a directory"),
])
def test_bad_input_exits_2_naming_the_culprit(ref, capsys, tmp_path, break_it, culprit):
    ref_dir = shutil.copytree(ref[2], tmp_path / "ref")
    results, extra = ref[1], []
    if break_it == "rm-meta":
        (ref_dir / "meta.json").unlink()
    elif break_it == "bad-meta":
        (ref_dir / "meta.json").write_text("{not json")
    elif break_it == "no-profile-field":
        m = json.loads((ref_dir / "meta.json").read_text())
        del m["profile"]
        (ref_dir / "meta.json").write_text(json.dumps(m))
    elif break_it == "rm-claims":
        (ref_dir / "claims.json").unlink()
    elif break_it == "profile":
        extra = ["--profile", "quick"]
    elif break_it == "experiment":
        extra = ["--experiment", "nope"]
    elif break_it == "results":
        results = tmp_path / "no-such-results"
    elif break_it == "reference":
        ref_dir = tmp_path / "no-such-ref"
    capsys.readouterr()
    rc = cli_main(["compare", str(results), "--reference", str(ref_dir), *extra])
    out, err = capsys.readouterr()
    assert rc == 2 and out == ""
    assert err.startswith("locobench compare: ") and culprit in err and "Traceback" not in err


def test_meta_reads_the_runs_provenance_as_the_runner_writes_it(tmp_path):
    t = aggregate.load_tables(tmp_path / "none", "thesis", "quick")
    run = {"python": "3.12.1", "packages": {"torch": "2.13.0", "mujoco": "4.1.0"},
           "git": {"commit": "abc123", "dirty": False}, "start": "2026-12-16T01:00:00+00:00",
           "end": "2026-12-16T02:00:00+00:00", "wall_s": 3600.0,
           "host": {"hostname": "box", "cpu": "Some CPU", "cpu_count": 2},
           "lock_drift": [{"package": "mujoco", "locked": "4.0.0", "installed": "4.1.0"}]}
    t.provenance = [run, {**run, "git": {"commit": "def456", "dirty": True}, "start": "2026-12-16T00:30:00+00:00"}]
    m = reference.meta(t, "thesis", "quick", reps=2000)
    assert m["git"] == {"commit": ["abc123", "def456"], "dirty": True}  # two commits: both named
    assert m["machine"] == {"host": "box", "cpu": "Some CPU", "cores": 2}
    assert m["packages"] == {"mujoco": "4.1.0", "python": "3.12.1", "torch": "2.13.0"}
    assert m["lock_drift"] == [{"package": "mujoco", "locked": "4.0.0", "installed": "4.1.0"}]
    assert (m["runs"]["first_start"], m["runs"]["last_end"], m["runs"]["total_wall_s"]) == (
        "2026-12-16T00:30:00+00:00", "2026-12-16T02:00:00+00:00", 7200.0)
    assert m["experiment_sha256"] == hashlib.sha256((spec.EXPERIMENTS_DIR / "thesis.yaml").read_bytes()).hexdigest()


def test_report_writes_the_reference_next_to_the_pdf_by_default_and_not_with_no_reference(ref, tmp_path, monkeypatch):
    monkeypatch.setattr(figures, "FIGURES", {"fig5_2": figures.FIGURES["fig5_2"]})  # one figure: fast
    base = ["report", str(ref[0]), "--profile", "smoke", "--results", str(ref[1]), "--reps", "5", "--no-filmstrips"]
    assert cli_main(base + ["--reports", str(tmp_path / "a")]) == 0
    m = json.loads((tmp_path / "a" / "cmp-smoke" / "meta.json").read_text())
    assert "figures/fig5_2.png" in m["files"] and m["scoring"]["reps"] == 5
    assert cli_main(base + ["--out", str(tmp_path / "b" / "x.pdf")]) == 0
    assert (tmp_path / "b" / "x" / "report.pdf").read_bytes() == (tmp_path / "b" / "x.pdf").read_bytes()
    assert cli_main(base + ["--reports", str(tmp_path / "c"), "--no-reference"]) == 0
    assert sorted(p.name for p in (tmp_path / "c").iterdir()) == ["cmp-smoke.pdf"]
