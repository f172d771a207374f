"""The report's figures from the tidy tables: per-task learning curves of every row, a sample-efficiency
view, the thesis figures (chapters 5 and 6), the niche study and rliable's aggregates.

:func:`report_figures` is what the report embeds: one :class:`FigureSpec` (name, section, title, caption,
draw) per figure, each caption stating what is plotted, over how many seeds and what the band is. Each
``draw_*(tables) -> Figure`` can be called alone; :func:`save_figure` writes one image (PNG at
:data:`DPI`, or SVG, chosen by the suffix). Learning curves are the IQM over seeds with a seeded 95%
bootstrap band (rliable's IQM, seeds resampled with replacement); the thesis figures keep the thesis's
mean +/- one std. Curves are read on a common env-step grid (seeds evaluate at different steps). A panel
whose data is missing says what is missing instead of failing.
"""
from __future__ import annotations

import dataclasses
import os
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, MaxNLocator
from scipy.stats import trim_mean

from bench.analysis.aggregate import Tables, interpolate, mean_std_curve, pick_label
from bench.analysis.thesis import (
    DP,
    HUMANOID,
    QUAD,
    THESIS_TASKS,
    WALKER,
    max_return_of,
)

COLORS = {"ea": "tab:green", "ppo": "tab:blue", "hybrid": "tab:red", "rnn": "tab:purple", "ffnn": "tab:green"}
#: colours for rows that are not a built-in method (plugins, variants), in label order
OTHER_COLORS = ["tab:orange", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray", "gold", "navy"]
GRID_POINTS = 200
#: PNG resolution; SVG is resolution-free
DPI = 200
#: env-step checkpoints of the sample-efficiency view, as fractions of the smallest reach of all rows
CHECKPOINTS = (0.25, 0.5, 0.75, 1.0)
#: niches named in the niche study's legend (the rest are drawn as "others")
TOP_NICHES = 8
BOOT_REPS = 2000
BOOT_SEED = 0
SECTIONS = ("curves", "thesis", "niches", "aggregates")


@dataclasses.dataclass
class FigureSpec:
    """One figure of the report: ``section`` is one of :data:`SECTIONS`; ``draw()`` builds it."""

    name: str
    section: str
    title: str
    caption: str
    draw: Callable[[], Figure]

    def save(self, out: str | os.PathLike) -> Path:
        """Draw and write to ``out`` (PNG at :data:`DPI` or SVG, by suffix)."""
        return _save(self.draw(), out)


# -- formatting helpers ------------------------------------------------------
def steps_text(x: float, pos: int | None = None) -> str:
    """An env-step count as a tick label: 0, 500, 2.2k, 150k, 1.5M, 20M (never offset notation)."""
    a = abs(float(x))
    for div, unit in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if a >= div:
            v = x / div
            return f"{v:.3g}{unit}"
    return f"{x:.0f}"


def steps_axis(ax, which: str = "x") -> None:
    """Env-step tick labels ("1.5M") on ``ax``'s x (or y) axis: no offset or scientific text."""
    axis = ax.xaxis if which == "x" else ax.yaxis
    axis.set_major_formatter(FuncFormatter(steps_text))
    if axis.get_scale() == "log":
        axis.set_minor_formatter(FuncFormatter(lambda x, p: ""))


def placeholder(ax, message: str) -> None:
    """Draw a panel that states what data is missing."""
    ax.text(0.5, 0.5, "no data:\n" + message, ha="center", va="center", wrap=True, fontsize=9,
            transform=ax.transAxes, color="0.3")
    ax.set_xticks([])
    ax.set_yticks([])
    for s in ax.spines.values():
        s.set_linestyle(":")


def _smooth(y: np.ndarray, window: int) -> np.ndarray:
    if window <= 1:
        return y
    return pd.Series(y).rolling(window, min_periods=1, center=True).mean().to_numpy()


def _runs(tables: Tables, task: str, label: str | None) -> pd.DataFrame:
    if label is None:
        return tables.runs.iloc[0:0]
    r = tables.runs
    return r[(r.task == task) & (r.label == label)]


def _main(tables: Tables, run_ids, curve: str = "main") -> pd.DataFrame:
    c = tables.curves
    return c[(c.run_id.isin(list(run_ids))) & (c.curve == curve)]


def _grid(tables: Tables, run_ids, curve: str = "main") -> np.ndarray:
    """Env steps every run of ``run_ids`` evaluated around: from the latest first to the earliest last step."""
    c = _main(tables, run_ids, curve)
    if c.empty:
        return np.zeros(0)
    hi = c.groupby("run_id")["env_steps"].max().min()  # every seed reaches every plotted point
    lo = c.groupby("run_id")["env_steps"].min().max()
    if hi <= lo:  # the seeds share one step only (or none): one point, not 200 copies of it
        return np.array([float(hi)])
    return np.linspace(float(lo), float(hi), GRID_POINTS)


def _budget_of(runs: pd.DataFrame) -> float:
    b = pd.to_numeric(runs["budget_env_steps"], errors="coerce").dropna() if "budget_env_steps" in runs else []
    return float(b.max()) if len(b) else float("nan")


def _budget_text(runs: pd.DataFrame) -> str:
    b = _budget_of(runs)
    budget = f"{int(b):,}" if np.isfinite(b) else "?"
    return f"budget {budget} env steps, {runs['seed'].nunique()} seeds"


def _rows_text(rows: Sequence[tuple[str, pd.DataFrame]]) -> str:
    """``"EA: budget 150,000, 3 seeds; PPO: ..."`` (each row's own budget and seed count)."""
    out = []
    for name, runs in rows:
        if len(runs):
            b = _budget_of(runs)
            out.append(f"{name}: budget {int(b):,}" if np.isfinite(b) else f"{name}: budget ?")
            out[-1] += f", {runs['seed'].nunique()} seeds"
    return "; ".join(out)


def _secondary_axis(ax, tables: Tables, run_ids, tag: str) -> None:
    """A top axis in generations/iterations (median env steps per unit of ``tag``), integer ticks."""
    c = _main(tables, run_ids)
    if tag not in c.columns:
        return
    c = c[c[tag].notna() & (c[tag] >= 0)]
    if len(c) < 2:
        return
    rates = []
    for _, g in c.groupby("run_id"):
        g = g.sort_values("env_steps")
        dt = g[tag].iloc[-1] - g[tag].iloc[0]
        ds = g["env_steps"].iloc[-1] - g["env_steps"].iloc[0]
        if dt > 0 and ds > 0:
            rates.append(ds / dt)
    if not rates:
        return
    per = float(np.median(rates))
    sec = ax.secondary_xaxis("top", functions=(lambda x: x / per, lambda x: x * per))
    sec.xaxis.set_major_locator(MaxNLocator(integer=True))
    sec.set_xlabel(f"{tag}s (~{per:,.0f} env steps each)", fontsize=8)
    sec.tick_params(labelsize=7)


def _color(label: str, method: str, order: Sequence[str]) -> str:
    if label == method and method in COLORS:
        return COLORS[method]
    if label in COLORS:
        return COLORS[label]
    others = [lab for lab in order if lab not in COLORS]
    return OTHER_COLORS[others.index(label) % len(OTHER_COLORS)] if label in others else "k"


def _legend(ax, handles=None, labels=None, inside: int = 6, fontsize: int = 7) -> None:
    """A legend that fits: inside the axes up to ``inside`` entries, else below them in columns."""
    if handles is None:
        handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return
    if len(handles) <= inside:
        ax.legend(handles, labels, fontsize=fontsize, loc="best")
    else:
        ncol = min(4, int(np.ceil(len(handles) / 6)))
        ax.legend(handles, labels, fontsize=fontsize - 1, loc="upper center", bbox_to_anchor=(0.5, -0.16),
                  ncol=ncol, frameon=False)


def _new(ncols: int = 1, title: str = "", width: float = 5.2, height: float = 3.9, **kw) -> tuple[Figure, list]:
    fig, axes = plt.subplots(1, ncols, figsize=(width * ncols, height), squeeze=False, **kw)
    fig.suptitle(title, fontsize=10)
    return fig, list(axes[0])


def _no_offset(fig: Figure) -> None:
    """No offset or scientific notation on any numeric axis ("+7.199e3" on returns near 7200)."""
    from matplotlib.ticker import ScalarFormatter

    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            f = axis.get_major_formatter()
            if isinstance(f, ScalarFormatter):
                f.set_useOffset(False)
                f.set_scientific(False)


def _finish(fig: Figure, axes) -> Figure:
    for ax in axes:
        if ax.get_legend() is None and ax.get_legend_handles_labels()[0]:
            _legend(ax)
    _no_offset(fig)
    fig.tight_layout()
    return fig


# -- statistics on curves ------------------------------------------------------
def iqm(values: np.ndarray, axis: int = 0) -> np.ndarray:
    """rliable's IQM (``scipy.stats.trim_mean(x, 0.25)``) along ``axis``; under 4 values the trim removes
    nothing (a mean)."""
    return trim_mean(np.asarray(values, dtype=float), 0.25, axis=axis)


def iqm_band(mat: np.ndarray, reps: int = BOOT_REPS, seed: int = BOOT_SEED
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """IQM over seeds (rows of ``mat``, seeds x points) and its 95% percentile-bootstrap band (seeds
    resampled with replacement, ``numpy.random.default_rng(seed)``); NaN band under 2 seeds."""
    mat = np.atleast_2d(np.asarray(mat, dtype=float))
    point = iqm(mat, axis=0)
    n = mat.shape[0]
    if n < 2:
        return point, np.full_like(point, np.nan), np.full_like(point, np.nan)
    idx = np.random.default_rng(seed).integers(0, n, size=(reps, n))
    boots = iqm(mat[idx], axis=1)  # (reps, points)
    lo, hi = np.percentile(boots, [2.5, 97.5], axis=0)
    return point, lo, hi


def weighted_iqm_columns(x: np.ndarray, w: np.ndarray, cut: float = 0.25) -> np.ndarray:
    """:func:`bench.analysis.stats.weighted_trimmed_mean` of every column of ``x`` (..., scores, points)
    with weights ``w`` (scores,): the mean of the middle ``1 - 2 cut`` of the weight mass."""
    x = np.asarray(x, dtype=float)
    order = np.argsort(x, axis=-2, kind="stable")
    xs = np.take_along_axis(x, order, axis=-2)
    ws = np.asarray(w, dtype=float)[order]
    ws = ws / ws.sum(axis=-2, keepdims=True)
    hi = np.cumsum(ws, axis=-2)
    inside = np.clip(np.minimum(hi, 1.0 - cut) - np.maximum(hi - ws, cut), 0.0, None)
    return (xs * inside).sum(axis=-2) / inside.sum(axis=-2)


def stratified_iqm_curve(per_task: Sequence[np.ndarray], reps: int = BOOT_REPS, seed: int = BOOT_SEED
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The equal-task-weight IQM (:data:`bench.analysis.stats.AGGREGATE_RULE`) at every point of
    curves ``per_task`` (each task: seeds x points) and its 95% stratified-bootstrap band (each task's
    seeds resampled within the task). At a point it equals :func:`bench.analysis.stats.stratified_aggregate`."""
    from bench.analysis import stats

    parts = [np.atleast_2d(np.asarray(p, dtype=float)) for p in per_task if np.size(p)]
    x = np.concatenate(parts, axis=0)
    _, w = stats.task_weights([p[:, 0] for p in parts])
    point = weighted_iqm_columns(x, w)
    if x.shape[0] < 2:
        return point, np.full_like(point, np.nan), np.full_like(point, np.nan)
    rng = np.random.default_rng(seed)
    offs = np.cumsum([0] + [p.shape[0] for p in parts])[:-1]
    idx = np.concatenate([o + rng.integers(0, p.shape[0], size=(reps, p.shape[0])) for o, p in zip(offs, parts)],
                         axis=1)
    boots = weighted_iqm_columns(x[idx], w)
    lo, hi = np.percentile(boots, [2.5, 97.5], axis=0)
    return point, lo, hi


def value_at(tables: Tables, run_ids, steps: np.ndarray, value: str = "return_mean") -> np.ndarray:
    """Each run's latest evaluation at or before each of ``steps`` (runs x steps, in ``run_ids`` order);
    NaN where a run had not yet been evaluated. The policy that existed then, not an interpolation
    that peeks at a later evaluation."""
    c = _main(tables, run_ids)
    steps = np.asarray(steps, dtype=float)
    out = np.full((len(list(run_ids)), steps.size), np.nan)
    for i, rid in enumerate(run_ids):
        g = c[c.run_id == rid].sort_values("env_steps", kind="stable")
        x, y = g["env_steps"].to_numpy(float), g[value].to_numpy(float)
        k = np.searchsorted(x, steps, side="right") - 1
        ok = k >= 0
        out[i, ok] = y[k[ok]]
    return out


# -- per-task learning curves of every row ---------------------------------------
@dataclasses.dataclass
class RowCurve:
    """One row (label) on one task: its runs' curves on the row's common env-step grid."""

    label: str
    method: str
    runs: pd.DataFrame
    grid: np.ndarray
    values: np.ndarray  # seeds x grid points

    @property
    def n(self) -> int:
        return int(self.values.shape[0])

    @property
    def budget(self) -> float:
        return _budget_of(self.runs)

    @property
    def reach(self) -> float:
        """The env step every run of the row evaluated at (its earliest last evaluation)."""
        return float(self.grid[-1]) if self.grid.size else float("nan")


def row_curves(tables: Tables, task: str) -> list[RowCurve]:
    """Every label of ``task`` in :attr:`Tables.runs` (plugins included), in label order."""
    runs = tables.runs[tables.runs.task == task]
    out = []
    for lab in sorted(runs.label.unique()):
        rs = runs[runs.label == lab].sort_values("seed")
        grid = _grid(tables, rs.run_id)
        if grid.size == 0:
            continue
        sel = tables.curves[tables.curves.run_id.isin(list(rs.run_id))]
        mat = interpolate(sel, grid).reindex([r for r in rs.run_id if r in set(sel.run_id)])
        out.append(RowCurve(str(lab), str(rs.method.iloc[0]), rs, grid, mat.to_numpy(float)))
    return out


def _row_label(rc: RowCurve) -> str:
    b = rc.budget
    return f"{rc.label} (n={rc.n}, budget {steps_text(b) if np.isfinite(b) else '?'})"


def _log_x(reaches: Sequence[float]) -> bool:
    r = [x for x in reaches if np.isfinite(x) and x > 0]
    return len(r) > 1 and max(r) / min(r) >= 20


def draw_curves(tables: Tables, task: str, reps: int = BOOT_REPS, seed: int = BOOT_SEED) -> Figure:
    """Every row of ``task`` on one axis: IQM over seeds of the evaluation return, 95% bootstrap band;
    each row to its own last common evaluation (a log env-step axis when the reaches span 20x or more)."""
    rows = row_curves(tables, task)
    fig, (ax,) = _new(1, f"{task}: learning curves of every row (IQM over seeds, 95% bootstrap band)",
                      width=7.5, height=4.6)
    if not rows:
        placeholder(ax, f"no finished runs on {task}")
        return _finish(fig, (ax,))
    log = _log_x([r.reach for r in rows])
    order = [r.label for r in rows]
    for r in rows:
        col = _color(r.label, r.method, order)
        m, lo, hi = iqm_band(r.values, reps, seed)
        x = r.grid
        keep = x > 0 if log else np.ones(x.size, bool)
        if keep.sum() <= 1:  # one evaluation step shared by the seeds: a point with its band as an error bar
            i = np.where(keep)[0][-1] if keep.any() else x.size - 1
            xi, mi, li, hi_ = x[i], m[i], lo[i], hi[i]
            if not np.isfinite(mi):  # each seed evaluated once, at different steps: their final returns at the median
                fin = r.runs.final_return_mean.to_numpy(float)[:, None]
                (mi,), (li,), (hi_,) = iqm_band(fin, reps, seed)
                xi = float(np.median(r.runs.env_steps.to_numpy(float)))
            ax.errorbar([xi], [mi], yerr=[[mi - li], [hi_ - mi]] if np.isfinite(li) else None,
                        fmt="o", color=col, capsize=3, label=_row_label(r))
            continue
        ax.plot(x[keep], m[keep], color=col, lw=1.4, label=_row_label(r))
        if np.isfinite(lo).any():
            ax.fill_between(x[keep], lo[keep], hi[keep], color=col, alpha=0.2, lw=0)
    if log:
        ax.set_xscale("log")
    steps_axis(ax)
    ax.set_xlabel("env steps" + (" (log scale: the rows' budgets span 20x or more)" if log else ""))
    ax.set_ylabel("evaluation return (IQM over seeds)")
    mr = max_return_of(tables, task) if task in THESIS_TASKS else None
    if mr is not None:
        ax.axhline(mr, color="k", ls="--", lw=0.8, label=f"theoretical max {mr:,.0f}")
    handles, labels = ax.get_legend_handles_labels()
    ax.legend(handles, labels, fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False)
    _no_offset(fig)
    fig.tight_layout()
    return fig


def common_reach(tables: Tables, task: str) -> float:
    """The env step every run of every row of ``task`` evaluated at or past (the smallest last evaluation)."""
    runs = tables.runs[tables.runs.task == task]
    c = _main(tables, runs.run_id)
    return float(c.groupby("run_id")["env_steps"].max().min()) if len(c) else float("nan")


def checkpoints(tables: Tables, task: str) -> list[tuple[int, str]]:
    """(env steps, tag) of the sample-efficiency view: :data:`CHECKPOINTS` of :func:`common_reach` (every
    row compared), then each larger row's reach (its seeds' earliest last evaluation) at which two or more
    rows have trained that far (those rows compared: a matched budget, as the leaderboard's)."""
    reach = common_reach(tables, task)
    if not np.isfinite(reach):
        return []
    out = [(round(f * reach), f"{int(f * 100)}%") for f in CHECKPOINTS]
    runs = tables.runs[tables.runs.task == task]
    last = _main(tables, runs.run_id).groupby("run_id").env_steps.max()
    reaches = sorted({float(last[rs.run_id].min()) for _, rs in runs.groupby("label")})
    for r in reaches:
        n = sum(1 for _, rs in runs.groupby("label") if last[rs.run_id].min() >= r)
        if r > reach * 1.05 and n >= 2:
            out.append((int(r), f"{n} rows"))
    return out


def _normalizer(task: str):
    """(function score -> normalised score, y label) for ``task``; raw return when it has no entry.

    An entry computed for another version of the task is not used, and that is said (a warning, which
    the report keeps as a note, and the y label); a missing or unreadable normalisation file raises.
    """
    from bench.analysis import stats

    norm = stats.load_normalization()
    if task not in norm:
        return (lambda v: np.asarray(v, dtype=float)), "return (IQM over seeds; no normalisation entry)"
    problem = stats.check_normalization(task, norm)
    if problem is not None:
        warnings.warn(f"{task}: returns not normalised: {problem}", stacklevel=2)
        return (lambda v: np.asarray(v, dtype=float)), \
            "return (IQM over seeds; normalisation entry of another task version)"
    return (lambda v: stats.normalize(v, task, norm)), "normalised return (IQM over seeds)"


def efficiency_table(tables: Tables, task: str, reps: int = BOOT_REPS, seed: int = BOOT_SEED) -> pd.DataFrame:
    """Per (label, checkpoint of :func:`checkpoints`): IQM of the (normalised) return of each run's latest
    evaluation at or before the checkpoint, its 95% bootstrap CI and the seeds evaluated by then
    (``n``; 0: not yet evaluated). A row whose runs have not all trained to a checkpoint has no entry there."""
    cps = checkpoints(tables, task)
    cols = ["label", "method", "checkpoint", "tag", "env_steps", "iqm", "ci_low", "ci_high", "n", "n_runs"]
    if not cps:
        return pd.DataFrame(columns=cols)
    steps = np.array([st for st, _ in cps], dtype=float)
    f, _ = _normalizer(task)
    rows = []
    runs = tables.runs[tables.runs.task == task]
    last = _main(tables, runs.run_id).groupby("run_id").env_steps.max()
    for lab in sorted(runs.label.unique()):
        rs = runs[runs.label == lab].sort_values("seed")
        vals = f(value_at(tables, list(rs.run_id), steps))
        reach = float(last[rs.run_id].min())
        for j, (st, tag) in enumerate(cps):
            if st > reach:
                continue
            v = vals[:, j][np.isfinite(vals[:, j])]
            m, lo, hi = iqm_band(v[:, None], reps, seed) if v.size else (np.array([np.nan]),) * 3
            rows.append({"label": lab, "method": rs.method.iloc[0], "checkpoint": j, "tag": tag, "env_steps": int(st),
                         "iqm": float(m[0]), "ci_low": float(lo[0]), "ci_high": float(hi[0]), "n": int(v.size),
                         "n_runs": len(rs)})
    return pd.DataFrame(rows, columns=cols)


def draw_efficiency(tables: Tables, task: str, reps: int = BOOT_REPS, seed: int = BOOT_SEED) -> Figure:
    """Sample efficiency on ``task``: every row's (normalised) return at matched env-step checkpoints
    (:func:`checkpoints`), IQM over seeds with 95% bootstrap CIs; a row only where it trained that far."""
    tab = efficiency_table(tables, task, reps, seed)
    fig, (ax,) = _new(1, f"{task}: return at matched env steps (IQM over seeds, 95% bootstrap CI)",
                      width=7.5, height=4.4)
    if tab.empty:
        placeholder(ax, f"no finished runs on {task}")
        return _finish(fig, (ax,))
    labels = list(dict.fromkeys(tab.label))
    cps = tab.drop_duplicates("checkpoint").sort_values("checkpoint")
    width = 0.8 / max(1, len(labels))
    missing = []
    for i, lab in enumerate(labels):
        g = tab[tab.label == lab]
        x = g.checkpoint.to_numpy() + (i - (len(labels) - 1) / 2) * width
        ok = g.n.to_numpy() > 0
        col = _color(lab, g.method.iloc[0], labels)
        y, lo, hi = g.iqm.to_numpy(), g.ci_low.to_numpy(), g.ci_high.to_numpy()
        err = np.vstack([np.nan_to_num(y - lo), np.nan_to_num(hi - y)])
        if ok.any():
            ax.errorbar(x[ok], y[ok], yerr=err[:, ok], fmt="o", color=col, capsize=2, ms=4,
                        label=f"{lab} (n={int(g.n_runs.iloc[0])})")
        missing += [f"{lab} at {steps_text(st)}" for st in g.env_steps[~ok]]
    n_q = len(CHECKPOINTS)
    ax.set_xticks(cps.checkpoint, [f"{steps_text(s)}\n({t})" for s, t in zip(cps.env_steps, cps.tag)])
    if len(cps) > n_q:
        ax.axvline(n_q - 0.5, color="0.6", ls=":", lw=0.8)
    ax.set_xlabel("env steps (% of the smallest reach: every row; then larger budgets: the rows that reached them)",
                  fontsize=8)
    ax.set_ylabel(_normalizer(task)[1])
    if missing:
        ax.set_title("not yet evaluated: " + ", ".join(missing), fontsize=7)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False)
    _no_offset(fig)
    fig.tight_layout()
    return fig


# -- the thesis figures (mean +/- std, as the thesis drew them) ----------------------
def mean_std_panel(ax, tables: Tables, task: str, label: str | None, name: str, color: str,
                   smooth: int = 1, curve: str = "main", secondary: str | None = None) -> int:
    """Mean +/- one std over seeds of ``label`` on ``task``; returns the number of seeds drawn (0 = none)."""
    runs = _runs(tables, task, label)
    if runs.empty:
        return 0
    grid = _grid(tables, runs.run_id, curve)
    if grid.size == 0:
        return 0
    m, s, n = mean_std_curve(tables.curves, runs.run_id, grid, curve=curve)
    m, s = _smooth(m, smooth), _smooth(s, smooth)
    if grid.size == 1:  # every seed evaluated at one step: the mean with its std as an error bar, and the seeds
        ax.errorbar(grid, m, yerr=s, fmt="o", color=color, capsize=3, label=f"{name} (n={n}, one evaluation step)")
        last = _main(tables, runs.run_id, curve).sort_values("env_steps").groupby("run_id").last()
        ax.scatter(last.env_steps, last.return_mean, s=10, color=color, alpha=0.5, zorder=3)
    else:
        ax.plot(grid, m, color=color, label=f"{name} (n={n})", lw=1.4)
        ax.fill_between(grid, m - s, m + s, color=color, alpha=0.25, lw=0)
    ax.set_xlabel("env steps")
    ax.set_ylabel("return")
    steps_axis(ax)
    if secondary:
        _secondary_axis(ax, tables, runs.run_id, secondary)
    return n


def _method_panel(ax, tables: Tables, task: str, method: str, name: str, smooth: int = 1,
                  variant: str | None = None, secondary: str | None = None, color: str | None = None) -> int:
    label = pick_label(tables.runs, task, method, variant)
    n = mean_std_panel(ax, tables, task, label, name, color or COLORS.get(method, "k"), smooth, secondary=secondary)
    if n == 0:
        placeholder(ax, f"no finished {name} runs (method {method!r}"
                        + (f", variant {variant!r}" if variant else "") + f") on {task}")
    else:
        ax.set_title(f"{name} - {_budget_text(_runs(tables, task, label))}", fontsize=9)
    return n


def _shared_range(axes, tables: Tables, runs: pd.DataFrame) -> None:
    """One x range, 0 to the largest budget of ``runs``, on every drawn panel of ``axes`` (a speed claim
    reads both panels on one scale)."""
    b = _budget_of(runs)
    if np.isfinite(b) and b > 0:
        for ax in axes:
            if ax.lines or ax.collections:
                ax.set_xlim(-0.02 * b, 1.02 * b)


def draw_5_2(tables: Tables) -> Figure:
    """Fig 5.2: double pendulum, EA (left) and PPO (right) on one env-step range, theoretical maximum marked."""
    fig, (a, b) = _new(2, "Fig 5.2 - inverted double pendulum: return over training (mean +/- 1 std over seeds; "
                          "both panels on one env-step range)")
    mr = max_return_of(tables, DP)
    for ax, method, name, sec in ((a, "ea", "EA", "generation"), (b, "ppo", "PPO", "iteration")):
        if _method_panel(ax, tables, DP, method, name, secondary=sec) and mr is not None:
            ax.axhline(mr, color="k", ls="--", lw=0.8, label=f"theoretical max {mr:,.0f}")
    both = pd.concat([_runs(tables, DP, pick_label(tables.runs, DP, m)) for m in ("ea", "ppo")])
    _shared_range((a, b), tables, both)
    return _finish(fig, (a, b))


def _pair_axis(ax, tables: Tables, task: str, pairs: Sequence[tuple[str | None, str, str]],
               what: str, smooth: int = 1, secondary: str | None = None) -> None:
    """Rows ``pairs`` (label, name, colour) on one axis, each to its own budget; title: each row's budget."""
    ns = [mean_std_panel(ax, tables, task, lab, name, col, smooth, secondary=secondary if i == 0 else None)
          for i, (lab, name, col) in enumerate(pairs)]
    if not any(ns):
        placeholder(ax, f"no finished {what} runs on {task}")
        return
    missing = [name for (_, name, _), k in zip(pairs, ns) if k == 0]
    ax.set_title(_rows_text([(name, _runs(tables, task, lab)) for lab, name, _ in pairs])
                 + (f"; missing: {', '.join(missing)}" if missing else ""), fontsize=8)


def draw_5_4(tables: Tables) -> Figure:
    """Fig 5.4: walker2d EA vs PPO, same architecture, unsmoothed."""
    fig, (ax,) = _new(1, "Fig 5.4 - walker2d: EA vs PPO, same architecture (mean +/- 1 std over seeds, unsmoothed)",
                      width=7)
    ea = pick_label(tables.runs, WALKER, "ea", "ffnn") or pick_label(tables.runs, WALKER, "ea")
    _pair_axis(ax, tables, WALKER, [(ea, "EA", COLORS["ea"]),
                                    (pick_label(tables.runs, WALKER, "ppo"), "PPO", COLORS["ppo"])], "EA or PPO")
    return _finish(fig, (ax,))


def _since_handoff(g: pd.DataFrame) -> np.ndarray:
    """A candidate curve's PPO env steps since its hand-off: the ``ppo_steps`` column, else env steps
    minus the curve's first point (records written before the column existed)."""
    if "ppo_steps" in g.columns and g["ppo_steps"].notna().all():
        return g["ppo_steps"].to_numpy(float)
    return (g["env_steps"] - g["env_steps"].iloc[0]).to_numpy(float)


def _candidate_return(cands: pd.DataFrame, g: pd.DataFrame, cname: str) -> float:
    """The candidate's own final return (candidates.parquet ``final_return``, else its curve's last point)."""
    if not cands.empty and {"curve", "final_return"} <= set(cands.columns):
        row = cands[(cands.run_id.isin(g.run_id.unique())) & (cands.curve == cname)]
        if len(row) and pd.notna(row.final_return.iloc[0]):
            return float(row.final_return.iloc[0])
    return float(g.return_mean.iloc[-1])


def _candidate_curves(ax, tables: Tables, task: str, smooth: int) -> tuple[int, list, list, float]:
    """Each hybrid candidate's curve from its hand-off at 0 (one line per candidate per seed).

    Returns (count, legend handles, legend texts "niche N: own final return", longest PPO phase)."""
    label = pick_label(tables.runs, task, "hybrid")
    runs = _runs(tables, task, label)
    cur = tables.curves[tables.curves.run_id.isin(runs.run_id) & tables.curves.curve.str.startswith("candidate-")]
    cands = tables.candidates
    cmap = plt.get_cmap("autumn")
    names = sorted(cur.groupby(["seed", "curve"]).groups)
    kinds = sorted({c for _, c in names}, key=lambda c: int(c.split("-")[-1]) if c.split("-")[-1].isdigit() else 0)
    seeds = sorted({s for s, _ in names})
    styles = ["-", "--", ":", "-."]
    handles, texts, longest = [], [], 0.0
    for seed, cname in names:
        g = cur[(cur.seed == seed) & (cur.curve == cname)].sort_values("env_steps")
        niche = ""
        if not cands.empty and "curve" in cands.columns:
            row = cands[(cands.run_id.isin(g.run_id.unique())) & (cands.curve == cname)]
            if len(row) and "niche_id" in row:
                niche = f", niche {int(row.niche_id.iloc[0])}"
        lab = f"hybrid {cname.split('-', 1)[1]}{niche}" + (f" (seed {seed})" if runs.seed.nunique() > 1 else "")
        x = _since_handoff(g)
        longest = max(longest, float(x[-1]) if x.size else 0.0)
        (ln,) = ax.plot(x, _smooth(g.return_mean.to_numpy(float), smooth), lw=1.0,
                        ls=styles[seeds.index(seed) % len(styles)],
                        color=cmap(kinds.index(cname) / max(1, len(kinds) - 1) * 0.85), label=lab)
        handles.append(ln)
        own = _candidate_return(cands, g, cname)
        texts.append((f"s{seed} " if len(seeds) > 1 else "") + (niche[2:] or cname) + f": {own:,.0f}")
    return len(names), handles, texts, longest


def draw_5_5(tables: Tables, smooth: int = 9) -> Figure:
    """Fig 5.5: walker2d PPO mean +/- std against each hybrid candidate's curve (smoothed), on one
    "PPO env steps" axis as the thesis drew it: plain PPO's env steps, each candidate's from its hand-off at 0.
    Candidates are named by niche with their own final return."""
    fig, (ax,) = _new(1, f"Fig 5.5 - walker2d: PPO vs hybrid candidates (smoothed over {smooth} points)",
                      width=7.5, height=5.4)
    ppo_label = pick_label(tables.runs, WALKER, "ppo")
    n_ppo = mean_std_panel(ax, tables, WALKER, ppo_label, "PPO", "navy", smooth)
    n_c, handles, texts, longest = _candidate_curves(ax, tables, WALKER, smooth)
    if n_ppo == 0 and n_c == 0:
        placeholder(ax, f"no finished PPO or hybrid runs with candidate curves on {WALKER}")
        return _finish(fig, (ax,))
    ax.set_xlabel("PPO env steps (hybrid candidates: since hand-off)")
    missing = [n for n, k in (("PPO", n_ppo), ("hybrid candidates", n_c)) if k == 0]
    hy = _runs(tables, WALKER, pick_label(tables.runs, WALKER, "hybrid"))
    parts = [_rows_text([("PPO", _runs(tables, WALKER, ppo_label)), ("hybrid", hy)])]
    ca = tables.candidates
    if n_c and "ea_steps" in ca.columns and ca.run_id.isin(hy.run_id).any():
        ea = ca[ca.run_id.isin(hy.run_id)].groupby("run_id")["ea_steps"].first()
        parts.append(f"hybrid EA phase before hand-off: {ea.mean():,.0f} env steps (mean)")
    if n_c:
        parts.append(f"each candidate's PPO phase: up to {longest:,.0f} env steps")
    if missing:
        parts.append(f"missing: {', '.join(missing)}")
    ppo_reach = _main(tables, _runs(tables, WALKER, ppo_label).run_id).groupby("run_id").env_steps.max()
    if n_ppo and n_c and longest > 1.1 * float(ppo_reach.min()):  # past it only the candidates trained
        ax.axvline(float(ppo_reach.min()), color="navy", ls=":", lw=0.9,
                   label=f"PPO's last evaluation ({steps_text(ppo_reach.min())})")
    ax.set_title("\n".join(["; ".join(parts[:1]), "; ".join(parts[1:])]).strip(), fontsize=8)
    h0, t0 = ax.get_legend_handles_labels()
    ppo_h = [(h, t) for h, t in zip(h0, t0) if t.startswith("PPO")]  # PPO's curve and its end
    _legend(ax, [h for h, _ in ppo_h] + handles, [t for _, t in ppo_h] + texts, inside=5)
    _no_offset(fig)
    fig.tight_layout()
    return fig


def draw_5_7(tables: Tables) -> Figure:
    """Fig 5.7: quadruped, EA (left) and PPO (right) on one env-step range."""
    fig, (a, b) = _new(2, "Fig 5.7 - quadruped: return over training (mean +/- 1 std over seeds; "
                          "both panels on one env-step range)")
    _method_panel(a, tables, QUAD, "ea", "EA", secondary="generation")
    _method_panel(b, tables, QUAD, "ppo", "PPO", secondary="iteration")
    both = pd.concat([_runs(tables, QUAD, pick_label(tables.runs, QUAD, m)) for m in ("ea", "ppo")])
    _shared_range((a, b), tables, both)
    return _finish(fig, (a, b))


def draw_5_9(tables: Tables) -> Figure:
    """Fig 5.9: humanoid EA."""
    fig, (ax,) = _new(1, "Fig 5.9 - humanoid: EA return over training (mean +/- 1 std over seeds)", width=7)
    _method_panel(ax, tables, HUMANOID, "ea", "EA", secondary="generation")
    return _finish(fig, (ax,))


def draw_5_10(tables: Tables, smooth: int = 5) -> Figure:
    """Fig 5.10: humanoid PPO vs hybrid (smoothed): left both up to the env step both reached (a matched
    comparison), right each to its own budget with that step marked."""
    fig, (a, b) = _new(2, f"Fig 5.10 - humanoid: PPO vs hybrid (mean +/- 1 std over seeds, smoothed over "
                          f"{smooth} points)", width=5.4)
    pairs = [(pick_label(tables.runs, HUMANOID, "ppo"), "PPO", COLORS["ppo"]),
             (pick_label(tables.runs, HUMANOID, "hybrid"), "hybrid", COLORS["hybrid"])]
    _pair_axis(b, tables, HUMANOID, pairs, "PPO or hybrid", smooth)
    rs = [_runs(tables, HUMANOID, lab) for lab, _, _ in pairs]
    reach = [float(_main(tables, r.run_id).groupby("run_id").env_steps.max().min()) for r in rs if len(r)]
    if len(reach) == 2:
        upto = min(reach)
        _pair_axis(a, tables, HUMANOID, pairs, "PPO or hybrid", smooth)
        a.set_xlim(0, upto * 1.02)
        a.set_title(f"matched: both rows up to {upto:,.0f} env steps", fontsize=8)
        b.axvline(upto, color="0.4", ls=":", lw=0.9, label=f"matched range end {steps_text(upto)}")
        b.set_title("each row to its own budget: " + b.get_title(), fontsize=7)
    else:
        placeholder(a, "a matched comparison needs both PPO and hybrid runs on " + HUMANOID)
    return _finish(fig, (a, b))


def draw_6_2(tables: Tables) -> Figure:
    """Fig 6.2: EA with an RNN vs an FFNN on walker2d."""
    fig, (ax,) = _new(1, "Fig 6.2 - walker2d: EA with RNN vs FFNN (mean +/- 1 std over seeds)", width=7)
    rnn, ff = pick_label(tables.runs, WALKER, "ea", "rnn"), pick_label(tables.runs, WALKER, "ea", "ffnn")
    _pair_axis(ax, tables, WALKER, [(rnn, "EA RNN", COLORS["rnn"]), (ff, "EA FFNN", COLORS["ffnn"])],
               "EA runs with policy 'rnn' or 'ffnn'", secondary="generation")
    return _finish(fig, (ax,))


# -- the niche study ---------------------------------------------------------------
def _niche_task(tables: Tables, task: str | None) -> str | None:
    if task is not None:
        return task
    if tables.niches.empty:
        return None
    tasks = list(tables.niches.task.unique())
    return WALKER if WALKER in tasks else tasks[0]


def draw_niches(tables: Tables, task: str | None = None, top: int = TOP_NICHES) -> Figure:
    """Niche study: per-niche best fitness over generations (one EA seed; the ``top`` niches by best
    fitness named, the others grey), niche count over generations (mean +/- std over seeds), each hybrid
    candidate's hand-off return vs its own final return, labelled by niche."""
    task = _niche_task(tables, task)
    fig, (a, b, c) = _new(3, f"Niche study - {task or 'no task with niche history'}", width=4.6, height=4.4)
    ni = tables.niches[tables.niches.task == task] if task else tables.niches.iloc[0:0]
    if ni.empty or "best" not in ni.columns:
        placeholder(a, "no extras/niches.parquet in finished EA runs")
        placeholder(b, "no extras/niches.parquet in finished EA runs")
    else:
        lab = pick_label(tables.runs, task, "ea") or ni.label.iloc[0]
        sub = ni[ni.label == lab] if (ni.label == lab).any() else ni
        seed = min(sub.seed.unique())
        one = sub[sub.seed == seed]
        ranked = one.groupby("niche_id").best.max().sort_values(ascending=False)
        named = list(ranked.index[:top])
        rest = [n for n in ranked.index if n not in named]
        for nid in rest:
            g = one[one.niche_id == nid].sort_values("generation")
            a.plot(g.generation, g.best, lw=0.6, color="0.75", zorder=1,
                   label=f"{len(rest)} other niches" if nid == rest[0] else "_nolegend_")
        for nid in named:
            g = one[one.niche_id == nid].sort_values("generation")
            a.plot(g.generation, g.best, lw=1.2, marker="." if len(g) < 3 else None, zorder=2,
                   label=f"niche {nid} (best {ranked[nid]:,.0f})")
        a.set_xlabel("generation")
        a.set_ylabel("best fitness in niche")
        a.xaxis.set_major_locator(MaxNLocator(integer=True))
        a.set_title(f"{lab}, seed {seed}: per-niche best, top {len(named)} of {len(ranked)}", fontsize=9)
        _legend(a, inside=TOP_NICHES + 1, fontsize=6)
        counts = sub.groupby(["seed", "generation"]).niche_id.nunique().unstack(0)
        m, s = counts.mean(axis=1), counts.std(axis=1, ddof=0)
        b.plot(counts.index, m, color="k", marker="." if len(m) < 3 else None, label=f"{lab} (n={counts.shape[1]})")
        b.fill_between(counts.index, m - s, m + s, color="k", alpha=0.2, lw=0)
        b.set_xlabel("generation")
        b.set_ylabel("number of niches")
        b.xaxis.set_major_locator(MaxNLocator(integer=True))
        b.yaxis.set_major_locator(MaxNLocator(integer=True))
        b.set_title("niche count (mean +/- 1 std over seeds)", fontsize=9)
    ca = tables.candidates[tables.candidates.task == task] if task else tables.candidates.iloc[0:0]
    xcol = "handoff_return" if "handoff_return" in ca.columns else ("ea_fitness" if "ea_fitness" in ca.columns else None)
    if ca.empty or "final_return" not in ca.columns or xcol is None:
        placeholder(c, f"no extras/candidates.parquet in finished hybrid runs on {task}")
    else:
        for k, (seed, g) in enumerate(ca.groupby("seed")):
            sc = c.scatter(g[xcol], g.final_return, s=22, label=f"seed {seed} ({len(g)} candidates)",
                           marker="os^vD<>p"[k % 8], alpha=0.8)
            for r in g.itertuples():  # seeds' labels stacked, so candidates at one spot stay readable
                c.annotate(f"niche {int(r.niche_id)}: {r.final_return:,.0f}", (getattr(r, xcol), r.final_return),
                           fontsize=5.5, xytext=(4, 2 - 7 * k), textcoords="offset points",
                           color=sc.get_facecolor()[0])
        c.set_xlabel(f"{xcol.replace('_', ' ')} (EA niche at hand-off)")
        c.set_ylabel("candidate's own final return after PPO")
        c.margins(x=0.2, y=0.08)  # room for the niche labels right of and below the points
        c.set_title("hybrid candidates by niche: hand-off vs final", fontsize=9)
        _legend(c, inside=6)
    return _finish(fig, (a, b, c))


# -- rliable plots ------------------------------------------------------------
def _agg_inputs(tables: Tables):
    """(runs on normalised tasks, tasks, labels on every one of them, dropped labels note, norm table)."""
    from bench.analysis import stats

    norm = stats.load_normalization()
    ok = [t for t in norm if stats.check_normalization(t, norm) is None]
    runs = tables.runs[tables.runs.task.isin(ok)] if not tables.runs.empty else tables.runs
    tasks = sorted(runs.task.unique()) if not runs.empty else []
    labels, notes = [], []
    for lab in (sorted(runs.label.unique()) if tasks else []):
        have = set(runs[runs.label == lab].task)
        if have == set(tasks):
            labels.append(lab)
        else:
            notes.append(f"{lab}: not on {sorted(set(tasks) - have)}, left out")
    return runs, tasks, labels, notes, norm


def aggregate_curves(tables: Tables, labels: Sequence[str], tasks: Sequence[str], norm, n_points: int = 25
                     ) -> tuple[np.ndarray, dict[str, list[np.ndarray]]]:
    """Fraction-of-own-budget grid and label -> per task (seeds x points) normalised curves, every seed.

    A run's value at a fraction is its curve interpolated there; past its last evaluation its final
    policy stands (so fraction 1.0 is its final return, as the final-score panel reads it); before its
    first evaluation NaN."""
    from bench.analysis import stats

    frac = np.linspace(0.0, 1.0, n_points)
    out: dict[str, list[np.ndarray]] = {}
    for lab in labels:
        per = []
        for t in tasks:
            rs = tables.runs[(tables.runs.task == t) & (tables.runs.label == lab)].sort_values("seed")
            mats = []
            for r in rs.itertuples():
                budget = float(r.budget_env_steps) if pd.notna(r.budget_env_steps) else float(r.env_steps)
                g = _main(tables, [r.run_id]).sort_values("env_steps")
                x, y = g.env_steps.to_numpy(float), g.return_mean.to_numpy(float)
                v = np.interp(frac * budget, x, y, left=np.nan, right=y[-1])
                mats.append(stats.normalize(v, t, norm))
            per.append(np.stack(mats))
        out[lab] = per
    return frac, out


def _draw_aggregate_iqm(ax: Any, runs: pd.DataFrame, tasks: list[str], labels: list[str], norm: dict,
                        colors: dict[str, Any], reps: int, seed: int) -> dict[str, list[np.ndarray]]:
    """Left panel: each row's weighted IQM of normalised final return with its CI; returns the
    normalised final returns per row and task (the other panels' input)."""
    from bench.analysis import stats

    est, pooled = [], {}
    for lab in labels:
        per = [stats.normalize(runs[(runs.task == t) & (runs.label == lab)].final_return_mean.to_numpy(float), t, norm)
               for t in tasks]
        pooled[lab] = per
        v, lo, hi, n = stats.stratified_aggregate(per, "iqm", reps=reps, seed=seed)
        est.append((f"{lab} (n={n})", v, lo, hi))
    y = np.arange(len(est))
    for i, (lab, e) in enumerate(zip(labels, est)):
        ax.errorbar([e[1]], [i], xerr=[[np.nan_to_num(e[1] - e[2])], [np.nan_to_num(e[3] - e[1])]], fmt="o",
                    capsize=3, color=colors[lab])
    ax.set_yticks(y, [e[0] for e in est], fontsize=7)
    ax.set_xlabel("weighted IQM of normalised final return")
    ax.set_title(f"{len(tasks)} tasks, each weighing 1/{len(tasks)}" if len(tasks) > 1 else f"1 task ({tasks[0]})",
                 fontsize=9)
    return pooled


def _draw_aggregate_profiles(ax: Any, pooled: dict[str, list[np.ndarray]], colors: dict[str, Any], reps: int,
                             seed: int) -> None:
    """Middle panel: performance profiles (mean over tasks of the fraction above tau) with CI bands."""
    from bench.analysis import stats

    allv = np.concatenate([np.concatenate(p) for p in pooled.values()])
    taus = np.linspace(min(-0.1, allv.min()), max(1.2, allv.max()), 60)
    for lab, per in pooled.items():
        prof, band = stats.stratified_profile(per, taus, reps=reps, seed=seed)
        ax.plot(taus, prof, label=lab, color=colors[lab])
        ax.fill_between(taus, band[0], band[1], alpha=0.2, lw=0, color=colors[lab])
    ax.set_xlabel(r"normalised score $\tau$")
    ax.set_ylabel(r"fraction of runs with score > $\tau$ (mean over tasks)")
    ax.set_title("performance profiles", fontsize=9)


def _draw_aggregate_efficiency(ax: Any, tables: Tables, labels: list[str], tasks: list[str], norm: dict,
                               colors: dict[str, Any], reps: int, seed: int) -> None:
    """Right panel: weighted IQM at each fraction of each run's own budget (one point where only one fraction
    has every run evaluated)."""
    frac, curves = aggregate_curves(tables, labels, tasks, norm)
    for lab, per in curves.items():
        ok = np.all([np.isfinite(p).all(axis=0) for p in per], axis=0)
        if not ok.any():
            continue
        m, lo, hi = stratified_iqm_curve([p[:, ok] for p in per], reps=max(200, reps // 4), seed=seed)
        x = frac[ok]
        if x.size == 1:
            ax.errorbar(x, m, yerr=[np.nan_to_num(m - lo), np.nan_to_num(hi - m)], fmt="o", capsize=3,
                        color=colors[lab], label=f"{lab} (one point)")
        else:
            ax.plot(x, m, label=lab, color=colors[lab])
            ax.fill_between(x, lo, hi, alpha=0.2, lw=0, color=colors[lab])
    ax.set_xlabel("fraction of each run's own env-step budget")
    ax.set_ylabel("weighted IQM of normalised return")
    ax.set_title("sample efficiency", fontsize=9)


def draw_aggregates(tables: Tables, reps: int = 2000, seed: int = 0) -> Figure:
    """IQM with 95% CIs across tasks, performance profiles, sample efficiency, one rule on all three.

    Every panel weighs tasks equally (:data:`bench.analysis.stats.AGGREGATE_RULE`) and uses every seed:
    the IQM is :func:`bench.analysis.stats.stratified_aggregate`'s weighted IQM, the profile the mean over
    tasks of each task's fraction above tau, the sample-efficiency curve the same weighted IQM at each
    fraction of each run's own budget (:func:`stratified_iqm_curve`), so its value at 1.0 is the left
    panel's. A row is drawn only where all its runs have been evaluated; a row on only some tasks is
    left out of all three panels (noted)."""
    fig, (a, b, c) = _new(3, "Aggregate statistics over tasks with normalisation (rliable, 95% stratified-bootstrap "
                             "CIs; tasks weighted equally, every seed, each row at its own budget)",
                          width=4.6, height=4.6)
    runs, tasks, labels, notes, norm = _agg_inputs(tables)
    if not labels:
        for ax in (a, b, c):
            placeholder(ax, "no finished runs on every task with a normalisation entry"
                        + (f" ({'; '.join(notes)})" if notes else ""))
        return _finish(fig, (a, b, c))
    colors = {lab: _color(lab, str(runs[runs.label == lab].method.iloc[0]), labels) for lab in labels}
    pooled = _draw_aggregate_iqm(a, runs, tasks, labels, norm, colors, reps, seed)
    _draw_aggregate_profiles(b, pooled, colors, reps, seed)
    _draw_aggregate_efficiency(c, tables, labels, tasks, norm, colors, reps, seed)
    for ax in (b, c):
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6, loc="best")
    if notes:
        fig.text(0.5, 0.005, "; ".join(notes), ha="center", fontsize=7, color="0.3", wrap=True)
    _no_offset(fig)
    fig.tight_layout(rect=(0, 0.04 if notes else 0, 1, 1))
    return fig


# -- the report's figure list ---------------------------------------------------------
#: name -> (draw function, caption); the thesis figures, the niche study and the aggregates.
FIGURES: dict[str, tuple[Callable[[Tables], Figure], str]] = {
    "fig5_2": (draw_5_2, "Figure 5.2 - double pendulum, EA and PPO"),
    "fig5_4": (draw_5_4, "Figure 5.4 - walker2d, EA vs PPO"),
    "fig5_5": (draw_5_5, "Figure 5.5 - walker2d, PPO vs hybrid candidates"),
    "fig5_7": (draw_5_7, "Figure 5.7 - quadruped, EA and PPO"),
    "fig5_9": (draw_5_9, "Figure 5.9 - humanoid, EA"),
    "fig5_10": (draw_5_10, "Figure 5.10 - humanoid, PPO vs hybrid"),
    "fig6_2": (draw_6_2, "Figure 6.2 - walker2d, EA RNN vs FFNN"),
    "niches": (draw_niches, "Niche study"),
    "aggregates": (draw_aggregates, "Aggregate statistics (rliable)"),
}

#: what each thesis figure's rows are: (task, [(method, variant)]) for its caption's seed counts
_THESIS_ROWS: dict[str, tuple[str, list[tuple[str, str | None]]]] = {
    "fig5_2": (DP, [("ea", None), ("ppo", None)]),
    "fig5_4": (WALKER, [("ea", "ffnn"), ("ppo", None)]),
    "fig5_5": (WALKER, [("ppo", None), ("hybrid", None)]),
    "fig5_7": (QUAD, [("ea", None), ("ppo", None)]),
    "fig5_9": (HUMANOID, [("ea", None)]),
    "fig5_10": (HUMANOID, [("ppo", None), ("hybrid", None)]),
    "fig6_2": (WALKER, [("ea", "rnn"), ("ea", "ffnn")]),
}
_THESIS_NOTES = {
    "fig5_2": "Both panels share one env-step range (the thesis's claim is about speed). Dashed: the "
              "theoretical maximum. Top axes: generations / iterations, integer ticks.",
    "fig5_5": "Plain PPO at its env steps; each hybrid candidate from its hand-off at 0, named by its EA niche "
              "with its own final return (not its run's).",
    "fig5_7": "Both panels share one env-step range. A row whose seeds were all evaluated at one step is a "
              "point with its std as an error bar (small dots: the seeds).",
    "fig5_10": "Left: both rows up to the env step both reached (a matched comparison); right: each row to its "
               "own budget, the matched range's end dotted. Rows with different budgets are not comparable "
               "past that step.",
}


def _slug(task: str) -> str:
    return task.replace("/", "-").replace(" ", "_")


def _seeds_text(tables: Tables, task: str, labels: Sequence[str]) -> str:
    r = tables.runs[(tables.runs.task == task) & tables.runs.label.isin(list(labels))]
    parts = []
    for lab in labels:
        g = r[r.label == lab]
        if len(g):
            b = _budget_of(g)
            parts.append(f"{lab} n={g.seed.nunique()} (budget {int(b):,})" if np.isfinite(b)
                         else f"{lab} n={g.seed.nunique()}")
    return "; ".join(parts) if parts else "no finished runs"


def _curve_specs(tables: Tables, task: str, reps: int) -> list[FigureSpec]:
    labels = sorted(tables.runs[tables.runs.task == task].label.unique())
    seeds = _seeds_text(tables, task, labels)
    cps = ", ".join(f"{steps_text(st)} ({tag})" for st, tag in checkpoints(tables, task)) or "none"
    ylab = _normalizer(task)[1].split(" (")[0]
    return [
        FigureSpec(f"curves-{_slug(task)}", "curves", f"{task}: learning curves",
                   f"Evaluation return over env steps of every row on {task} ({seeds}): IQM over seeds (the mean "
                   "under 4 seeds), band: 95% percentile bootstrap over seeds (2000 resamples, seed 0), on each "
                   "row's common env-step grid up to its seeds' earliest last evaluation.",
                   lambda: draw_curves(tables, task, reps=reps)),
        FigureSpec(f"efficiency-{_slug(task)}", "curves", f"{task}: sample efficiency",
                   f"{ylab[0].upper() + ylab[1:]} of every row on {task} at env steps {cps}: 25/50/75/100% of the "
                   "smallest last evaluation of all runs (every row compared), then each larger row budget that "
                   "two or more rows trained to (those rows compared). Each run's latest evaluation at or before "
                   f"the checkpoint, IQM over seeds ({seeds}), bars: 95% percentile bootstrap over seeds.",
                   lambda: draw_efficiency(tables, task, reps=reps)),
    ]


def _thesis_spec(tables: Tables, name: str) -> FigureSpec:
    task, rows = _THESIS_ROWS[name]
    labels = [lab for m, v in rows if (lab := pick_label(tables.runs, task, m, v)) is not None]
    draw, title = FIGURES[name]
    cap = (f"{title}: return over env steps, mean over seeds with one standard deviation shaded, as the thesis "
           f"drew it ({_seeds_text(tables, task, labels)}). " + _THESIS_NOTES.get(name, ""))
    return FigureSpec(name, "thesis", title, cap.strip(), lambda: draw(tables))


def _niches_spec(tables: Tables) -> FigureSpec:
    task = _niche_task(tables, None)
    n_ea = tables.niches[tables.niches.task == task].seed.nunique() if task else 0
    n_h = tables.candidates[tables.candidates.task == task].seed.nunique() if task and len(tables.candidates) else 0
    cap = (f"Niche study on {task}: left, each niche's best fitness over generations for one EA seed (the "
           f"{TOP_NICHES} niches with the highest best fitness named, the others grey); middle, the number of "
           f"niches, mean over n={n_ea} EA seeds with one standard deviation shaded; right, each hybrid candidate's return at hand-off "
           f"against its own final return after PPO, labelled by niche (n={n_h} hybrid seeds).")
    return FigureSpec("niches", "niches", "Niche study", cap, lambda: draw_niches(tables))


def _aggregates_spec(tables: Tables, reps: int) -> FigureSpec:
    from bench.analysis import stats

    runs, tasks, labels, notes, _ = _agg_inputs(tables)
    ns = "; ".join(f"{lab} n={len(runs[runs.label == lab])}" for lab in labels) or "no rows"
    cap = (f"Normalised scores over {len(tasks)} tasks ({ns} runs), {stats.AGGREGATE_RULE}. Left: IQM of the "
           "final return with a 95% stratified-bootstrap CI; middle: performance profiles with 95% bands; right: "
           "the same IQM at fractions of each run's own budget (value at 1.0 = the left panel's), 95% stratified-"
           "bootstrap band. Each row at its own budget: rows with different budgets are not a matched comparison."
           + (f" Left out: {'; '.join(notes)}." if notes else ""))
    return FigureSpec("aggregates", "aggregates", "Aggregate statistics (rliable)", cap,
                      lambda: draw_aggregates(tables, reps=reps))


def report_figures(tables: Tables, thesis: bool, reps: int = BOOT_REPS) -> list[FigureSpec]:
    """The report's figures in order: per task a learning-curve and a sample-efficiency figure, then (for a
    thesis experiment) the thesis figures, the niche study and the aggregates. For another experiment
    (``thesis=False``) no thesis figures; the niche study only with niche history, the aggregates only
    with a task that has a normalisation entry."""
    tasks = list(tables.runs.task.unique()) if not tables.runs.empty else []
    tasks = [t for t in THESIS_TASKS if t in tasks] + sorted(t for t in tasks if t not in THESIS_TASKS)
    out = [s for t in tasks for s in _curve_specs(tables, t, reps)]
    if thesis:
        out += [_thesis_spec(tables, name) for name in _THESIS_ROWS if name in FIGURES]
    if thesis or not tables.niches.empty:
        out.append(_niches_spec(tables))
    if thesis or _agg_inputs(tables)[2]:
        out.append(_aggregates_spec(tables, reps))
    return out


# -- writing images ---------------------------------------------------------------
def _save(fig: Figure, out: str | os.PathLike) -> Path:
    """Write ``fig`` to ``out``: SVG for ``.svg``, else a raster at :data:`DPI` (PNG for ``.png``)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() == ".svg":
        fig.savefig(out, format="svg")
    else:
        fig.savefig(out, dpi=DPI)
    plt.close(fig)
    return out


def save_figure(name: str, tables: Tables, out: str | os.PathLike, reps: int = 2000) -> Path:
    """Draw figure ``name`` (a key of :data:`FIGURES`, or a name from :func:`report_figures`) and write it
    to ``out``: PNG at :data:`DPI` or SVG, chosen by the suffix."""
    if name in FIGURES:
        draw = FIGURES[name][0]
        return _save(draw(tables, reps=reps) if name == "aggregates" else draw(tables), out)
    specs = {s.name: s for s in report_figures(tables, True, reps)} if tables is not None else {}
    if name not in specs:
        raise KeyError(f"figure {name!r} is not known; allowed values: {sorted(set(FIGURES) | set(specs))}")
    return specs[name].save(out)


def write_all(tables: Tables, out_dir: str | os.PathLike, fmt: str = "png", reps: int = 2000) -> dict[str, Path]:
    """Every figure as ``<out_dir>/<name>.<fmt>``."""
    return {name: save_figure(name, tables, Path(out_dir) / f"{name}.{fmt}", reps=reps) for name in FIGURES}
