"""The PDF report and the leaderboard CLI, read back."""
from __future__ import annotations

import numpy as np
import pytest
from pypdf import PdfReader
from synthetic import SynthRun, make_thesis_results, write_runs

from bench.analysis import aggregate, leaderboard
from bench.cli import main as cli_main
from bench.report import report


def _text(pdf) -> list[str]:
    return [p.extract_text() for p in PdfReader(pdf).pages]


def test_report_has_every_section_and_figure(tmp_path):
    res = make_thesis_results(tmp_path / "results", experiment="exp", profile="smoke", seeds=3)
    t = aggregate.load_tables(res, "exp", "smoke")
    out = report.write_report(t, tmp_path / "r.pdf", "exp", "smoke", reps=100, filmstrips=False)
    pages = _text(out)
    # title, provenance, completeness, claims, leaderboard, 9 figures, filmstrips
    assert len(pages) == 5 + 9 + 1
    for i, title in enumerate(["locobench report", "Provenance", "Matrix completeness", "Thesis claims", "Leaderboard"]):
        assert title in pages[i]
    assert "[REPRODUCED] PPO beats EA on walker2d" in pages[3]
    assert "Excluded runs" in pages[2] and "synthetic failure" in pages[2]  # the failed run is listed
    assert "Fig 5.2" in pages[5] and "Niche study" in pages[12]
    assert "Gait filmstrips" in pages[-1]


def test_hybrid_runs_without_a_ppo_phase_are_named(tmp_path):
    runs = [SynthRun("thesis/quadruped", "hybrid", 0, 1500, candidates=[(0, 1500)]),
            SynthRun("thesis/quadruped", "hybrid", 1, 1400)]  # no candidates: the EA used the budget
    t = aggregate.load_tables(write_runs(tmp_path / "results", runs, "exp", "smoke"), "exp", "smoke")
    lines = report.hybrid_without_ppo_lines(t)
    bare = t.runs[t.runs.seed == 1].run_id.iloc[0]
    assert "1 hybrid run(s) never reached the PPO phase" in lines[1]
    assert len(lines) == 3 and bare in lines[2] and "seed 1" in lines[2]
    assert report.hybrid_without_ppo_lines(aggregate.load_tables(tmp_path / "none")) == []


def test_report_over_empty_results_says_what_is_missing(tmp_path):
    t = aggregate.load_tables(tmp_path / "nothing", "none", "smoke")
    pages = _text(report.write_report(t, tmp_path / "e.pdf", "none", "smoke", reps=50, filmstrips=False))
    assert "No finished runs" in pages[1] and "whole matrix is missing" in pages[2]
    assert "no finished ea runs" in pages[3]
    assert sum("no data" in p for p in pages) >= 9


def test_report_cli_with_filmstrip(tmp_path):
    from algorithms.policies import NetworkPolicy, PolicySpec
    spec = PolicySpec((6, 32, 16, 1))
    pol = NetworkPolicy(spec, spec.xavier(np.random.default_rng(0))).to_arrays()
    write_runs(tmp_path / "results", [SynthRun("thesis/double_pendulum", "ea", 0, 100.0, policy=pol),
                                      SynthRun("thesis/double_pendulum", "sb3_ppo", 0, 90.0, policy={"w": np.zeros(2)})],
               "fs", "smoke")
    rc = cli_main(["report", "fs", "--profile", "smoke", "--results", str(tmp_path / "results"),
                   "--reports", str(tmp_path / "reports"), "--reps", "50"])
    assert rc == 0
    pdf = tmp_path / "reports" / "fs-smoke.pdf"
    strips = tmp_path / "reports" / "fs-smoke"
    assert (strips / "thesis_double_pendulum-ea.png").stat().st_size > 1000
    assert (strips / "thesis_double_pendulum-ea.gif").stat().st_size > 1000
    text = "\n".join(_text(pdf))
    assert "thesis/double_pendulum - ea" in text and "sb3_ppo" in text and "skipped" in text


def test_leaderboard_cli_formats(tmp_path, capsys):
    make_thesis_results(tmp_path / "results", experiment="exp", profile="smoke", seeds=3, corrupt=False)
    for fmt in ("md", "csv", "html"):
        rc = cli_main(["leaderboard", "exp", "--profile", "smoke", "--results", str(tmp_path / "results"),
                       "--reports", str(tmp_path / "reports"), "--format", fmt, "--reps", "100",
                       "--out", str(tmp_path / f"lb.{fmt}")])
        assert rc == 0
        assert (tmp_path / "reports" / f"exp-smoke-leaderboard.{fmt}").read_text() == (tmp_path / f"lb.{fmt}").read_text()
    md = (tmp_path / "lb.md").read_text().splitlines()
    assert md[2].startswith("| 1 | ppo |") and md[3].startswith("| 2 | ea |")
    import pandas as pd
    csv = pd.read_csv(tmp_path / "lb.csv")
    assert list(csv.label[:2]) == ["ppo", "ea"] and (csv.aggregate_ci_low <= csv.aggregate_iqm).all()


def test_leaderboard_numbers_do_not_move_when_a_method_is_added(tmp_path):
    base = [SynthRun("thesis/walker2d", "ea", s, 3000.0 + 100 * s) for s in range(3)]
    t1 = aggregate.load_tables(write_runs(tmp_path / "a", base))
    t2 = aggregate.load_tables(write_runs(tmp_path / "b", base + [SynthRun("thesis/walker2d", "ppo", s, 7000.0)
                                                                   for s in range(3)]))
    r1 = leaderboard.leaderboard_table(t1, reps=100)[0].set_index("label").loc["ea"]
    r2 = leaderboard.leaderboard_table(t2, reps=100)[0].set_index("label").loc["ea"]
    assert r1.aggregate_iqm == r2.aggregate_iqm and r1.aggregate_ci_low == r2.aggregate_ci_low
    assert r1["rank"] == 1 and r2["rank"] == 2
