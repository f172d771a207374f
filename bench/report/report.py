"""``locobench report EXP --profile P``: one report, two renderings.

The content (bench/report/content.py) is computed once: summary, thesis claims (table, forest
plot, evidence), leaderboard per task, learning curves, thesis figures, niche study, gait
replays, provenance and completeness. It is written as a static web page
(``<site>/index.html`` with its CSS, JS and figures in the same folder; opens from disk) and
typeset from the same template into the PDF by WeasyPrint (bench/report/render.py). An
experiment that runs no thesis claim's sides is a method comparison: its own title and
description, no claims and no thesis figures. Over an incomplete or empty matrix each section
says what is missing; an internal error in a claim or a figure is shown in place and returned
in ``errors`` (``locobench report`` then exits 1).
"""
from __future__ import annotations

import sys
import textwrap
from pathlib import Path

import pandas as pd

from bench.analysis import claims, leaderboard, stats
from bench.analysis.aggregate import Tables, completeness, expected_matrix
from bench.report import content, render

SECTIONS = ("Summary", "Thesis claims", "Leaderboard", "Learning curves", "Thesis figures", "Niche study",
            "Gait replays", "Provenance and completeness")


def _table_lines(df: pd.DataFrame, width: int = 170) -> list[str]:
    if df.empty:
        return ["(empty)"]
    with pd.option_context("display.width", width, "display.max_columns", None, "display.max_colwidth", 60):
        return df.to_string(index=False).splitlines()


def _wrap(s: str, width: int = 160, indent: str = "    ") -> list[str]:
    return textwrap.wrap(s, width, subsequent_indent=indent) or [""]


def lock_lines(provenance: list[dict]) -> list[str]:
    """The environment against requirements.lock: every package that differed in any run, flagged."""
    seen = [p["lock_drift"] for p in provenance if "lock_drift" in p]
    if not seen:
        return ["environment vs requirements.lock: not recorded by these runs"]
    rows = {(d["package"], d["locked"], d["installed"]) for drift in seen for d in drift}
    if not rows:
        return [f"environment vs requirements.lock: identical in all {len(seen)} runs that recorded it"]
    return ["environment vs requirements.lock: DIFFERS (results may not match the reference):"] + [
        f"  ! {pkg}: locked {locked}, installed {inst or 'missing'}" for pkg, locked, inst in sorted(rows, key=str)]


def _flat_provenance(p: dict) -> dict:
    """provenance.json (bench/run/provenance.py: nested git/host/packages) -> flat fields for the report."""
    git, host = p.get("git") or {}, p.get("host") or {}
    versions = dict(p.get("packages") or p.get("versions") or {})
    if p.get("python"):
        versions["python"] = p["python"]
    return {**p, "git_commit": git.get("commit", p.get("git_commit")), "git_dirty": git.get("dirty", p.get("git_dirty")),
            "host": host.get("hostname", host) if isinstance(host, dict) else host,
            "cpu": (host.get("cpu") if isinstance(host, dict) else None) or p.get("cpu"),
            "cpu_count": host.get("cpu_count") if isinstance(host, dict) else None, "versions": versions}


def completeness_lines(tables: Tables, experiment: str, profile: str) -> list[str]:
    if tables.expected is not None:
        expected, note = tables.expected, f"expected matrix: the current expansion of {experiment!r} at {profile!r}"
    else:
        expected, note = expected_matrix(experiment, profile, source=tables.source)
    comp = completeness(tables, expected)
    lines = [note, ""]
    if comp.empty:
        lines.append("Nothing on disk and no expected matrix: the whole matrix is missing.")
    else:
        missing = comp[comp.missing_seeds.map(len) > 0]
        lines.append(f"{int(comp.done.sum())} of {int(comp.expected.sum())} expected runs are done; "
                     f"{len(missing)} (task, method) cells are incomplete.")
        lines += [""] + _table_lines(comp.assign(missing_seeds=comp.missing_seeds.map(
            lambda s: ",".join(map(str, s)) or "-")))
    lines += hybrid_without_ppo_lines(tables)
    if not tables.excluded.empty:
        lines += ["", "Excluded runs (failed, unfinished, corrupt or over budget; not scored anywhere):"]
        for e in tables.excluded.itertuples():
            lines += _wrap(f"  {e.run_id}  {e.task} {e.label} seed {e.seed}: {e.reason}")
    if not tables.stale.empty:
        lines += ["", (f"Not in the current spec ({len(tables.stale)} folder(s): another config, budget or version; "
                      "never pooled):")]
        for e in tables.stale.itertuples():
            lines += _wrap(f"  {e.run_id}  {e.task} {e.label} seed {e.seed}")
    return lines


def hybrid_without_ppo_lines(tables: Tables) -> list[str]:
    """Hybrid runs with no PPO candidate: the EA phase spent the whole budget (the EA stops only
    between generations), so their return is the EA's, not the hybrid's."""
    runs = tables.runs  # the tables always carry the run-key columns, empty or not
    bare = runs[(runs.method == "hybrid") & ~runs.run_id.isin(tables.candidates.run_id)]
    if bare.empty:
        return []
    lines = ["", (f"{len(bare)} hybrid run(s) never reached the PPO phase: one EA generation spent the whole "
                 "budget, so these rows show the EA phase's best individual:")]
    for r in bare.sort_values(["task", "label", "seed"]).itertuples():
        lines.append(f"  {r.run_id}  {r.task} {r.label} seed {r.seed}: {int(r.env_steps)} env steps of "
                     f"{int(r.budget_env_steps)} budgeted")
    return lines




class Progress:
    """``report [k/n] <section>`` on stderr (tqdm), one step per section, per figure and per gait replay
    (its recording, then its PDF frames)."""

    def __init__(self, total: int, enabled: bool) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=total, file=sys.stderr, disable=not enabled, leave=False, mininterval=0,
                        bar_format="report [{n}/{total}] {desc}")  # every step shown: a few dozen in all

    def add(self, n: int) -> None:
        self.bar.total += n
        self.bar.refresh()

    def __call__(self, what: str) -> None:
        self.bar.set_description_str(what, refresh=False)
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


def build_context(tables: Tables, experiment: str, profile: str, site_dir: Path, reps: int,
                  errors: list[str], claims_df: pd.DataFrame | None, board: tuple[pd.DataFrame, list[str]] | None,
                  replays: dict, step: Progress | None = None) -> dict:
    """The report's content for the templates; figures (SVG + PNG) are written into ``site_dir`` on
    the way; ``replays``: the gait section already written there (:func:`content.gait_section`);
    ``step`` is told each section and figure."""
    from bench.run.provenance import now_iso

    thesis = content.is_thesis_study(tables)
    jobs = content.figure_jobs(tables, thesis, reps)
    step = step or Progress(0, False)
    step.add(len(jobs))

    fig_dir = site_dir / "figures"
    step("claims")
    claims_ctx, forest = None, None
    if thesis:
        claims_df = claims.check_claims(tables, reps=reps) if claims_df is None else claims_df
        errors += [f"claim {r.claim}: {r.reason}" for r in claims_df.itertuples() if r.verdict == claims.ERROR]
        claims_ctx = content.claims_section(claims_df)
        forest = content.draw_figures([content.FigureJob(
            "claims_forest", "claims", "Claims at a glance: effect sizes with 95% CIs",
            f"Each claim's statistic (C1-C{len(claims_df)}, as in the table) with its 95% bootstrap CI; most are "
            "P(X > Y), where 0.5 (dashed) is no difference; grey ticks mark a claim's own threshold (e.g. 0.95 of "
            "the maximum for 'reaches', 0 for 'alike').", lambda: content.draw_forest(claims_df))], fig_dir, errors)[0]
    else:
        claims_df = None
    step("leaderboard")
    board = leaderboard.leaderboard_table(tables, reps=reps) if board is None else board
    board_ctx = content.leaderboard_section(tables, reps, board)
    figs = content.draw_figures(jobs, fig_dir, errors, step=lambda name: step(f"figure {name}"))
    step("provenance")
    prov = content.provenance_section(tables, experiment, profile)
    comp = content.completeness_section(tables, experiment, profile)

    figure_sections = [(sec, name, [f for f in figs if f.section == sec]) for sec, name in
                       content.FIGURE_SECTIONS.items()]
    figure_sections = [s for s in figure_sections if s[2]]
    sections = [("summary", "Summary")] + ([("claims", "Thesis claims")] if thesis else []) + [
        ("leaderboard", "Leaderboard")] + [(s, n) for s, n, _ in figure_sections] + [
        ("replays", "Gait replays"), ("provenance", "Provenance and completeness")]
    if thesis:
        title, subtitle = "Reproducing Kammerland & Hjohlman (2018)", content.THESIS_TITLE.split(", ", 1)[1]
    else:
        runs = tables.expected if tables.expected is not None and not tables.expected.empty else tables.runs
        labels = ", ".join(sorted(set(runs.label))) or "no methods"
        tasks = ", ".join(content.short_task(t) for t in sorted(set(runs.task))) or "no tasks"
        title, subtitle = f"Method comparison: {experiment}", f"{labels} on {tasks}"
    return {"title": title, "subtitle": subtitle, "description":
            content.experiment_description(experiment, tables.source),
            "experiment": experiment, "profile": profile, "date": now_iso(), "thesis": thesis,
            "sections": sections, "summary": content.summary_section(tables, claims_df, board[0]),
            "claims": claims_ctx, "forest": forest, "board": board_ctx, "figure_sections": figure_sections,
            "replays": replays, "provenance": prov, "completeness": comp, "errors": list(errors)}


def write_report(tables: Tables, out: str | Path, experiment: str, profile: str, reps: int = stats.DEFAULT_REPS,
                 filmstrips: bool = True, strip_dir: str | Path | None = None,
                 errors: list[str] | None = None, claims_df: pd.DataFrame | None = None,
                 board: tuple[pd.DataFrame, list[str]] | None = None, site_dir: str | Path | None = None,
                 progress: bool = False) -> Path:
    """Write the web page into ``site_dir`` (default: ``out`` without its suffix) and the PDF to
    ``out``; returns the PDF's path. Internal errors of claims and figures (each shown in place) are
    appended to ``errors``. ``claims_df``/``board``: claims and leaderboard already computed (the
    reference folder shares them); ``progress``: a per-section progress line on stderr. ``filmstrips``:
    render the gait replays (the 3D viewer when ``make web-assets`` built it, else the PNG filmstrips
    into ``strip_dir``); False leaves the section with a note."""
    errors = [] if errors is None else errors
    out = Path(out)
    site = Path(site_dir) if site_dir is not None else out.with_suffix("")
    for old in [*(site / "figures").glob("*.svg"), *(site / "figures").glob("*.png"),
                *(site / "replays").glob("*.png"), *(site / "replays").glob("*.json"), *(site / "replays").glob("*.js"),
                *(site / "assets").glob("replay.js")]:
        old.unlink()  # a figure or replay that fails now must not leave last time's
    step = Progress(6, progress)  # gait replays, claims, leaderboard, provenance, web page, PDF (+ figures, replays)
    try:
        step("gait replays")
        if filmstrips:
            site.mkdir(parents=True, exist_ok=True)
            replays = content.gait_section(tables, site, Path(strip_dir) if strip_dir is not None else
                                           out.with_name(out.stem + "-filmstrips"), step)
        else:
            replays = content.replays_section([], site)
            replays["notes"].append("Gait replays not rendered (--no-replays).")
        ctx = build_context(tables, experiment, profile, site, reps, errors, claims_df, board, replays, step)
        step("web page")
        render.write_site(ctx, site)
        step("PDF")
        render.write_pdf(ctx, site, out)
    finally:
        step.close()
    return out
