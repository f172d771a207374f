"""``locobench report EXP --profile P``: the study's PDF (matplotlib PdfPages).

Pages: title + provenance, matrix completeness, thesis claims, leaderboard,
every figure, gait filmstrips. Over an incomplete or empty matrix each page
says what is missing instead of failing.
"""
from __future__ import annotations

import argparse
import sys
import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.backends.backend_pdf import PdfPages

from bench.analysis import claims, leaderboard, stats
from bench.analysis.aggregate import (
    Tables,
    completeness,
    expected_matrix,
    load_tables,
    resolve_experiment,
    results_dir,
)
from bench.report import figures

matplotlib.rcParams["pdf.fonttype"] = 42  # TrueType text: searchable and extractable

PAGE = (11.69, 8.27)  # A4 landscape, inches
SECTIONS = ("Provenance", "Matrix completeness", "Thesis claims", "Leaderboard", "Figures", "Gait filmstrips")


def _text_page(pdf: PdfPages, title: str, lines: list[str], size: float = 8.0) -> None:
    """One or more pages of monospace text under ``title`` (continued pages are marked)."""
    per_page = int(48 * 8.0 / size)
    chunks = [lines[i:i + per_page] for i in range(0, max(1, len(lines)), per_page)] or [[]]
    for k, chunk in enumerate(chunks):
        fig = plt.figure(figsize=PAGE)
        fig.text(0.04, 0.95, title + (" (continued)" if k else ""), fontsize=16, weight="bold", va="top")
        fig.text(0.04, 0.90, "\n".join(chunk), fontsize=size, family="monospace", va="top")
        pdf.savefig(fig)
        plt.close(fig)


def _table_lines(df: pd.DataFrame, width: int = 170) -> list[str]:
    if df.empty:
        return ["(empty)"]
    with pd.option_context("display.width", width, "display.max_columns", None, "display.max_colwidth", 60):
        return df.to_string(index=False).splitlines()


def _wrap(s: str, width: int = 160, indent: str = "    ") -> list[str]:
    return textwrap.wrap(s, width, subsequent_indent=indent) or [""]


def provenance_lines(tables: Tables, experiment: str, profile: str) -> list[str]:
    lines = [f"experiment: {experiment}    profile: {profile}    results: {tables.results_dir}", ""]
    if not tables.provenance:
        return lines + ["No finished runs: no provenance to show."]
    prov = pd.DataFrame([_flat_provenance(p) for p in tables.provenance])

    def uniq(col: str) -> str:
        if col not in prov:
            return "(not recorded)"
        vals = sorted({str(v) for v in prov[col].dropna()})
        return ", ".join(vals) if vals else "(not recorded)"

    versions: dict[str, set] = {}
    for v in prov.get("versions", pd.Series(dtype=object)).dropna():
        for k, x in (v or {}).items():
            versions.setdefault(k, set()).add(str(x))
    lines += [f"git commit: {uniq('git_commit')}    dirty: {uniq('git_dirty')}",
              f"host: {uniq('host')}", f"cpu: {uniq('cpu')} x {uniq('cpu_count')} cores", ""]
    lines += ["versions:"] + [f"  {k}: {', '.join(sorted(v))}" for k, v in sorted(versions.items())] + [""]
    r = tables.runs
    wall = pd.to_numeric(prov.get("wall_s"), errors="coerce") if "wall_s" in prov else pd.Series(dtype=float)
    start = prov["start"].dropna().min() if "start" in prov else None
    end = prov["end"].dropna().max() if "end" in prov else None
    lines += [f"finished runs: {len(r)}    excluded runs: {len(tables.excluded)}",
              f"total wall time over runs: {np.nansum(wall):,.0f} s    first start: {start}    last end: {end}", "",
              "budgets (env steps) per task and method:"]
    b = r.groupby(["task", "label"]).agg(budget_env_steps=("budget_env_steps", "max"), seeds=("seed", "nunique"),
                                         mean_wall_s=("wall_s", "mean")).reset_index()
    return lines + ["  " + x for x in _table_lines(b)] + [""] + lock_lines(tables.provenance)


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
    expected, note = expected_matrix(experiment, profile)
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
        lines += ["", "Excluded runs (failed, unfinished or corrupt; the runner redoes them):"]
        for e in tables.excluded.itertuples():
            lines += _wrap(f"  {e.run_id}  {e.task} {e.label} seed {e.seed}: {e.reason}")
    return lines


def hybrid_without_ppo_lines(tables: Tables) -> list[str]:
    """Hybrid runs with no PPO candidate: the EA phase spent the whole budget (the EA stops only
    between generations), so their return is the EA's, not the hybrid's."""
    runs = tables.runs  # the tables always carry the run-key columns, empty or not
    bare = runs[(runs.method == "hybrid") & ~runs.run_id.isin(tables.candidates.run_id)]
    if bare.empty:
        return []
    lines = ["", f"{len(bare)} hybrid run(s) never reached the PPO phase: one EA generation spent the whole "
                 "budget, so these rows show the EA phase's best individual:"]
    for r in bare.sort_values(["task", "label", "seed"]).itertuples():
        lines.append(f"  {r.run_id}  {r.task} {r.label} seed {r.seed}: {int(r.env_steps)} env steps of "
                     f"{int(r.budget_env_steps)} budgeted")
    return lines


def claims_lines(tables: Tables, reps: int) -> list[str]:
    df = claims.check_claims(tables, reps=reps)
    lines = ["Each verdict is computed from the data: P(X>Y) is rliable's probability of improvement, CIs are "
             "95% stratified bootstrap.", ""]
    for r in df.itertuples():
        val = "-" if not np.isfinite(r.value) else f"{r.value:.3f} [{r.ci_low:.3f}, {r.ci_high:.3f}]"
        lines += [f"[{r.verdict.upper()}] {r.claim}  ({r.source})"]
        lines += _wrap(f"    statistic: {r.statistic} = {val}")
        lines += _wrap(f"    {r.reason}", indent="      ") + [""]
    return lines


def leaderboard_lines(tables: Tables, reps: int) -> list[str]:
    df, notes = leaderboard.leaderboard_table(tables, reps=reps)
    lines = [f"IQM of final return per task [95% CI]; aggregate: IQM of normalised final return "
             f"(normalization {stats.DEFAULT_VERSION}, (score - random) / (reference - random)).", ""]
    if df.empty:
        return lines + ["No finished runs: nothing to rank."]
    disp = leaderboard.display_table(df)
    return lines + _table_lines(disp, 200) + [""] + sum((_wrap(n) for n in notes), [])


def _figure_pages(pdf: PdfPages, tables: Tables, reps: int) -> None:
    for name, (draw, caption) in figures.FIGURES.items():
        try:
            fig = draw(tables, reps=reps) if name == "aggregates" else draw(tables)
        except Exception as e:  # a figure's bug must not sink the report
            fig = plt.figure(figsize=PAGE)
            figures.placeholder(fig.add_subplot(), f"{caption} failed: {type(e).__name__}: {e}")
        fig.set_size_inches(PAGE)
        fig.text(0.01, 0.005, f"Figures - {caption}", fontsize=8, color="0.4")
        pdf.savefig(fig)
        plt.close(fig)


def _filmstrip_pages(pdf: PdfPages, strips: list[dict]) -> None:
    shown = [s for s in strips if s.get("png")]
    if not shown:
        _text_page(pdf, "Gait filmstrips", ["No filmstrips rendered."] + sum((_wrap(s.get("note", "")) for s in strips), []))
        return
    for i in range(0, len(shown), 4):
        fig, axes = plt.subplots(4, 1, figsize=PAGE)
        fig.suptitle("Gait filmstrips" + (" (continued)" if i else ""), fontsize=14, weight="bold")
        for ax, s in zip(axes, shown[i:i + 4] + [None] * 4):
            ax.axis("off")
            if s is None:
                continue
            ax.imshow(plt.imread(s["png"]))
            ax.set_title(s["title"], fontsize=8)
        pdf.savefig(fig)
        plt.close(fig)
    notes = [s["note"] for s in strips if s.get("note")]
    if notes:
        _text_page(pdf, "Gait filmstrips - notes", sum((_wrap(n) for n in notes), []))


def write_report(tables: Tables, out: str | Path, experiment: str, profile: str, reps: int = stats.DEFAULT_REPS,
                 filmstrips: bool = True, strip_dir: str | Path | None = None) -> Path:
    """Write the PDF report of ``tables`` to ``out``; returns its path."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    strips: list[dict] = []
    if filmstrips:
        try:
            from bench.report.filmstrip import render_best_policies
            strips = render_best_policies(tables, strip_dir or out.with_suffix(""))
        except Exception as e:
            strips = [{"note": f"filmstrips not rendered: {type(e).__name__}: {e}"}]
    with PdfPages(out) as pdf:
        fig = plt.figure(figsize=PAGE)
        fig.text(0.5, 0.62, f"locobench report: {experiment} / {profile}", ha="center", fontsize=24, weight="bold")
        fig.text(0.5, 0.54, "Reproducing Kammerland & Hjohlman (2018), Neural Network Driven Locomotion of General "
                 "Bodies Using RL and EAs", ha="center", fontsize=11)
        fig.text(0.5, 0.45, f"{len(tables.runs)} finished runs, {len(tables.excluded)} excluded; sections: "
                 + ", ".join(SECTIONS), ha="center", fontsize=9)
        pdf.savefig(fig)
        plt.close(fig)
        _text_page(pdf, "Provenance", provenance_lines(tables, experiment, profile))
        _text_page(pdf, "Matrix completeness", completeness_lines(tables, experiment, profile))
        _text_page(pdf, "Thesis claims", claims_lines(tables, reps))
        _text_page(pdf, "Leaderboard", leaderboard_lines(tables, reps), size=7)
        _figure_pages(pdf, tables, reps)
        _filmstrip_pages(pdf, strips)
        info = pdf.infodict()
        info["Title"] = f"locobench report {experiment} {profile}"
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("experiment", help="experiment name or YAML path (reads results/<name>/<profile>)")
    p.add_argument("--profile", required=True, help="profile: smoke, quick or thesis")
    p.add_argument("--results", default="results", help="results root directory (default: results)")
    p.add_argument("--out", default=None, help="PDF path (default: reports/<experiment>-<profile>.pdf)")
    p.add_argument("--reports", default="reports", help="reports directory (default: reports)")
    p.add_argument("--reps", type=int, default=stats.DEFAULT_REPS, help="bootstrap replications (default: 2000)")
    p.add_argument("--no-filmstrips", action="store_true", help="skip rendering gait filmstrips")


def main(args: argparse.Namespace) -> int:
    args.experiment = resolve_experiment(args.experiment)
    tables = load_tables(results_dir(args.results, args.experiment, args.profile), args.experiment, args.profile)
    out = Path(args.out) if args.out else Path(args.reports) / f"{args.experiment}-{args.profile}.pdf"
    write_report(tables, out, args.experiment, args.profile, reps=args.reps, filmstrips=not args.no_filmstrips,
                 strip_dir=Path(args.reports) / f"{args.experiment}-{args.profile}")
    print(f"written: {out}", file=sys.stderr)
    return 0
