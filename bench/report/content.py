"""The report's content, computed once and rendered twice (web page and PDF, bench/report/render.py).

Each ``*_section`` function turns the tidy tables (and the claims and leaderboard already
computed) into plain data for the templates: strings formatted for people
(:mod:`bench.report.humanize`), tables as :class:`Table` (every cell with a sort key for the
web page), figures as :class:`FigureOut` (SVG for the page, 200 dpi PNG for the PDF).
"""
from __future__ import annotations

import dataclasses
import inspect
import math
import re
import shutil
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from markupsafe import Markup
from matplotlib.figure import Figure

from bench.analysis import claims, leaderboard, stats
from bench.analysis.aggregate import Tables, completeness, expected_matrix
from bench.report import humanize as H

#: PNG resolution of every figure (the PDF embeds the PNG, the web page the SVG).
PNG_DPI = 200
#: Figure sections, in the report's order, with their headings.
FIGURE_SECTIONS = {"curves": "Learning curves", "thesis": "Thesis figures", "niches": "Niche study",
                   "aggregates": "Aggregate statistics"}
#: verdict -> CSS class of its badge
BADGES = {claims.REPRODUCED: "ok", claims.NOT_REPRODUCED: "bad", claims.INCONCLUSIVE: "open", claims.ERROR: "err"}
THESIS_TITLE = ("Reproducing Kammerland & Hjohlman (2018), Neural Network Driven Locomotion of General Bodies "
                "Using Reinforcement Learning and Evolutionary Algorithms")

matplotlib.rcParams["svg.hashsalt"] = "locobench"  # the same SVG ids on every rebuild


@dataclasses.dataclass
class Cell:
    text: str
    key: Any = None  # what the web page sorts on (a number, or the text)
    cls: str = ""


@dataclasses.dataclass
class Table:
    columns: list[str]
    rows: list[list[Cell]]
    title: str = ""
    #: relative column widths for the PDF (fixed layout: long cells wrap, never run off the page)
    widths: list[float] | None = None
    cls: str = ""


@dataclasses.dataclass
class FigureOut:
    name: str
    section: str
    title: str
    caption: str
    svg: str | None = None  # path relative to the web page's folder
    png: str | None = None
    error: str | None = None
    notes: list[str] = dataclasses.field(default_factory=list)
    #: the figure's drawn width: the PDF prints it at that size (its fonts at their point sizes)
    width_mm: float = 160.0


@dataclasses.dataclass
class FigureJob:
    """A figure to draw: the figures engineer's FigureSpec, or an entry of the older figures.FIGURES."""

    name: str
    section: str
    title: str
    caption: str
    draw: Callable[[], Figure]


def cell(v: Any, text: str | None = None, cls: str = "") -> Cell:
    """A cell of ``v`` (NaN or None: "-"), sorted on ``v``."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return Cell("-", None, cls)
    if isinstance(v, float) and v == int(v):
        v = int(v)
    return Cell(str(v) if text is None else text, v, cls)


# -- which report -------------------------------------------------------------------------------
def methods_by_task(tables: Tables) -> dict[str, set[str]]:
    """task -> methods the experiment runs on it (its expansion when known, else what is on disk)."""
    df = tables.expected if tables.expected is not None and not tables.expected.empty else tables.runs
    out: dict[str, set[str]] = {}
    for t, m in df[["task", "method"]].drop_duplicates().itertuples(index=False):
        out.setdefault(t, set()).add(m)
    return out


def is_thesis_study(tables: Tables) -> bool:
    """True for the thesis experiment, or any experiment that runs every side of some thesis claim
    on its task; anything else is a method comparison (no claims, no thesis figures)."""
    if tables.experiment == "thesis":
        return True
    have = methods_by_task(tables)
    return any(all(s.method in have.get(spec.task, ()) for s in spec.sides) for spec in claims.CLAIMS)


def experiment_description(experiment: str, source: str | None = None) -> str:
    """The ``description`` of the experiment file (``source``, default ``experiment``: a name or a
    path; :attr:`Tables.source`), "" when it cannot be read."""
    from bench.run.spec import load_experiment

    try:
        return load_experiment(source or experiment).description.strip()
    except (ValueError, OSError):  # ExperimentError, or unreadable: said elsewhere (completeness)
        return ""


# -- summary ------------------------------------------------------------------------------------
def summary_section(tables: Tables, claims_df: pd.DataFrame | None, board: pd.DataFrame) -> dict[str, Any]:
    """What was run (tasks x methods x seeds, env steps, wall time) and what it decides."""
    r = tables.runs
    exp = tables.expected
    tasks = sorted(set(r.task) | (set(exp.task) if exp is not None else set()))
    labels = sorted(set(r.label) | (set(exp.label) if exp is not None else set()))
    seeds = r.groupby(["task", "label"]).seed.nunique() if not r.empty else pd.Series(dtype=int)
    seed_text = "-" if seeds.empty else (str(seeds.min()) if seeds.min() == seeds.max()
                                          else f"{seeds.min()}-{seeds.max()}")
    used = pd.to_numeric(r.get("steps_used", pd.Series(dtype=float)), errors="coerce")
    wall = pd.to_numeric(r.get("wall_s", pd.Series(dtype=float)), errors="coerce")
    facts = [
        ("tasks", ", ".join(t.split("/", 1)[-1] if t.startswith("thesis/") else t for t in tasks) or "-"),
        ("methods", ", ".join(labels) or "-"),
        ("seeds per (task, method)", seed_text),
        ("runs scored", f"{len(r)}" + (f" of {len(exp)} expected" if exp is not None else "")
         + (f"; {len(tables.excluded)} not scored" if len(tables.excluded) else "")
         + (f"; {len(tables.stale)} not in the current spec" if len(tables.stale) else "")),
        ("env steps trained", f"{H.steps(np.nansum(used))} in all" + (
            "" if not used.notna().any() else f", {H.steps(np.nanmin(used))} per run" if np.nanmin(used) == np.nanmax(used)
            else f", {H.steps(np.nanmin(used))}-{H.steps(np.nanmax(used))} per run")),
        ("wall time", f"{H.seconds(np.nansum(wall))} over all runs" if wall.notna().any() else "-"),
    ]
    counts: list[tuple[str, int, str]] = []
    if claims_df is not None:
        vc = claims_df.verdict.value_counts()
        counts = [(v, int(vc.get(v, 0)), BADGES[v]) for v in claims.VERDICTS if vc.get(v, 0) or v != claims.ERROR]
    return {"facts": facts, "verdicts": counts, "decides": decisions(board), "runs_scored": len(r)}


def _task_cols(df: pd.DataFrame) -> list[str]:
    return [c[:-4] for c in df.columns if c.endswith(" IQM")]


def decisions(board: pd.DataFrame) -> list[str]:
    """Per task, the best row of the common budget block by IQM, and whether its CI clears the next."""
    if board.empty:
        return []
    out = []
    for t in _task_cols(board):
        g = board[(board[f"{t} n"].fillna(0) > 0)]
        if g.empty:
            continue
        g = g[g.block == g.block.iloc[0]].sort_values(f"{t} IQM", ascending=False)
        best = g.iloc[0]
        line = f"{short_task(t)}: {best.label} highest, IQM {H.num(best[f'{t} IQM'])}"
        if len(g) > 1:
            nxt = g.iloc[1]
            apart = np.isfinite(best[f"{t} lo"]) and np.isfinite(nxt[f"{t} hi"]) and best[f"{t} lo"] > nxt[f"{t} hi"]
            line += (f"; {'CIs apart from' if apart else 'CIs overlap with'} {nxt.label} "
                     f"({H.num(nxt[f'{t} IQM'])})")
        out.append(line)
    return out


def short_task(t: str) -> str:
    return t.split("/", 1)[1] if t.startswith("thesis/") else t


# -- claims -------------------------------------------------------------------------------------
def claims_section(df: pd.DataFrame) -> dict[str, Any]:
    """The claims table (one row per claim) and each claim's full evidence."""
    rows, evidence = [], []
    for i, r in enumerate(df.itertuples(), start=1):
        needed = getattr(r, "budget_needed", float("nan"))
        trained = H.steps(r.budget_env_steps) + (
            f" ({H.percent(r.budget_fraction)} of the thesis's)" if np.isfinite(r.budget_fraction) else "")
        test = r.test or ("threshold on the CI" if np.isfinite(r.value) else "-")
        reason = H.text(r.reason)
        rows.append({
            "n": f"C{i}", "verdict": r.verdict, "badge": BADGES.get(r.verdict, "open"), "claim": r.claim,
            "source": r.source, "quote": r.quote, "statistic": r.statistic,
            "value": H.ci(r.value, r.ci_low, r.ci_high), "test": test, "p": H.pvalue(r.p_value),
            "seeds": r.seeds or "-", "trained": trained, "needed": H.steps(needed) if np.isfinite(needed) else "any",
            "missing": "-" if r.verdict in (claims.REPRODUCED, claims.NOT_REPRODUCED) else H.shorten(reason, 180),
            "reason": reason, "rule": H.text(r.rule)})
        evidence.append(rows[-1])
    rules = (f"A decided verdict needs >= {claims.MIN_SEEDS} seeds per side, the budget its wording requires "
             f"(read from the env steps actually trained), a 95% bootstrap CI of P(X > Y) that excludes 0.5 and an "
             f"exact Mann-Whitney U test that agrees (p < {claims.ALPHA}); 'alike' needs TOST equivalence within "
             f"{claims.EQUIV_MARGIN} normalised with every side >= {claims.PERFORMANCE_FLOOR}; steps-to-reach uses "
             f"Gehan's test on censored intervals; best-of-K is compared with best-of-K. Otherwise the verdict is "
             f"'inconclusive', naming what is missing.")
    return {"rows": rows, "rules": rules}


def _reference(statistic: str) -> float:
    """The no-effect value of a claim's statistic: 0.5 for P(X > Y), 0 for max |P - 0.5|, the
    threshold of a "reached: CI >= t" rule."""
    m = re.search(r">=\s*([0-9.]+)\)", statistic)
    if m:
        return float(m.group(1))
    return 0.0 if "|P(" in statistic else 0.5


def draw_forest(df: pd.DataFrame) -> Figure:
    """The claims' statistics with their 95% CIs, one row per claim, against P(X > Y) = 0.5."""
    n = max(1, len(df))
    fig, ax = plt.subplots(figsize=(8.0, 0.42 * n + 1.4), layout="constrained")
    colors = {claims.REPRODUCED: "#1a7f37", claims.NOT_REPRODUCED: "#b42318", claims.INCONCLUSIVE: "#8a6d00",
              claims.ERROR: "#6b21a8"}
    ys = np.arange(len(df))[::-1]
    for y, r in zip(ys, df.itertuples()):
        c = colors.get(r.verdict, "0.4")
        ref = _reference(r.statistic)
        if ref != 0.5:
            ax.plot([ref, ref], [y - 0.35, y + 0.35], color="0.55", lw=1.2)
        if not np.isfinite(r.value):
            ax.text(0.5, y, "no statistic", ha="center", va="center", fontsize=8, color="0.45")
            continue
        if np.isfinite(r.ci_low) and np.isfinite(r.ci_high):
            ax.plot([r.ci_low, r.ci_high], [y, y], color=c, lw=2.2, solid_capstyle="butt")
        ax.plot([r.value], [y], "o", color=c, ms=6)
    ax.axvline(0.5, color="0.3", ls="--", lw=1)
    labels = [f"C{i}  {H.shorten(c, 48)}" for i, c in enumerate(df.claim, start=1)]
    ax.set_yticks(ys, labels, fontsize=8)
    ax.set_xlim(-0.03, 1.03)
    ax.set_ylim(-0.7, len(df) - 0.3)
    ax.set_xlabel("statistic (mostly P(X > Y)) with its 95% CI; dashed: 0.5, no difference; "
                  "grey ticks: a claim's own threshold", fontsize=8)
    ax.tick_params(axis="x", labelsize=8)
    handles = [plt.Line2D([], [], color=colors[v], marker="o", lw=2, label=v) for v in claims.VERDICTS
               if v in set(df.verdict)]
    if handles:
        ax.legend(handles=handles, fontsize=8, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=len(handles),
                  frameon=False)
    return fig


# -- leaderboard --------------------------------------------------------------------------------
def short_block(block: str) -> str:
    """A budget block's heading, shortened for a table column: "common", "0.25x", "12.5x", "wall_s stop"."""
    if block.startswith("common budget"):
        return "common"
    m = re.search(r"([0-9.]+)x the common rows", block)
    if m:
        return f"{m.group(1)}x common"
    return "wall_s stop (not ranked)" if block.startswith("stopped by") else block.split(" (", 1)[0]


def _rank(v) -> Cell:
    return Cell("-", 1e9) if pd.isna(v) else Cell(str(int(v)), int(v))


def _iqm_cell(v: float, lo: float, hi: float, metric: str, digits: int = 1) -> Cell:
    if not np.isfinite(v):
        return Cell("-", None)
    fmt = (lambda x: f"{x:,.{digits}f}")
    s = fmt(v) + (f" [{fmt(lo)}, {fmt(hi)}]" if np.isfinite(lo) and np.isfinite(hi) else "")
    return Cell(s + (" (mean)" if metric == "mean" else ""), float(v))


def _n_cell(n) -> Cell:
    n = int(n) if np.isfinite(n) else 0
    return Cell(f"{n}" + (" !" if n < leaderboard.FLAG_N else ""), n, "flag" if n < leaderboard.FLAG_N else "")


def _steps_cell(used: float, budget: float, short: float = 0) -> Cell:
    if not np.isfinite(budget):
        return Cell("-", None)
    s = f"{H.steps(used)} / {H.steps(budget)}" + (f" (wall_s stop: {int(short)})" if short else "")
    return Cell(s, float(used) if np.isfinite(used) else None)


def wide_task_tables(df: pd.DataFrame) -> list[Table]:
    """One table per task from :func:`bench.analysis.leaderboard.leaderboard_table` (rank is the
    aggregate rank within the row's budget block), plus the aggregate table."""
    out = []
    for t in _task_cols(df):
        g = df[df[f"{t} n"].fillna(0) > 0]
        rows = [[Cell(short_block(r["block"])), _rank(r["rank"]), Cell(r["label"]), Cell(r["method"]),
                 _iqm_cell(r[f"{t} IQM"], r[f"{t} lo"], r[f"{t} hi"], r[f"{t} metric"]), _n_cell(r[f"{t} n"]),
                 _steps_cell(r[f"{t} used"], r[f"{t} budget"], r.get(f"{t} short", 0) or 0)]
                for _, r in g.iterrows()]
        out.append(Table(["budget block", "rank", "label", "method", "final return IQM [95% CI]", "seeds",
                          "env steps used / budget"], rows, title=t, widths=[12, 6, 14, 10, 26, 7, 18]))
    rows = [[Cell(short_block(r["block"])), _rank(r["rank"]), Cell(r["label"]), Cell(r["method"]),
             cell(r.get("tasks", "")), cell(r.get("seeds", "")),
             _iqm_cell(r["aggregate_iqm"], r["aggregate_ci_low"], r["aggregate_ci_high"],
                       r.get("aggregate_metric", ""), digits=3),
             _n_cell(r.get("aggregate_n", 0))] for _, r in df.iterrows()]
    out.append(Table(["budget block", "rank", "label", "method", "tasks", "seeds",
                      "aggregate IQM (normalised, tasks weighted equally) [95% CI]", "n"], rows,
                     title="aggregate over tasks", widths=[12, 6, 14, 10, 7, 7, 30, 6]))
    return out


def frame_table(df: pd.DataFrame, title: str) -> Table:
    """Any DataFrame as a table: numbers formatted (env steps as "2.8M" where the column says steps
    or budget), sort keys the raw numbers."""
    rows = []
    for rec in df.to_dict(orient="records"):
        row = []
        for col, v in rec.items():
            name = str(col).lower()
            if isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool):
                v = float(v)
                if not np.isfinite(v):
                    row.append(Cell("-", None))
                elif "step" in name or "budget" in name:
                    row.append(Cell(H.steps(v), v))
                elif name == "rank" or (v == int(v) and abs(v) < 1e6 and name in ("n", "seeds", "tasks")):
                    row.append(Cell(f"{int(v)}", v))
                else:
                    row.append(Cell(H.num(v, 4), v))
            else:
                row.append(Cell("-" if v is None else H.text(str(v)), None if v is None else str(v)))
        rows.append(row)
    return Table([str(c) for c in df.columns], rows, title=title)


def matched_task_table(t: pd.DataFrame, task: str) -> Table:
    """A :func:`bench.analysis.leaderboard.per_task` table: rank at the matched budget, the final return
    at the row's own budget and the return at the matched budget, both labelled."""
    m = pd.to_numeric(t["matched_steps"], errors="coerce").dropna()
    at = f"@ matched {H.steps(m.iloc[0])} env steps: IQM [95% CI]" if len(m) else "@ matched budget: IQM [95% CI]"
    rows = [[_rank(r["rank"]), Cell(str(r["label"])), Cell(str(r["method"])),
             _iqm_cell(r["final_iqm"], r["final_lo"], r["final_hi"], r["final_metric"]), _n_cell(r["final_n"]),
             _steps_cell(r["used"], r["budget"], r.get("short", 0) or 0),
             _iqm_cell(r["matched_iqm"], r["matched_lo"], r["matched_hi"], r["matched_metric"]),
             _n_cell(r["matched_n"]) if pd.notna(r["matched_n"]) else Cell("-", None),
             Cell(str(r["vs_leader"]) if pd.notna(r["vs_leader"]) else ""),
             Cell(short_block(str(r["block"])) + ("" if pd.isna(r["block_rank"]) else f" (#{int(r['block_rank'])})"))]
            for _, r in t.iterrows()]
    return Table(["rank @ matched", "label", "method", "final @ own budget: IQM [95% CI]", "seeds",
                  "env steps used / budget", at, "seeds", "vs leader @ matched", "budget block (aggregate rank)"],
                 rows, title=task, widths=[7, 12, 9, 17, 5, 11, 17, 5, 13, 11])


#: per_task's columns this report reads (a table without them is shown as it is)
_MATCHED_COLUMNS = {"rank", "label", "method", "final_iqm", "final_lo", "final_hi", "final_n", "final_metric",
                    "budget", "used", "block", "block_rank", "matched_steps", "matched_iqm", "matched_lo",
                    "matched_hi", "matched_n", "matched_metric", "vs_leader"}


def leaderboard_section(tables: Tables, reps: int, board: tuple[pd.DataFrame, list[str]]) -> dict[str, Any]:
    """Per-task tables (rank at a matched budget where :mod:`bench.analysis.leaderboard` has it, else
    the leaderboard split by task), the aggregate table, and the notes under them."""
    df, notes = board
    per_task = getattr(leaderboard, "per_task", None)
    tabs: list[Table] = []
    legend = [leaderboard.LEGEND]
    if df.empty:
        pass
    elif per_task is not None:
        per = per_task(df)
        tabs = [matched_task_table(d, t) if _MATCHED_COLUMNS <= set(d.columns) else frame_table(d, t)
                for t, d in per.items()] + [wide_task_tables(df)[-1]]
        legend.append(getattr(leaderboard, "MATCHED_RULE", ""))
    else:
        tabs = wide_task_tables(df)
    head = (f"Final return per task (IQM over seeds, 95% bootstrap CI); aggregate: {stats.AGGREGATE_RULE} "
            f"(normalization {stats.DEFAULT_VERSION}: (score - random) / (reference - random)).")
    return {"tables": tabs, "head": head,
            "notes": [H.text(n) for n in legend + leaderboard.all_notes(tables, notes) if n]}


# -- figures ------------------------------------------------------------------------------------
#: the older figures.FIGURES: name -> section and a caption saying what is plotted
_LEGACY = {"niches": ("niches", "EA niche history: niche count and niche fitness over generations."),
           "aggregates": ("aggregates", ("rliable aggregates over tasks: IQM of normalised final return with 95% "
                                        "stratified bootstrap CIs, and performance profiles."))}
_THESIS_CAPTION = ("Mean over seeds with one standard deviation shaded, as the thesis drew it; the budget and "
                   "seed count are in each panel's title.")


def figure_jobs(tables: Tables, thesis: bool, reps: int) -> list[FigureJob]:
    """The report's figures: ``figures.report_figures(tables, thesis=...)`` where it exists, else
    :data:`bench.report.figures.FIGURES` (the thesis figures only in a thesis report)."""
    from bench.report import figures

    make = getattr(figures, "report_figures", None)
    if make is not None:
        kw: dict[str, Any] = {"thesis": thesis}
        if "reps" in inspect.signature(make).parameters:
            kw["reps"] = reps
        return [FigureJob(s.name, s.section, s.title, s.caption, s.draw) for s in make(tables, **kw)]
    jobs = []
    for name, (draw, title) in figures.FIGURES.items():
        section, caption = _LEGACY.get(name, ("thesis", _THESIS_CAPTION))
        if section == "thesis" and not thesis:
            continue
        if section == "niches" and tables.niches.empty and not thesis:
            continue
        call = (lambda d=draw: d(tables, reps=reps)) if name == "aggregates" else (lambda d=draw: d(tables))
        jobs.append(FigureJob(name, section, title, caption, call))
    return jobs


def save_figure(fig: Figure, fig_dir: Path, name: str) -> tuple[str, str, float]:
    """``fig`` as ``<name>.svg`` and a :data:`PNG_DPI` ``<name>.png`` under ``fig_dir``; returns their
    paths relative to the web page's folder and the figure's width in mm."""
    fig_dir.mkdir(parents=True, exist_ok=True)
    width_mm = float(fig.get_size_inches()[0]) * 25.4
    fig.savefig(fig_dir / f"{name}.svg", format="svg", metadata={"Date": None})
    fig.savefig(fig_dir / f"{name}.png", dpi=PNG_DPI)
    plt.close(fig)
    return f"{fig_dir.name}/{name}.svg", f"{fig_dir.name}/{name}.png", width_mm


def draw_figures(jobs: Iterable[FigureJob], fig_dir: Path, errors: list[str],
                 step: Callable[[str], None] = lambda name: None) -> list[FigureOut]:
    """Draw and save every figure; a figure that raises shows its error in place and goes to ``errors``.
    Library warnings raised while drawing are kept as notes under the figure, not printed."""
    out = []
    for job in jobs:
        step(job.name)
        f = FigureOut(job.name, job.section, job.title, job.caption)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                f.svg, f.png, f.width_mm = save_figure(job.draw(), fig_dir, job.name)
            except Exception as e:  # noqa: BLE001 -- shown in place; the report exits non-zero
                f.error = f"ERROR drawing {job.title}: {type(e).__name__}: {e}"
                errors.append(f"{job.title}: {type(e).__name__}: {e}")
                plt.close("all")
        f.notes = sorted({f"{w.category.__name__}: {w.message}" for w in caught})
        out.append(f)
    return out


# -- gait replays -------------------------------------------------------------------------------
REPLAYS_LEAD = ("One replay per (task, method): the median-return run's saved policy, replaying its first evaluation "
                "episode (the harness's deterministic protocol); a hybrid run's PPO candidates follow it, grouped "
                "by niche, each labelled with the return of its own episode.")
#: frames per replay in the PDF (one row)
STILLS = 4


def replays_section(strips: list[dict], site_dir: Path) -> dict[str, Any]:
    """The filmstrips (PNG) copied into the web page's folder, and the notes of those not rendered."""
    shown = []
    dest = site_dir / "replays"
    for s in strips:
        if not s.get("png"):
            continue
        dest.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(s["png"], dest / Path(s["png"]).name)
        shown.append({"title": H.text(s["title"]), "png": f"replays/{Path(s['png']).name}"})
    return {"strips": shown, "notes": [H.text(s["note"]) for s in strips if s.get("note")], "groups": [],
            "script": None, "lead": None}


def _filmstrips(tables: Tables, strip_dir: Path) -> list[dict]:
    try:
        from bench.report.filmstrip import render_best_policies

        return render_best_policies(tables, strip_dir)
    except Exception as e:  # noqa: BLE001 -- said on the page
        return [{"note": f"filmstrips not rendered: {type(e).__name__}: {e}"}]


def write_stills(spec: Any, site_dir: Path, n: int = STILLS) -> list[str]:
    """``n`` PNG frames of a recorded replay as ``replays/<name>-<k>.png``; their paths relative to the page."""
    from bench.report import replay

    paths = []
    for k, png in enumerate(replay.stills(spec, n=n), start=1):
        rel = f"replays/{spec.name}-{k}.png"
        (site_dir / rel).write_bytes(png)
        paths.append(rel)
    return paths


def replay_groups(specs: list[Any], stills: dict[str, list[str] | str]) -> list[dict[str, Any]]:
    """Replays per (task, label) as :func:`bench.report.replay.replays_for` orders them: the median run's
    replay, then its hybrid candidates under their niche. ``stills``: name -> still paths, or why none."""
    from bench.report import replay

    groups: dict[tuple[str, str], dict[str, Any]] = {}
    for s in specs:
        g = groups.setdefault((s.task, s.label), {"title": f"{s.task} - {s.label}", "runs": [], "niches": {}})
        got = stills.get(s.name, [])
        item = {"name": s.name, "title": s.title, "ok": s.ok, "note": s.note, "html": Markup(replay.html(s)),
                "stills": got if isinstance(got, list) else [], "stills_note": got if isinstance(got, str) else None}
        if s.candidate is None:
            g["runs"].append(item)
        else:
            g["niches"].setdefault(s.niche, []).append(item)
    return [{**g, "niches": sorted(g["niches"].items(), key=lambda kv: (kv[0] is None, kv[0] or 0))}
            for g in groups.values()]


def gait_section(tables: Tables, site_dir: Path, strip_dir: Path, step: Any = None) -> dict[str, Any]:
    """The gait replays: the 3D viewer's script copied into the page's folder, one recorded replay per
    (task, label) and hybrid candidate (``replays/<name>.json`` and ``.js``) shown interactively on the
    web page and as a row of :data:`STILLS` frames in the PDF. When the viewer's JavaScript is not built
    (``make web-assets``), the PNG filmstrips instead, with the reason as a note. ``step``: the report's
    progress (``step.add(n)``, ``step(what)``), told of each replay and its PDF frames."""
    from bench.report import replay

    try:
        replay.write_viewer(site_dir)
    except replay.ViewerAssetsMissing as e:
        sec = replays_section(_filmstrips(tables, strip_dir), site_dir)
        sec["notes"].insert(0, f"Interactive 3D replays not included, filmstrips shown instead: {e}")
        return sec

    def progress(i: int, n: int, title: str) -> None:
        if step is None:
            return
        if i == 0:
            step.add(2 * n)  # recording, then the PDF's frames
        step(f"replay {i + 1}/{n}: {title}")

    specs = replay.replays_for(tables, site_dir, progress=progress)
    stills: dict[str, list[str] | str] = {}
    for i, s in enumerate(specs):
        if step is not None:
            step(f"replay frames {i + 1}/{len(specs)}: {s.name}")
        if not s.ok:
            continue
        try:
            stills[s.name] = write_stills(s, site_dir)
        except Exception as e:  # noqa: BLE001 -- said under the replay in the PDF
            stills[s.name] = f"{s.title}: PDF frames not rendered ({type(e).__name__}: {e})"
    notes = [] if specs else ["No finished runs with a saved policy: nothing to replay."]
    return {"strips": [], "groups": replay_groups(specs, stills), "notes": notes, "lead": REPLAYS_LEAD,
            "script": Markup(replay.script_tag()) if any(s.ok for s in specs) else None}


# -- provenance and completeness ----------------------------------------------------------------
def provenance_section(tables: Tables, experiment: str, profile: str) -> dict[str, Any]:
    """Where the numbers came from: commits, hosts, versions, budgets, and the lock check."""
    from bench.report.report import _flat_provenance, lock_lines

    facts = [("experiment", experiment), ("profile", profile), ("results", str(tables.results_dir or "-"))]
    if not tables.provenance:
        return {"facts": facts, "empty": "No finished runs: no provenance to show.", "versions": None,
                "budgets": None, "lock": []}
    prov = pd.DataFrame([_flat_provenance(p) for p in tables.provenance])

    def uniq(col: str) -> str:
        vals = sorted({str(v) for v in prov[col].dropna()}) if col in prov else []
        return ", ".join(vals) if vals else "(not recorded)"

    wall = pd.to_numeric(prov["wall_s"], errors="coerce") if "wall_s" in prov else pd.Series(dtype=float)
    facts += [("git commit", uniq("git_commit")), ("dirty work tree", uniq("git_dirty")), ("host", uniq("host")),
              ("cpu", f"{uniq('cpu')} x {uniq('cpu_count')} cores"),
              ("total wall time over runs", H.seconds(np.nansum(wall)) if wall.notna().any() else "-"),
              ("first start", str(prov["start"].dropna().min()) if "start" in prov else "-"),
              ("last end", str(prov["end"].dropna().max()) if "end" in prov else "-")]
    versions: dict[str, set] = {}
    for v in prov.get("versions", pd.Series(dtype=object)).dropna():
        for k, x in (v or {}).items():
            versions.setdefault(k, set()).add(str(x))
    vt = Table(["package", "version"], [[Cell(k), Cell(", ".join(sorted(v)))] for k, v in sorted(versions.items())],
               title="versions", widths=[40, 60])
    r = tables.runs
    b = r.groupby(["task", "label"]).agg(budget=("budget_env_steps", "max"), seeds=("seed", "nunique"),
                                         wall=("wall_s", "mean")).reset_index()
    bt = Table(["task", "label", "budget (env steps per run)", "seeds", "mean wall time per run"],
               [[Cell(x.task), Cell(x.label), Cell(H.steps(x.budget), x.budget), Cell(str(x.seeds), x.seeds),
                 Cell(H.seconds(x.wall), x.wall)] for x in b.itertuples()], title="budgets",
               widths=[26, 20, 20, 10, 24])
    return {"facts": facts, "empty": None, "versions": vt, "budgets": bt, "lock": lock_lines(tables.provenance)}


def completeness_section(tables: Tables, experiment: str, profile: str) -> dict[str, Any]:
    """The expected matrix against what is on disk; runs not scored and folders not in the spec."""
    from bench.report.report import hybrid_without_ppo_lines

    if tables.expected is not None:
        expected, note = tables.expected, f"expected matrix: the current expansion of {experiment!r} at {profile!r}"
    else:
        expected, note = expected_matrix(experiment, profile, source=tables.source)
    comp = completeness(tables, expected)
    if comp.empty:
        head = "Nothing on disk and no expected matrix: the whole matrix is missing."
        table = None
    else:
        missing = comp[comp.missing_seeds.map(len) > 0]
        head = (f"{int(comp.done.sum())} of {int(comp.expected.sum())} expected runs are done; "
                f"{len(missing)} (task, method) cells are incomplete.")
        table = Table(["task", "label", "expected", "done", "not scored", "missing seeds"],
                      [[Cell(x.task), Cell(x.label), Cell(str(x.expected), x.expected), Cell(str(x.done), x.done),
                        Cell(str(x.excluded), x.excluded), Cell(", ".join(map(str, x.missing_seeds)) or "-")]
                       for x in comp.itertuples()], title="completeness", widths=[26, 20, 10, 10, 10, 24])
    excluded = Table(["run", "task", "label", "seed", "why not scored"],
                     [[Cell(e.run_id), Cell(str(e.task)), Cell(str(e.label)), cell(e.seed), Cell(H.text(str(e.reason)))]
                      for e in tables.excluded.itertuples()], title="excluded", widths=[18, 18, 12, 6, 46]) \
        if not tables.excluded.empty else None
    stale = Table(["run", "task", "label", "seed"],
                  [[Cell(e.run_id), Cell(str(e.task)), Cell(str(e.label)), cell(e.seed)]
                   for e in tables.stale.itertuples()], title="stale", widths=[30, 30, 25, 15]) \
        if not tables.stale.empty else None
    return {"note": note, "head": head, "table": table, "hybrid": [x.strip() for x in hybrid_without_ppo_lines(tables)
                                                                  if x.strip()],
            "excluded": excluded, "stale": stale}
