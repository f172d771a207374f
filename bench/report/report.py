"""``locobench report EXP --profile P``: the study's PDF (matplotlib PdfPages).

Pages: title + provenance, matrix completeness, thesis claims, leaderboard,
every figure, gait filmstrips. Over an incomplete or empty matrix each page
says what is missing instead of failing; an internal error in a claim or a
figure is shown as an error on its page and returned by :func:`write_report`
(``locobench report`` then exits 1).
"""
from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.backends.backend_pdf import PdfPages

from bench.analysis import claims, leaderboard, stats
from bench.analysis.aggregate import Tables, completeness, expected_matrix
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
    if tables.expected is not None:
        expected, note = tables.expected, f"expected matrix: the current expansion of {experiment!r} at {profile!r}"
    else:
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
        lines += ["", "Excluded runs (failed, unfinished, corrupt or over budget; not scored anywhere):"]
        for e in tables.excluded.itertuples():
            lines += _wrap(f"  {e.run_id}  {e.task} {e.label} seed {e.seed}: {e.reason}")
    if not tables.stale.empty:
        lines += ["", f"Not in the current spec ({len(tables.stale)} folder(s): another config, budget or version; "
                      "never pooled):"]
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
    lines = ["", f"{len(bare)} hybrid run(s) never reached the PPO phase: one EA generation spent the whole "
                 "budget, so these rows show the EA phase's best individual:"]
    for r in bare.sort_values(["task", "label", "seed"]).itertuples():
        lines.append(f"  {r.run_id}  {r.task} {r.label} seed {r.seed}: {int(r.env_steps)} env steps of "
                     f"{int(r.budget_env_steps)} budgeted")
    return lines


def claims_lines(tables: Tables, reps: int, errors: list[str] | None = None,
                 df: pd.DataFrame | None = None) -> list[str]:
    """The claims page: the same text as ``locobench claims``; claims that raised go to ``errors``.
    ``df``: the claims already checked (:func:`bench.analysis.claims.check_claims`), else checked here."""
    df = claims.check_claims(tables, reps=reps) if df is None else df
    if errors is not None:
        errors += [f"claim {r.statistic}: {r.reason}" for r in df.itertuples() if r.verdict == claims.ERROR]
    lines = [f"Evidence rules: >= {claims.MIN_SEEDS} seeds per side for a decided verdict; a difference needs the "
             f"95% bootstrap CI of P(X>Y) to exclude 0.5 and an exact (permutation) Mann-Whitney U test p < "
             f"{claims.ALPHA}; 'alike' needs TOST equivalence within {claims.EQUIV_MARGIN} normalised with every side "
             f">= {claims.PERFORMANCE_FLOOR}; steps-to-reach by Gehan's test on censored intervals; best-of-K "
             "against best-of-K; budgets counted in env steps actually trained; the rule of each claim below.", ""]
    return sum((_wrap(x) for x in lines), []) + claims.claim_lines(df)


def leaderboard_lines(tables: Tables, reps: int,
                      board: tuple[pd.DataFrame, list[str]] | None = None) -> list[str]:
    """The leaderboard page; ``board``: :func:`bench.analysis.leaderboard.leaderboard_table`'s result, else computed."""
    df, notes = leaderboard.leaderboard_table(tables, reps=reps) if board is None else board
    notes = [leaderboard.LEGEND] + notes + leaderboard.excluded_notes(tables)
    lines = [f"IQM of final return per task [95% CI]; aggregate: {stats.AGGREGATE_RULE} (normalization "
             f"{stats.DEFAULT_VERSION}, (score - random) / (reference - random)).", ""]
    if df.empty:
        return lines + ["No finished in-budget runs: nothing to rank."] + sum((_wrap(n) for n in notes), [])
    disp = leaderboard.display_table(df)
    for block, g in disp.groupby("block", sort=False):
        lines += _wrap(f"Block: {block}") + _table_lines(g.drop(columns="block"), 230) + [""]
    return lines + sum((_wrap(n) for n in notes), [])


def _figure_pages(pdf: PdfPages, tables: Tables, reps: int, errors: list[str],
                  figure_dir: Path | None = None) -> None:
    """One page per figure; with ``figure_dir`` each figure drawn is also written there as ``<name>.png``."""
    for name, (draw, caption) in figures.FIGURES.items():
        try:
            fig = draw(tables, reps=reps) if name == "aggregates" else draw(tables)
            if figure_dir is not None:
                figure_dir.mkdir(parents=True, exist_ok=True)
                fig.savefig(figure_dir / f"{name}.png", dpi=110)  # as figures.save_figure writes it
        except Exception as e:  # shown on its page, and the report exits non-zero
            errors.append(f"{caption}: {type(e).__name__}: {e}")
            fig = plt.figure(figsize=PAGE)
            ax = fig.add_subplot()
            ax.axis("off")
            ax.text(0.5, 0.5, f"ERROR drawing {caption}:\n{type(e).__name__}: {e}", ha="center", va="center",
                    color="darkred", fontsize=11, wrap=True, transform=ax.transAxes)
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
                 filmstrips: bool = True, strip_dir: str | Path | None = None,
                 errors: list[str] | None = None, claims_df: pd.DataFrame | None = None,
                 board: tuple[pd.DataFrame, list[str]] | None = None, figure_dir: str | Path | None = None) -> Path:
    """Write the PDF report of ``tables`` to ``out``; returns its path. Internal errors of claims and
    figures (each shown on its page) are appended to ``errors``. ``claims_df``/``board``: claims and
    leaderboard already computed (the reference folder shares them); ``figure_dir``: also write each
    figure as PNG there."""
    errors = [] if errors is None else errors
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    strips: list[dict] = []
    if filmstrips:
        try:
            from bench.report.filmstrip import render_best_policies
            strips = render_best_policies(tables, strip_dir or out.with_name(out.stem + "-filmstrips"))
        except Exception as e:
            strips = [{"note": f"filmstrips not rendered: {type(e).__name__}: {e}"}]
    with PdfPages(out) as pdf:
        fig = plt.figure(figsize=PAGE)
        fig.text(0.5, 0.62, f"locobench report: {experiment} / {profile}", ha="center", fontsize=24, weight="bold")
        fig.text(0.5, 0.54, "Reproducing Kammerland & Hjohlman (2018), Neural Network Driven Locomotion of General "
                 "Bodies Using RL and EAs", ha="center", fontsize=11)
        fig.text(0.5, 0.45, f"{len(tables.runs)} finished in-budget runs, {len(tables.excluded)} excluded, "
                 f"{len(tables.stale)} not in the current spec; sections: "
                 + ", ".join(SECTIONS), ha="center", fontsize=9)
        pdf.savefig(fig)
        plt.close(fig)
        _text_page(pdf, "Provenance", provenance_lines(tables, experiment, profile))
        _text_page(pdf, "Matrix completeness", completeness_lines(tables, experiment, profile))
        _text_page(pdf, "Thesis claims", claims_lines(tables, reps, errors, claims_df), size=7)
        _text_page(pdf, "Leaderboard", leaderboard_lines(tables, reps, board), size=7)
        _figure_pages(pdf, tables, reps, errors, Path(figure_dir) if figure_dir is not None else None)
        _filmstrip_pages(pdf, strips)
        info = pdf.infodict()
        info["Title"] = f"locobench report {experiment} {profile}"
    return out
