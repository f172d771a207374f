"""Reference folders (``locobench report --reference-out``) and ``locobench compare``, on synthetic runs."""
from __future__ import annotations

import hashlib
import json
import re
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
    figs = {f"figures/{p.name}" for p in (d / "figures").iterdir()}
    assert {f"figures/{n}.png" for n in ("fig5_2", "fig5_4", "aggregates")} <= figs
    assert {f"figures/{n}.svg" for n in ("fig5_2", "fig5_4", "aggregates")} <= figs
    meta = json.loads((d / "meta.json").read_text())
    assert set(meta["files"]) == {"report.pdf", "leaderboard.md", "leaderboard.csv", "claims.json",
                                  "seeds.json", "meta.json", "index.html", "report.css", "report.js"} | figs
    assert meta["format"] == 2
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
    # seeds.json: each cell's per-seed final returns, bit for bit the runs' (JSON floats round-trip)
    runs = aggregate.load_for_spec(results, str(exp), "smoke").runs
    sj = json.loads((d / "seeds.json").read_text())
    assert sj["format"] == 2 and len(sj["cells"]) == 4
    for c in sj["cells"]:
        r = runs[(runs.task == c["task"]) & (runs.label == c["label"])].sort_values("seed")
        assert c["seeds"] == [0, 1, 2, 3, 4] and c["run_ids"] == list(r.run_id)
        assert c["final_returns"] == list(r.final_return_mean)
    md = (d / "leaderboard.md").read_text()
    assert md.startswith("### common budget (double_pendulum 40,000, walker2d 40,000 env steps per run)")
    assert cli_main(["leaderboard", str(exp), "--profile", "smoke", "--results", str(results), "--reps", str(REPS),
                     "--reports", str(d.parent / "lb")]) == 0
    assert md == capsys.readouterr().out  # exactly `locobench leaderboard --format md`


def test_the_same_results_agree_everywhere(ref, capsys):
    rc, c = _compare(capsys, ref[1], ref[2])
    assert rc == 0 and c["agree"] and c["reps"] == REPS  # the reference's reps by default
    assert [x["status"] for x in c["cells"]] == ["identical"] * 4 and len(c["claims"]) == 11
    assert {x["status"] for x in c["claims"]} == {"agree"}
    assert _claim(c, REACH)["reason"] == "both reproduced"
    for x in c["cells"]:  # same data, same bootstrap: identical numbers
        assert x["new"] == x["reference"] and x["p"] is None
        assert x["reason"] == "the same final returns bit for bit on all 5 seeds"
    assert c["summary"] == ("claims: 11 same verdict, 0 differ, 0 cannot compare; cells: 4 identical, 0 consistent, "
                            "0 inconsistent (Welch, Holm over 0 tested), 0 too few seeds to tell, 0 cannot compare "
                            "-> AGREES with the reference: the claims agree and no cell is inconsistent")
    rc = cli_main(["compare", str(ref[1]), "--reference", str(ref[2])])
    text = capsys.readouterr().out
    assert rc == 0 and text.rstrip().endswith("-> AGREES with the reference: the claims agree and no cell is "
                                              "inconsistent")
    assert re.search(rf"\n  IDENTICAL +{W} ppo: new IQM 5\d\d\d\.\d \[.*\] n=5; reference IQM 5\d\d\d\.\d \[.*\] "
                     r"n=5 \(the same final returns bit for bit on all 5 seeds\)\n", text)


def test_a_cell_far_outside_is_inconsistent_and_differs_though_the_claims_agree(ref, capsys, tmp_path):
    root = _copy(ref, tmp_path)
    write_spec_runs(root, ref[0], "smoke", {(W, "ppo"): 9000.0})  # same run ids, returns near 9000 not 5000
    rc, c = _compare(capsys, root, ref[2])
    assert rc == 1 and not c["agree"]
    assert {x["status"] for x in c["claims"]} == {"agree"}  # the walker2d claims stay inconclusive on both sides
    x = _cell(c, W, "ppo")
    assert x["status"] == "inconsistent"
    assert min(x["new"]["final_returns"]) > 8900 and max(x["reference"]["final_returns"]) < 5300
    assert x["p"] < 1e-6 and x["p_holm"] == x["p"]  # the only cell tested: Holm over 1
    assert x["reason"] == f"Welch p = {x['p']:.3g}, Holm-adjusted over 1 cell {x['p']:.3g} <= 0.05"
    assert [_cell(c, *k)["status"] for k in [(DP, "ea"), (DP, "ppo"), (W, "ea")]] == ["identical"] * 3
    assert c["summary"].endswith("cells: 3 identical, 0 consistent, 1 inconsistent (Welch, Holm over 1 tested), "
                                 "0 too few seeds to tell, 0 cannot compare -> DIFFERS from the reference: the "
                                 "claims agree, but 1 cell(s) are inconsistent after Holm's adjustment")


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
    assert _cell(c, DP, "ea")["status"] == "consistent"  # 4 of the same 5 returns: no sign of a difference
    assert c["new_runs"]["scored"] == 19
    assert c["summary"].endswith("-> DIFFERS from the reference: 1 claim verdict(s) differ")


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
        "too few seeds to tell", "under 3 seeds on a side (reference n=5, new n=1)")
    assert _cell(c, DP, "ea")["status"] == "identical"
    assert ("cells: 1 identical, 0 consistent, 0 inconsistent (Welch, Holm over 0 tested), 1 too few seeds to tell, "
            "2 cannot compare") in c["summary"]
    assert rc == 0  # everything comparable agrees (the walker2d claims stay inconclusive on both sides)


def test_a_reference_without_per_seed_returns_is_handled_honestly(ref, capsys, tmp_path):
    """A format-1 reference (no seeds.json): a cell whose IQM and CI are equal bit for bit is identical;
    any other cannot be tested (no per-seed returns), which is said and does not make the run differ."""
    ref_dir = shutil.copytree(ref[2], tmp_path / "ref")
    (ref_dir / "seeds.json").unlink()
    root = _copy(ref, tmp_path)
    write_spec_runs(root, ref[0], "smoke", {(W, "ppo"): 5001.0})
    rc, c = _compare(capsys, root, ref_dir)
    assert rc == 0 and c["per_seed_reference"] is False
    assert _cell(c, DP, "ea")["status"] == "identical"
    assert _cell(c, DP, "ea")["reason"] == "IQM and 95% CI equal bit for bit (the reference stores no per-seed returns)"
    x = _cell(c, W, "ppo")
    assert x["status"] == "cannot compare" and x["reason"].startswith("the reference stores no per-seed returns")
    assert x["reference"]["final_returns"] is None and len(x["new"]["final_returns"]) == 5
    assert c["summary"].endswith("cells: 3 identical, 0 consistent, 0 inconsistent (Welch, Holm over 0 tested), 0 too "
                                 "few seeds to tell, 1 cannot compare -> AGREES with the reference: the claims agree "
                                 "and no cell is inconsistent (the reference has no per-seed returns, so cells that "
                                 "are not bit-identical were not tested)")
    (ref_dir / "seeds.json").write_text('{"cells": [{"task": "t"}]}')  # present but malformed: a bad reference
    capsys.readouterr()
    assert cli_main(["compare", str(root), "--reference", str(ref_dir)]) == 2
    assert "seeds.json: malformed cells" in capsys.readouterr().err


def _side(returns, seeds=None, b=1e5):
    """One side of a cell as compare builds it (only the fields the judgement reads are meaningful)."""
    seeds = list(range(len(returns))) if seeds is None else seeds
    return {"statistic": "mean", "value": float(sum(returns) / len(returns)), "ci_low": float(min(returns)),
            "ci_high": float(max(returns)), "n": len(returns), "budget_env_steps": b, "env_steps_used": b,
            "seeds": seeds, "final_returns": [float(v) for v in returns]}


#: the four cells of the AMD EPYC run (issue 21) that fell outside each other's bootstrap CI, 3 seeds a side,
#: made up around the reported means: (reference returns, new returns)
AMD_CELLS = {("double_pendulum", "sb3_ppo"): ([148.5, 199.1, 226.3], [205.0, 233.3, 261.6]),   # 191.3 vs 233.3
             ("humanoid", "ea"): ([28.1, 36.0, 42.7], [52.3, 66.0, 77.3]),                       # 35.6 vs 65.2
             ("walker2d", "ppo"): ([-40.2, -8.1, 17.4], [10.2, 35.1, 64.2]),                     # -10.3 vs 36.5
             ("walker2d", "sb3_sac"): ([-3.2, 8.0, 17.7], [25.4, 40.9, 57.6])}                  # 7.5 vs 41.3


def test_the_four_amd_cells_are_consistent_not_a_failure():
    pairs = [(_side(r), _side(n)) for r, n in AMD_CELLS.values()]
    for r, n in pairs:  # the old rule: each mean outside the other's CI (here the sample's range) -> "differs"
        assert not r["ci_low"] <= n["value"] <= r["ci_high"] and not n["ci_low"] <= r["value"] <= n["ci_high"]
    # 17 further cells identical bit for bit, as most of the 21 were on the AMD machine
    same = [(_side([float(k), k + 1.5, k + 2.5]), _side([float(k), k + 1.5, k + 2.5])) for k in range(17)]
    out = reference.compare_cells(pairs + same)
    assert [x["status"] for x in out] == ["consistent"] * 4 + ["identical"] * 17
    p = [x["p"] for x in out[:4]]
    assert p == pytest.approx([0.2157, 0.03431, 0.1100, 0.04653], abs=1e-4)  # Welch; two under 0.05 unadjusted
    assert [x["p_holm"] for x in out[:4]] == pytest.approx([0.2200, 0.1372, 0.2200, 0.1396], abs=1e-4)  # Holm, m=4
    assert out[1]["reason"] == "Welch p = 0.0343, Holm-adjusted over 4 cells 0.137 > 0.05"


def test_ten_seeds_clearly_apart_are_inconsistent_and_identical_values_identical():
    a = [100.0 + k for k in range(10)]
    out = reference.compare_cells([(_side(a), _side([v + 30 for v in a])),  # 30 apart, spread 3: far outside
                                   (_side(a), _side(list(a))),            # the same values on the same seeds
                                   (_side(a), _side(a[::-1], seeds=list(range(10))))])  # same values, other seeds
    assert out[0]["status"] == "inconsistent" and out[0]["p"] < 1e-12 and out[0]["p_holm"] == out[0]["p"] * 2
    assert (out[1]["status"], out[1]["reason"]) == ("identical", "the same final returns bit for bit on all 10 seeds")
    assert out[2]["status"] == "consistent" and out[2]["p"] == pytest.approx(1.0)  # not bit for bit per seed
    assert reference.compare_cells([(_side([1.0, 2.0]), _side([1.0, 2.5]))])[0]["status"] == \
        "too few seeds to tell"  # 2 a side: never tested
    # the same seeds within rounding (relative 1e-4) need no n either: another CPU's last bits
    assert reference.compare_cells([(_side([1.0, 2.0]), _side([1.0, 2.0 + 1e-12]))])[0]["status"] == "consistent"
    assert reference.compare_cells([(_side([5.0]), _side([5.0]))])[0]["status"] == "identical"  # identical needs no n


def test_holm_by_hand():
    # sorted 0.005, 0.01, 0.03, 0.04 times 4, 3, 2, 1 = 0.02, 0.03, 0.06, 0.04 -> non-decreasing 0.02, 0.03, 0.06, 0.06
    assert reference.holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert reference.holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])  # capped at 1
    assert reference.holm([]) == [] and reference.holm([0.04]) == [0.04]
    # at 0.05 only the two smallest are rejected, though all four are under 0.05 unadjusted
    assert [q <= 0.05 for q in reference.holm([0.01, 0.04, 0.03, 0.005])] == [True, False, False, True]
    # through compare_cells: no spread and different means (p = 0) vs 2 of 5 values moved (p = 0.24)
    out = reference.compare_cells([(_side(a), _side(b)) for a, b in [
        ([0.0] * 5, [1.0] * 5), ([0.0, 0, 0, 1, 1], [0.0, 1, 1, 1, 1])]])
    assert [x["status"] for x in out] == ["inconsistent", "consistent"]


def test_welch_by_hand_and_without_spread():
    # x = 1, 2, 3 (mean 2, var 1), y = 4, 5, 6, 7 (mean 5.5, var 5/3): se^2 = 1/3 + 5/12 = 0.75, t = -3.5/0.866
    # = -4.041, Welch df = 0.75^2 / ((1/3)^2/2 + (5/12)^2/3) = 4.959; two-sided p = 2 P(T_4.959 > 4.041) = 0.01008
    assert reference.welch_p([1, 2, 3], [4, 5, 6, 7]) == pytest.approx(0.01008, abs=1e-5)
    assert reference.welch_p([3, 3, 3], [3, 3, 3]) == 1.0 and reference.welch_p([3, 3, 3], [4, 4, 4]) == 0.0


def test_judge_cell_cannot_compare_one_side_or_another_budget():
    assert reference.judge_cell(_side([1.0, 2, 3]), None) == (reference.CANNOT, "only in the reference", None)
    assert reference.judge_cell(None, _side([1.0, 2, 3])) == (reference.CANNOT, "only in the new results", None)
    assert reference.judge_cell(_side([1.0, 2, 3]), _side([1.0, 2, 3], b=2e5)) == (
        reference.CANNOT, "different budgets (reference 100,000, new 200,000 env steps)", None)


def test_help_documents_the_statuses_and_exit_codes(capsys):
    with pytest.raises(SystemExit):
        cli_main(["compare", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    for s in ("identical", "consistent", "inconsistent", "too few seeds to tell", "Holm", "exit 0", "1 ", "2 "):
        assert s in out, s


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
    # --no-reference: the PDF and the web page (its folder), but none of the reference files
    assert sorted(p.name for p in (tmp_path / "c").iterdir()) == ["cmp-smoke", "cmp-smoke.pdf"]
    page = tmp_path / "c" / "cmp-smoke"
    assert (page / "index.html").is_file()
    assert not any((page / f).exists() for f in ("meta.json", "claims.json", "seeds.json", "leaderboard.csv"))


def test_rounding_between_cpus_is_consistent_not_a_zero_variance_difference():
    # every seed at the cap on both sides, one side rounded by 1e-7: Welch with no spread would give p = 0
    from bench.report import reference
    ref = {"statistic": "mean", "value": 7200.0, "ci_low": 7200.0, "ci_high": 7200.0, "n": 3, "budget_env_steps": 1e6,
           "env_steps_used": 1e6, "seeds": [0, 1, 2], "final_returns": [7200.0] * 3}
    new = dict(ref, final_returns=[7200.0 * (1 - 1e-7)] * 3)
    (row,) = reference.compare_cells([(ref, new)])
    assert row["status"] == reference.CONSISTENT and "within rounding" in row["reason"] and row["p"] is None
    far = dict(ref, final_returns=[7100.0] * 3)
    (row,) = reference.compare_cells([(ref, far)])
    assert row["status"] == reference.INCONSISTENT
