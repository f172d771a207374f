"""The report (web page and PDF) and the leaderboard CLI, read back."""
from __future__ import annotations

import json
import re
import warnings

import numpy as np
import pandas.testing as pd_testing
import pytest
from pypdf import PdfReader
from synthetic import (
    SynthRun,
    make_thesis_results,
    write_run,
    write_runs,
    write_spec_runs,
)

from bench.analysis import aggregate, leaderboard
from bench.cli import main as cli_main
from bench.report import report


def _text(pdf) -> list[str]:
    return [p.extract_text() for p in PdfReader(pdf).pages]


def _html(site) -> str:
    return (site / "index.html").read_text()


def _section(html: str, sid: str) -> str:
    """The HTML of ``<section id=sid>``."""
    start = html.index(f'<section id="{sid}"')
    return html[start:html.index("</section>", start)]


@pytest.fixture(scope="module")
def thesis_report(tmp_path_factory):
    """The report of a synthetic thesis-like matrix (3 seeds, one failed and one corrupt run), written once."""
    tmp = tmp_path_factory.mktemp("report")
    # a name no other test's experiment file has (a CLI test registers "exp" as a path for the session)
    res = make_thesis_results(tmp / "results", experiment="synthetic-report", profile="smoke", seeds=3)
    t = aggregate.load_tables(res, "synthetic-report", "smoke")
    errors: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = report.write_report(t, tmp / "reports" / "synthetic-report-smoke.pdf", "synthetic-report", "smoke",
                                  reps=100, filmstrips=False, errors=errors)
    return {"pdf": out, "site": tmp / "reports" / "synthetic-report-smoke", "errors": errors, "warnings": caught,
            "tables": t}


def test_report_writes_a_web_page_and_its_pdf_with_every_section(thesis_report):
    site, pdf = thesis_report["site"], thesis_report["pdf"]
    assert thesis_report["errors"] == []
    assert pdf == site.parent / "synthetic-report-smoke.pdf" and pdf.read_bytes()[:5] == b"%PDF-"
    assert {"index.html", "report.css", "report.js"} <= {p.name for p in site.iterdir()}
    html = _html(site)
    for sid in ("summary", "claims", "leaderboard", "curves", "thesis", "niches", "aggregates", "replays",
                "provenance"):
        assert f'<section id="{sid}"' in html, sid
    assert "Reproducing Kammerland &amp; Hjohlman (2018)" in html
    # every figure as SVG on the page and as a 200 dpi PNG (the PDF's)
    from PIL import Image
    svgs = re.findall(r'<img src="(figures/[^"]+\.svg)"', html)
    assert len(svgs) >= 10 and all((site / s).is_file() for s in svgs)
    for s in svgs:
        png = site / s.replace(".svg", ".png")
        dpi = Image.open(png).info.get("dpi", (0, 0))
        assert round(dpi[0]) >= 200, png
    assert "figures/claims_forest.svg" in html
    text = "\n".join(_text(pdf))
    for heading in ("Summary", "Thesis claims", "Evidence per claim", "Leaderboard", "Learning curves",
                    "Thesis figures", "Niche study", "Gait replays", "Provenance and completeness"):
        assert heading in text, heading
    assert "synthetic failure" in text and "Excluded runs" in text  # the failed run is listed


def test_claims_at_a_glance(thesis_report):
    from bench.analysis import claims
    html = _html(thesis_report["site"])
    sec = _section(html, "claims")
    rows = re.findall(r'<tr class="claim"', sec)
    assert len(rows) == len(claims.CLAIMS)
    assert sec.count('<details class="claim-evidence"') == len(claims.CLAIMS)  # evidence folded away
    assert "PPO beats EA on walker2d in the long run" in sec and "(5.2, fig 5.4)" in sec
    assert "needs &gt;= 5" in sec and "Mann-Whitney U" in sec
    assert not re.search(r"\d,\d{3},\d{3}/\d", sec)  # no walls of per-seed step counts
    summary = _section(html, "summary")
    assert f"{len(claims.CLAIMS)} inconclusive" in summary  # 3 seeds a side decide nothing


def test_report_writes_no_library_warnings(thesis_report):
    assert [str(w.message) for w in thesis_report["warnings"]] == []


def test_humanized_numbers():
    from bench.report import humanize as H
    assert H.steps(2_758_516) == "2.8M" and H.steps(150_000) == "150k" and H.steps(940) == "940"
    assert H.steps(float("nan")) == "-" and H.steps(1.875e6) == "1.9M"
    assert H.text("steps EA 2,758,516/1,538,353/3,301,377 vs 8,000,000") == "steps EA (2.8M, 1.5M, 3.3M) vs 8M"
    assert H.text("budget 1,875,000 env steps; 7,200.5 return; 3/4/5 seeds") == \
        "budget 1.9M env steps; 7,200.5 return; (3, 4, 5) seeds"
    assert H.ci(0.98, 0.91, 1.0) == "0.98 [0.91, 1.00]" and H.pvalue(4.33e-5) == "p = 4.3e-05"
    assert H.shorten("a; " * 200, 50).endswith(" …") and len(H.shorten("a; " * 200, 50)) <= 52


def test_hybrid_runs_without_a_ppo_phase_are_named(tmp_path):
    runs = [SynthRun("thesis/quadruped", "hybrid", 0, 1500, candidates=[(0, 1500)]),
            SynthRun("thesis/quadruped", "hybrid", 1, 1400)]  # no candidates: the EA used the budget
    t = aggregate.load_tables(write_runs(tmp_path / "results", runs, "hybrid-no-ppo", "smoke"), "hybrid-no-ppo", "smoke")
    lines = report.hybrid_without_ppo_lines(t)
    bare = t.runs[t.runs.seed == 1].run_id.iloc[0]
    assert "1 hybrid run(s) never reached the PPO phase" in lines[1]
    assert len(lines) == 3 and bare in lines[2] and "seed 1" in lines[2]
    assert report.hybrid_without_ppo_lines(aggregate.load_tables(tmp_path / "none")) == []


def test_report_over_empty_results_says_what_is_missing(tmp_path):
    t = aggregate.load_tables(tmp_path / "nothing", "none", "smoke")
    pdf = report.write_report(t, tmp_path / "e.pdf", "none", "smoke", reps=50, filmstrips=False)
    html = _html(tmp_path / "e")
    assert "No finished runs" in html and "whole matrix is missing" in html and "nothing to rank" in html
    assert '<section id="claims"' not in html  # not a thesis experiment: no claims
    text = "\n".join(_text(pdf))
    assert "No finished runs" in text and "nothing to rank" in text


SPEC = """
name: {name}
tasks: [thesis/double_pendulum, thesis/walker2d]
methods:
  - {{method: ea, label: ea}}
  - {{method: ppo, label: ppo}}
  - {{method: sb3_ppo, label: sb3_ppo}}
seeds: 3
profiles:
  smoke:
    budget: {{env_steps: 40_000, eval_every: 10_000, eval_episodes: 2}}
    method_scale: {{sb3_ppo: 0.25}}
"""


def _spec(tmp_path, name="exp"):
    p = tmp_path / f"{name}.yaml"
    p.write_text(SPEC.format(name=name))
    return p


FINALS = {("thesis/double_pendulum", "ea"): 7000.0, ("thesis/double_pendulum", "ppo"): 6000.0,
          ("thesis/double_pendulum", "sb3_ppo"): 9000.0, ("thesis/walker2d", "ea"): 3000.0,
          ("thesis/walker2d", "ppo"): 5000.0, ("thesis/walker2d", "sb3_ppo"): 6500.0}


def _gait_results(tmp_path, name):
    """An EA run with a NetworkPolicy and an SB3 PPO run with its state_dict, on the double pendulum."""
    from algorithms.policies import NetworkPolicy, PolicySpec
    spec = PolicySpec((6, 32, 16, 1))
    pol = NetworkPolicy(spec, spec.xavier(np.random.default_rng(0))).to_arrays()
    import stable_baselines3 as sb3

    from algorithms.sb3 import SB3Policy
    from tasks.registry import get_task
    env = get_task("thesis/double_pendulum").make_env()
    sb3_pol = SB3Policy(sb3.PPO("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": [8, 8]})).to_arrays()
    env.close()
    exp = _spec(tmp_path, name)
    write_spec_runs(tmp_path / "results", exp, "smoke", {("thesis/double_pendulum", "ea"): 100.0}, policy=pol)
    write_spec_runs(tmp_path / "results", exp, "smoke", {("thesis/double_pendulum", "sb3_ppo"): 90.0}, policy=sb3_pol)
    return exp


def _report_cli(tmp_path, exp, capsys) -> str:
    rc = cli_main(["report", str(exp), "--profile", "smoke", "--results", str(tmp_path / "results"),
                   "--reports", str(tmp_path / "reports"), "--reps", "50"])
    assert rc == 0
    err = capsys.readouterr().err
    assert "Warning" not in err and "WARNING" not in err
    return err


def test_report_cli_with_gait_replays(tmp_path, capsys):
    """With the viewer built: one 3D replay per (task, label) on the web page, 4 still frames each in the PDF."""
    from bench.report import replay

    if not replay.BUNDLE.is_file():
        pytest.skip(f"SKIPPED: the replay viewer is not built ({replay.MAKE_HINT})")
    exp = _gait_results(tmp_path, "gait")
    err = _report_cli(tmp_path, exp, capsys)
    site = tmp_path / "reports" / "gait-smoke"
    assert f"written: web page {site / 'index.html'}" in err and "report [3/" in err  # progress per section
    assert "replay 1/2: thesis/double_pendulum - ea" in err and "replay frames 2/2" in err  # and per replay
    assert not (tmp_path / "reports" / "gait-smoke-filmstrips").exists()  # the viewer replaces the filmstrips
    assert (site / "assets" / "replay.js").read_bytes() == replay.BUNDLE.read_bytes()
    html = _html(site)
    sec = _section(html, "replays")
    for name in ("thesis_double_pendulum-ea", "thesis_double_pendulum-sb3_ppo"):  # SB3 policies replay too
        assert f'data-src="replays/{name}.json"' in sec and f'data-script="replays/{name}.js"' in sec
        rep = json.loads((site / "replays" / f"{name}.json").read_text())
        assert rep["task"] == "thesis/double_pendulum" and len(rep["frames"]) >= 2
        assert f"return {rep['return']:,.1f} over {rep['length']} steps" in sec  # its own episode's return
        for k in range(1, 5):
            assert (site / "replays" / f"{name}-{k}.png").read_bytes()[:4] == b"\x89PNG"
        assert f'src="replays/{name}-1.png"' not in html  # the stills are the PDF's, not the page's
    assert html.count('<script src="assets/replay.js"></script>') == 1 and "<canvas" in sec
    pdf = tmp_path / "reports" / "gait-smoke.pdf"
    text = "\n".join(_text(pdf))
    assert "thesis/double_pendulum - ea (seed" in text and "thesis/double_pendulum - sb3_ppo (seed" in text
    replay_pages = [p for p in PdfReader(pdf).pages if "Gait replays" in (p.extract_text() or "")]
    assert replay_pages and len(replay_pages[-1].images) >= 8  # two rows of four frames
    meta = json.loads((site / "meta.json").read_text())
    assert {"index.html", "report.css", "report.js", "assets/replay.js", "replays/thesis_double_pendulum-ea.json",
            "replays/thesis_double_pendulum-ea-1.png"} <= set(meta["files"])


def test_report_without_the_viewer_shows_filmstrips_and_says_why(tmp_path, capsys, monkeypatch):
    from bench.report import replay

    monkeypatch.setattr(replay, "BUNDLE", tmp_path / "no-bundle" / "replay.bundle.js")
    exp = _gait_results(tmp_path, "fs")
    _report_cli(tmp_path, exp, capsys)
    site = tmp_path / "reports" / "fs-smoke"  # the web page and the reference files
    pdf = tmp_path / "reports" / "fs-smoke.pdf"
    strips = tmp_path / "reports" / "fs-smoke-filmstrips"
    assert not list(site.rglob("*.gif"))  # the GIFs stay beside, the page shows the PNG strips
    assert (strips / "thesis_double_pendulum-ea.png").stat().st_size > 1000
    assert (strips / "thesis_double_pendulum-ea.gif").stat().st_size > 1000
    assert (strips / "thesis_double_pendulum-sb3_ppo.png").stat().st_size > 1000  # SB3 policies render too
    assert (site / "replays" / "thesis_double_pendulum-ea.png").is_file()
    sec = _section(_html(site), "replays")
    assert 'src="replays/thesis_double_pendulum-sb3_ppo.png"' in sec and "data-src" not in sec
    assert "filmstrips shown instead" in sec and "make web-assets" in sec  # the reason, on the page
    assert not (site / "assets" / "replay.js").exists() and "assets/replay.js" not in _html(site)
    assert (site / "report.pdf").read_bytes() == pdf.read_bytes()
    text = "\n".join(_text(pdf))
    assert "thesis/double_pendulum - ea" in text and "thesis/double_pendulum - sb3_ppo" in text
    assert "skipped" not in text


COMPARISON = """
name: cmp
description: A new method against the EA on the double pendulum.
tasks: [thesis/double_pendulum]
methods:
  - {method: ea, label: ea}
  - {method: sb3_ppo, label: newcomer}
seeds: 3
profiles:
  smoke:
    budget: {env_steps: 40_000, eval_every: 10_000, eval_episodes: 2}
"""


def test_a_new_method_gets_a_method_comparison_report(tmp_path, capsys):
    exp = tmp_path / "cmp.yaml"
    exp.write_text(COMPARISON)
    write_spec_runs(tmp_path / "results", exp, "smoke", {("thesis/double_pendulum", "ea"): 7000.0,
                                                        ("thesis/double_pendulum", "newcomer"): 5000.0})
    rc = cli_main(["report", str(exp), "--profile", "smoke", "--results", str(tmp_path / "results"),
                   "--reports", str(tmp_path / "reports"), "--reps", "50", "--no-filmstrips"])
    assert rc == 0
    err = capsys.readouterr().err
    assert "Warning" not in err and "WARNING" not in err
    html = _html(tmp_path / "reports" / "cmp-smoke")
    assert "Method comparison: cmp" in html and "A new method against the EA on the double pendulum." in html
    assert "Kammerland" not in _section(html, "summary") and "Reproducing" not in html
    assert '<section id="claims"' not in html and '<section id="thesis"' not in html
    curves = _section(html, "curves")
    assert "figures/curves-thesis-double_pendulum.svg" in curves or "figures/" in curves
    board = _section(html, "leaderboard")
    assert "newcomer" in board and "ea" in board
    text = "\n".join(_text(tmp_path / "reports" / "cmp-smoke.pdf"))
    assert "Method comparison: cmp" in text and "Reproducing" not in text and "Thesis claims" not in text


def test_leaderboard_cli_formats_budget_blocks_and_n(tmp_path):
    exp = _spec(tmp_path)
    write_spec_runs(tmp_path / "results", exp, "smoke", FINALS)
    for fmt in ("md", "csv", "html"):
        rc = cli_main(["leaderboard", str(exp), "--profile", "smoke", "--results", str(tmp_path / "results"),
                       "--reports", str(tmp_path / "reports"), "--format", fmt, "--reps", "100",
                       "--out", str(tmp_path / f"lb.{fmt}")])
        assert rc == 0
        assert (tmp_path / "reports" / f"exp-smoke-leaderboard.{fmt}").read_text() == (tmp_path / f"lb.{fmt}").read_text()
    md = (tmp_path / "lb.md").read_text()
    full, scaled = md.split("### scaled-down budget")
    assert full.startswith("### common budget (double_pendulum 40,000, walker2d 40,000 env steps per run)")
    rows = [r for r in full.splitlines() if r.startswith("| ")][1:]
    assert rows[0].startswith("| 1 | ppo |") and rows[1].startswith("| 2 | ea |")
    # sb3_ppo scores higher but at a quarter of the budget: its own block, ranked 1 there, never above ppo
    assert scaled.startswith(", 0.25x the common rows (double_pendulum 10,000, walker2d 10,000")
    assert "| 1 | sb3_ppo |" in scaled
    assert "40,000 / 40,000" in full and "10,000 / 10,000" in scaled  # steps used / budget on every row
    assert " n=3 (mean) !" in full  # 3 seeds: the IQM is a mean, flagged under 5
    import pandas as pd
    csv = pd.read_csv(tmp_path / "lb.csv")
    assert list(csv.label) == ["ppo", "ea", "sb3_ppo"] and list(csv["rank"]) == [1, 2, 1]
    assert (csv["thesis/walker2d budget"] == [40_000, 40_000, 10_000]).all()
    assert (csv["thesis/walker2d n"] == 3).all() and (csv.aggregate_n == 6).all()


def test_a_stale_run_from_another_spec_changes_no_leaderboard_number(tmp_path):
    exp = _spec(tmp_path)
    root, specs = write_spec_runs(tmp_path / "results", exp, "smoke", FINALS)
    t1 = aggregate.load_for_spec(tmp_path / "results", str(exp), "smoke")
    # a leftover of an older spec: same task, label and seed, another budget and run id, a huge score
    write_run(tmp_path / "results", SynthRun("thesis/walker2d", "ea", 0, 1e6, budget=20_000, eval_every=5_000,
                                             run_id="0123456789abcdef"), "exp", "smoke")
    t2 = aggregate.load_for_spec(tmp_path / "results", str(exp), "smoke")
    assert list(t2.stale.run_id) == ["0123456789abcdef"] and len(t2.runs) == len(t1.runs) == 18
    l1, l2 = (leaderboard.leaderboard_table(t, reps=100)[0] for t in (t1, t2))
    pd_testing.assert_frame_equal(l1, l2)
    comp = aggregate.completeness(t2, t2.expected)
    assert (comp.done == comp.expected).all()
    lines = report.completeness_lines(t2, "exp", "smoke")
    assert any("Not in the current spec (1 folder(s)" in x for x in lines)
    from bench.cli.status_cli import status
    assert status(str(exp), "smoke", str(tmp_path / "results"))["not_in_current_spec"] == ["0123456789abcdef"]


def test_over_budget_runs_are_not_scored(tmp_path):
    exp = _spec(tmp_path)
    write_spec_runs(tmp_path / "results", exp, "smoke", {("thesis/walker2d", "ea"): 3000.0}, over_budget=5_000)
    write_spec_runs(tmp_path / "results", exp, "smoke", {("thesis/walker2d", "ppo"): 3000.0})
    t = aggregate.load_for_spec(tmp_path / "results", str(exp), "smoke")
    assert set(t.runs.label) == {"ppo"} and len(t.excluded) == 3
    assert all(r.startswith("over budget: final evaluation at 45,000 env steps, budget 40,000") for r in t.excluded.reason)
    notes = leaderboard.excluded_notes(t)
    assert "3 run(s) of the spec not scored" in notes[0] and "over budget" in notes[0]
    from bench.cli.status_cli import status
    st = {(r["label"], r["task"], r["seed"]): r for r in status(str(exp), "smoke", str(tmp_path / "results"))["runs"]}
    assert st[("ea", "thesis/walker2d", 0)]["state"] == "done" and st[("ea", "thesis/walker2d", 0)]["scored"] is False
    assert st[("ea", "thesis/walker2d", 0)]["not_scored_reason"].startswith("over budget")
    assert st[("ppo", "thesis/walker2d", 0)]["scored"] is True


@pytest.mark.parametrize("argv,culprit", [
    (["leaderboard", "{bad}", "--profile", "smoke"], "not valid YAML"),
    (["report", "{bad}", "--profile", "smoke"], "not valid YAML"),
    (["claims", "{bad}", "--profile", "smoke"], "not valid YAML"),
    (["leaderboard", "{exp}", "--profile", "smok"], "profile='smok' is not defined; defined profiles: ['smoke']"),
    (["report", "{exp}", "--profile", "smok"], "profile='smok' is not defined; defined profiles: ['smoke']"),
    (["status", "{exp}", "--profile", "smok"], "profile='smok' is not defined"),
    (["run", "{exp}", "--profile", "smok"], "profile='smok' is not defined"),
    (["leaderboard", "{exp}", "--profile", "smoke", "--reps", "0"], "--reps=0 is not allowed; it must be an integer >= 1"),
    (["report", "{exp}", "--profile", "smoke", "--reps", "0"], "--reps=0 is not allowed"),
    (["claims", "{exp}", "--profile", "smoke", "--reps", "-3"], "--reps=-3 is not allowed"),
    (["perf", "ea", "--task", "nope"], "--task='nope': unknown task 'nope'; available tasks: ['thesis/double_pendulum'"),
    (["perf", "ea", "--task", "gym/Hopper-v5"], "the EA needs a thesis body; allowed values: ['thesis/double_pendulum'"),
    (["leaderboard", "no_such_experiment", "--profile", "smoke"], "no_such_experiment"),
])
def test_bad_inputs_exit_2_naming_the_culprit_and_write_nothing(tmp_path, capsys, argv, culprit):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    exp = _spec(tmp_path)
    argv = [a.format(bad=bad, exp=exp) for a in argv]
    out = tmp_path / "reports"
    extra = ["--results", str(tmp_path / "results")] if argv[0] != "perf" else []
    extra += ["--reports", str(out)] if argv[0] in ("leaderboard", "report") else []
    rc = cli_main(argv + extra)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert culprit in err and "Traceback" not in err
    assert not out.exists() and not (tmp_path / "results").exists()


def test_report_exits_non_zero_when_a_figure_or_claim_fails(tmp_path, monkeypatch, capsys):
    from bench.analysis import claims
    from bench.report import content, figures
    exp = _spec(tmp_path)
    write_spec_runs(tmp_path / "results", exp, "smoke", FINALS)

    def broken(*a, **k):
        raise RuntimeError("synthetic figure bug")

    def broken_claim(*a, **k):
        raise RuntimeError("synthetic claim bug")
    monkeypatch.setitem(claims.KINDS, "broken", broken_claim)
    bad_spec = claims.ClaimSpec("a broken claim", "x", "quote", "broken", "thesis/double_pendulum", (claims.EA,))
    jobs = content.figure_jobs
    monkeypatch.setattr(content, "figure_jobs", lambda *a, **k: [content.FigureJob(
        "fig5_7", "thesis", "Figure 5.7 - quadruped, EA and PPO", "caption", broken)] + jobs(*a, **k)[:1])
    if hasattr(figures, "FIGURES"):
        monkeypatch.setitem(figures.FIGURES, "fig5_7", (broken, "Figure 5.7 - quadruped, EA and PPO"))
    monkeypatch.setattr(claims, "CLAIMS", [bad_spec] + claims.CLAIMS[1:])
    rc = cli_main(["report", str(exp), "--profile", "smoke", "--results", str(tmp_path / "results"),
                   "--reports", str(tmp_path / "reports"), "--reps", "50", "--no-filmstrips"])
    err = capsys.readouterr().err
    assert rc == 1 and "synthetic figure bug" in err and "synthetic claim bug" in err
    html = _html(tmp_path / "reports" / "exp-smoke")
    assert "ERROR drawing Figure 5.7" in html and '<span class="badge err">error</span>' in html
    text = "\n".join(_text(tmp_path / "reports" / "exp-smoke.pdf"))
    assert "ERROR drawing Figure 5.7" in text and "synthetic claim bug" in text
    assert not (tmp_path / "reports" / "exp-smoke" / "figures" / "fig5_7.svg").exists()


def test_leaderboard_numbers_do_not_move_when_a_method_is_added(tmp_path):
    base = [SynthRun("thesis/walker2d", "ea", s, 3000.0 + 100 * s) for s in range(3)]
    t1 = aggregate.load_tables(write_runs(tmp_path / "a", base))
    t2 = aggregate.load_tables(write_runs(tmp_path / "b", base + [SynthRun("thesis/walker2d", "ppo", s, 7000.0)
                                                                   for s in range(3)]))
    r1 = leaderboard.leaderboard_table(t1, reps=100)[0].set_index("label").loc["ea"]
    r2 = leaderboard.leaderboard_table(t2, reps=100)[0].set_index("label").loc["ea"]
    assert r1.aggregate_iqm == r2.aggregate_iqm and r1.aggregate_ci_low == r2.aggregate_ci_low
    assert r1["rank"] == 1 and r2["rank"] == 2


def test_budget_blocks_are_named_against_the_common_budget(tmp_path):
    # ea and ppo at the common budget, a hybrid given 12.5x for PPO-length candidates, sb3 at 0.25x
    w = "thesis/walker2d"
    runs = [SynthRun(w, m, s, f, budget=b, eval_every=b // 4) for s in range(2)
            for m, f, b in (("ea", 3000.0, 100_000), ("ppo", 5000.0, 100_000), ("hybrid", 9000.0, 1_250_000),
                            ("sb3_ppo", 6000.0, 25_000))]
    df, _ = leaderboard.leaderboard_table(aggregate.load_tables(write_runs(tmp_path, runs)), reps=50)
    assert list(df.label) == ["ppo", "ea", "hybrid", "sb3_ppo"] and list(df["rank"]) == [1, 2, 1, 1]
    assert df.block[0].startswith("common budget (walker2d 100,000")
    assert df.block[2].startswith("larger budget, 12.5x the common rows")
    assert df.block[3].startswith("scaled-down budget, 0.25x the common rows")
