"""The thesis figures (chapters 5 and 6) rebuilt from the tidy tables, plus the niche study
and rliable plots.

Each ``fig_*(tables, out)`` writes one image and returns its path; each has a
``draw_*(tables) -> Figure`` twin the PDF report uses. Curves are the mean over
seeds with one standard deviation shaded, as the thesis drew them, on a common
env-step grid (seeds evaluate at different steps). A panel whose data is
missing says what is missing instead of failing.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from bench.analysis.aggregate import Tables, mean_std_curve, pick_label  # noqa: E402

from bench.analysis.thesis import DP, HUMANOID, QUAD, WALKER, max_return_of  # noqa: E402,F401
COLORS = {"ea": "tab:green", "ppo": "tab:blue", "hybrid": "tab:red", "rnn": "tab:purple", "ffnn": "tab:green"}
GRID_POINTS = 200


# -- helpers ---------------------------------------------------------------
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


def _grid(tables: Tables, run_ids, curve: str = "main") -> np.ndarray:
    c = tables.curves[(tables.curves.run_id.isin(list(run_ids))) & (tables.curves.curve == curve)]
    if c.empty:
        return np.zeros(0)
    hi = c.groupby("run_id")["env_steps"].max().min()  # every seed reaches every plotted point
    lo = c.groupby("run_id")["env_steps"].min().max()
    if hi <= lo:  # the seeds share one step only (or none): one point, not 200 copies of it
        return np.array([float(hi)])
    return np.linspace(float(lo), float(hi), GRID_POINTS)


def _budget_text(runs: pd.DataFrame) -> str:
    b = runs["budget_env_steps"].dropna()
    budget = f"{int(b.max()):,}" if len(b) else "?"
    return f"budget {budget} env steps, {runs['seed'].nunique()} seeds"


def _secondary_axis(ax, tables: Tables, run_ids, tag: str) -> None:
    """A top axis in generations/iterations (median env steps per unit of ``tag``), as the thesis drew."""
    c = tables.curves[(tables.curves.run_id.isin(list(run_ids))) & (tables.curves.curve == "main")]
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
    sec.set_xlabel(f"{tag}s (~{per:,.0f} env steps each)", fontsize=8)
    sec.tick_params(labelsize=7)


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
    ax.plot(grid, m, color=color, label=f"{name} (n={n})", lw=1.4, marker="o" if grid.size == 1 else None)
    ax.fill_between(grid, m - s, m + s, color=color, alpha=0.25, lw=0)
    ax.set_xlabel("env steps")
    ax.set_ylabel("return")
    ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 3))
    if secondary:
        _secondary_axis(ax, tables, runs.run_id, secondary)
    return n


def _new(ncols: int = 1, title: str = "", width: float = 5.2) -> tuple[Figure, list]:
    fig, axes = plt.subplots(1, ncols, figsize=(width * ncols, 3.9), squeeze=False)
    fig.suptitle(title, fontsize=10)
    return fig, list(axes[0])


def _finish(fig: Figure, axes) -> Figure:
    for ax in axes:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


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


# -- the thesis figures -----------------------------------------------------
def draw_5_2(tables: Tables) -> Figure:
    """Fig 5.2: double pendulum, EA (left) and PPO (right), theoretical maximum marked."""
    fig, (a, b) = _new(2, "Fig 5.2 - inverted double pendulum: return over training (mean +/- 1 std over seeds)")
    mr = max_return_of(tables, DP)
    for ax, method, name, sec in ((a, "ea", "EA", "generation"), (b, "ppo", "PPO", "iteration")):
        if _method_panel(ax, tables, DP, method, name, secondary=sec) and mr is not None:
            ax.axhline(mr, color="k", ls="--", lw=0.8, label=f"theoretical max {mr:,.0f}")
    return _finish(fig, (a, b))


def draw_5_4(tables: Tables) -> Figure:
    """Fig 5.4: walker2d EA vs PPO, same architecture, unsmoothed."""
    fig, (ax,) = _new(1, "Fig 5.4 - walker2d: EA vs PPO, same architecture (unsmoothed)", width=7)
    ea, ppo = pick_label(tables.runs, WALKER, "ea", "ffnn") or pick_label(tables.runs, WALKER, "ea"), \
        pick_label(tables.runs, WALKER, "ppo")
    n1 = mean_std_panel(ax, tables, WALKER, ea, "EA", COLORS["ea"])
    n2 = mean_std_panel(ax, tables, WALKER, ppo, "PPO", COLORS["ppo"])
    if n1 == 0 and n2 == 0:
        placeholder(ax, f"no finished EA or PPO runs on {WALKER}")
    else:
        missing = [n for n, k in (("EA", n1), ("PPO", n2)) if k == 0]
        both = pd.concat([_runs(tables, WALKER, ea), _runs(tables, WALKER, ppo)])
        ax.set_title(_budget_text(both) + (f"; missing: {', '.join(missing)}" if missing else ""), fontsize=9)
    return _finish(fig, (ax,))


def _since_handoff(g: pd.DataFrame) -> np.ndarray:
    """A candidate curve's PPO env steps since its hand-off: the ``ppo_steps`` column, else env steps
    minus the curve's first point (records written before the column existed)."""
    if "ppo_steps" in g.columns and g["ppo_steps"].notna().all():
        return g["ppo_steps"].to_numpy(float)
    return (g["env_steps"] - g["env_steps"].iloc[0]).to_numpy(float)


def _candidate_curves(ax, tables: Tables, task: str, smooth: int) -> int:
    """Each hybrid candidate's curve from its hand-off at 0 (one line per candidate per seed); returns the count."""
    label = pick_label(tables.runs, task, "hybrid")
    runs = _runs(tables, task, label)
    cur = tables.curves[tables.curves.run_id.isin(runs.run_id) & tables.curves.curve.str.startswith("candidate-")]
    cands = tables.candidates
    n = 0
    cmap = plt.get_cmap("autumn")
    names = sorted(cur.groupby(["seed", "curve"]).groups)
    kinds = sorted({c for _, c in names}, key=lambda c: int(c.split("-")[-1]) if c.split("-")[-1].isdigit() else 0)
    seeds = sorted({s for s, _ in names})
    styles = ["-", "--", ":", "-."]
    for i, (seed, cname) in enumerate(names):
        g = cur[(cur.seed == seed) & (cur.curve == cname)].sort_values("env_steps")
        niche = ""
        if not cands.empty and "curve" in cands.columns:
            row = cands[(cands.run_id.isin(g.run_id.unique())) & (cands.curve == cname)]
            if len(row) and "niche_id" in row:
                niche = f", niche {int(row.niche_id.iloc[0])}"
        lab = f"hybrid {cname.split('-', 1)[1]}{niche}" + (f" (seed {seed})" if runs.seed.nunique() > 1 else "")
        ax.plot(_since_handoff(g), _smooth(g.return_mean.to_numpy(float), smooth), lw=1.0,
                ls=styles[seeds.index(seed) % len(styles)],
                color=cmap(kinds.index(cname) / max(1, len(kinds) - 1) * 0.85), label=lab)
        n += 1
    return n


def draw_5_5(tables: Tables, smooth: int = 9) -> Figure:
    """Fig 5.5: walker2d PPO mean +/- std against each hybrid candidate's curve (smoothed), on one
    "PPO env steps" axis as the thesis drew it: plain PPO's env steps, each candidate's from its hand-off at 0."""
    fig, (ax,) = _new(1, f"Fig 5.5 - walker2d: PPO vs hybrid candidates (smoothed over {smooth} points)", width=7)
    n_ppo = mean_std_panel(ax, tables, WALKER, pick_label(tables.runs, WALKER, "ppo"), "PPO", "navy", smooth)
    n_c = _candidate_curves(ax, tables, WALKER, smooth)
    if n_ppo == 0 and n_c == 0:
        placeholder(ax, f"no finished PPO or hybrid runs with candidate curves on {WALKER}")
    else:
        ax.set_xlabel("PPO env steps (hybrid candidates: since hand-off)")
        missing = [n for n, k in (("PPO", n_ppo), ("hybrid candidates", n_c)) if k == 0]
        runs = tables.runs[(tables.runs.task == WALKER) & tables.runs.method.isin(["ppo", "hybrid"])]
        ca = tables.candidates
        ea_cost = ""
        if n_c and "ea_steps" in ca.columns and ca.run_id.isin(runs.run_id).any():
            ea = ca[ca.run_id.isin(runs.run_id)].groupby("run_id")["ea_steps"].first()
            ea_cost = f"; hybrid EA phase before hand-off: {ea.mean():,.0f} env steps (mean)"
        ax.set_title(_budget_text(runs) + ea_cost + (f"; missing: {', '.join(missing)}" if missing else ""),
                     fontsize=9)
    return _finish(fig, (ax,))


def draw_5_7(tables: Tables) -> Figure:
    """Fig 5.7: quadruped, EA (left) and PPO (right)."""
    fig, (a, b) = _new(2, "Fig 5.7 - quadruped: return over training (mean +/- 1 std over seeds)")
    _method_panel(a, tables, QUAD, "ea", "EA", secondary="generation")
    _method_panel(b, tables, QUAD, "ppo", "PPO", secondary="iteration")
    return _finish(fig, (a, b))


def draw_5_9(tables: Tables) -> Figure:
    """Fig 5.9: humanoid EA."""
    fig, (ax,) = _new(1, "Fig 5.9 - humanoid: EA return over training", width=7)
    _method_panel(ax, tables, HUMANOID, "ea", "EA", secondary="generation")
    return _finish(fig, (ax,))


def draw_5_10(tables: Tables, smooth: int = 5) -> Figure:
    """Fig 5.10: humanoid PPO vs hybrid (smoothed)."""
    fig, (ax,) = _new(1, f"Fig 5.10 - humanoid: PPO vs hybrid (smoothed over {smooth} points)", width=7)
    n1 = mean_std_panel(ax, tables, HUMANOID, pick_label(tables.runs, HUMANOID, "ppo"), "PPO", COLORS["ppo"], smooth)
    n2 = mean_std_panel(ax, tables, HUMANOID, pick_label(tables.runs, HUMANOID, "hybrid"), "hybrid",
                        COLORS["hybrid"], smooth)
    if n1 == 0 and n2 == 0:
        placeholder(ax, f"no finished PPO or hybrid runs on {HUMANOID}")
    else:
        missing = [n for n, k in (("PPO", n1), ("hybrid", n2)) if k == 0]
        ax.set_title(_budget_text(tables.runs[(tables.runs.task == HUMANOID)
                                              & tables.runs.method.isin(["ppo", "hybrid"])])
                     + (f"; missing: {', '.join(missing)}" if missing else ""), fontsize=9)
    return _finish(fig, (ax,))


def draw_6_2(tables: Tables) -> Figure:
    """Fig 6.2: EA with an RNN vs an FFNN on walker2d."""
    fig, (ax,) = _new(1, "Fig 6.2 - walker2d: EA with RNN vs FFNN", width=7)
    rnn, ff = pick_label(tables.runs, WALKER, "ea", "rnn"), pick_label(tables.runs, WALKER, "ea", "ffnn")
    n1 = mean_std_panel(ax, tables, WALKER, rnn, "EA RNN", COLORS["rnn"], secondary="generation")
    n2 = mean_std_panel(ax, tables, WALKER, ff, "EA FFNN", COLORS["ffnn"])
    if n1 == 0 and n2 == 0:
        placeholder(ax, f"no finished EA runs with policy 'rnn' or 'ffnn' on {WALKER}")
    else:
        missing = [n for n, k in (("RNN", n1), ("FFNN", n2)) if k == 0]
        ax.set_title(_budget_text(pd.concat([_runs(tables, WALKER, rnn), _runs(tables, WALKER, ff)]))
                     + (f"; missing: {', '.join(missing)}" if missing else ""), fontsize=9)
    return _finish(fig, (ax,))


def _niche_task(tables: Tables, task: str | None) -> str | None:
    if task is not None:
        return task
    if tables.niches.empty:
        return None
    tasks = list(tables.niches.task.unique())
    return WALKER if WALKER in tasks else tasks[0]


def draw_niches(tables: Tables, task: str | None = None) -> Figure:
    """Niche study: per-niche best fitness over generations (one EA seed), niche count over
    generations (mean +/- std over seeds), each hybrid candidate's hand-off fitness vs final return."""
    task = _niche_task(tables, task)
    fig, (a, b, c) = _new(3, f"Niche study - {task or 'no task with niche history'}", width=4.4)
    ni = tables.niches[tables.niches.task == task] if task else tables.niches.iloc[0:0]
    if ni.empty or "best" not in ni.columns:
        placeholder(a, "no extras/niches.parquet in finished EA runs")
        placeholder(b, "no extras/niches.parquet in finished EA runs")
    else:
        lab = pick_label(tables.runs, task, "ea") or ni.label.iloc[0]
        sub = ni[ni.label == lab] if (ni.label == lab).any() else ni
        seed = sorted(sub.seed.unique())[0]
        one = sub[sub.seed == seed]
        for nid, g in one.groupby("niche_id"):
            g = g.sort_values("generation")
            a.plot(g.generation, g.best, lw=1, label=f"niche {nid}")
        a.set_xlabel("generation")
        a.set_ylabel("best fitness in niche")
        a.set_title(f"{lab}, seed {seed}: per-niche best", fontsize=9)
        if one.niche_id.nunique() > 8:
            a.legend_ = None
        counts = sub.groupby(["seed", "generation"]).niche_id.nunique().unstack(0)
        m, s = counts.mean(axis=1), counts.std(axis=1, ddof=0)
        b.plot(counts.index, m, color="k", label=f"{lab} (n={counts.shape[1]})")
        b.fill_between(counts.index, m - s, m + s, color="k", alpha=0.2, lw=0)
        b.set_xlabel("generation")
        b.set_ylabel("number of niches")
        b.set_title("niche count (mean +/- 1 std over seeds)", fontsize=9)
    ca = tables.candidates[tables.candidates.task == task] if task else tables.candidates.iloc[0:0]
    need = {"final_return"} & set(ca.columns)
    xcol = "handoff_return" if "handoff_return" in ca.columns else ("ea_fitness" if "ea_fitness" in ca.columns else None)
    if ca.empty or not need or xcol is None:
        placeholder(c, f"no extras/candidates.parquet in finished hybrid runs on {task}")
    else:
        for seed, g in ca.groupby("seed"):
            c.scatter(g[xcol], g.final_return, s=22, label=f"seed {seed}")
            for r in g.itertuples():
                c.annotate(f"n{int(r.niche_id)}", (getattr(r, xcol), r.final_return), fontsize=6)
        c.set_xlabel(f"{xcol.replace('_', ' ')} (EA niche at hand-off)")
        c.set_ylabel("final return after PPO")
        c.set_title("hybrid candidates: hand-off vs final", fontsize=9)
    return _finish(fig, (a, b, c))


# -- rliable plots ------------------------------------------------------------
def draw_aggregates(tables: Tables, reps: int = 2000, seed: int = 0) -> Figure:
    """IQM with 95% CIs across thesis tasks, performance profiles, sample efficiency.

    Every panel weighs tasks equally (:data:`bench.analysis.stats.AGGREGATE_RULE`): the IQM is the
    weighted IQM of :func:`bench.analysis.stats.stratified_aggregate` (each task's seeds share weight
    1/n_tasks), the profile the mean over tasks of each task's fraction above tau, the sample-efficiency
    curve rliable's IQM on equal seeds per task (:func:`bench.analysis.stats.normalized_curve_matrix`)."""
    from bench.analysis import stats

    fig, (a, b, c) = _new(3, "Aggregate statistics over tasks with normalisation (rliable, 95% stratified-bootstrap CIs)",
                          width=4.4)
    norm = stats.load_normalization()
    ok = [t for t in norm if stats.check_normalization(t, norm) is None]
    runs = tables.runs[tables.runs.task.isin(ok)] if not tables.runs.empty else tables.runs
    tasks = sorted(runs.task.unique()) if not runs.empty else []
    labels = sorted(runs.label.unique()) if not runs.empty else []
    scores, notes = stats.final_score_matrix(runs, labels, tasks, norm) if tasks else ({}, [])
    if not scores:
        for ax in (a, b, c):
            placeholder(ax, "no finished runs on tasks with a normalisation entry"
                        + (f" ({'; '.join(notes)})" if notes else ""))
        return _finish(fig, (a, b, c))
    # the IQM and profile panels use every seed of every task with the tasks weighted equally (stratified
    # bootstrap); the sample-efficiency panel needs rliable's equal seed counts per task (noted when cut)
    est, pooled = [], {}
    for lab in scores:
        per = [stats.normalize(runs[(runs.task == t) & (runs.label == lab)].final_return_mean.to_numpy(float), t, norm)
               for t in tasks]
        pooled[lab] = per
        v, lo, hi, n = stats.stratified_aggregate(per, "iqm", reps=reps, seed=seed)
        est.append((f"{lab} (n={n}, {len(per)} tasks)", v, lo, hi))
    y = np.arange(len(est))
    vals = np.array([e[1] for e in est])
    lows, highs = np.array([e[2] for e in est]), np.array([e[3] for e in est])
    a.errorbar(vals, y, xerr=[np.nan_to_num(vals - lows), np.nan_to_num(highs - vals)], fmt="o", capsize=3)
    a.set_yticks(y, [e[0] for e in est])
    a.set_xlabel("IQM of normalised final return (every seed, tasks weighted equally)")
    a.set_title(f"{len(tasks)} tasks, each weighing 1/{len(tasks)}: weighted IQM", fontsize=9)
    allv = np.concatenate([np.concatenate(p) for p in pooled.values()])
    taus = np.linspace(min(-0.1, allv.min()), max(1.2, allv.max()), 60)
    for lab, per in pooled.items():
        prof, band = stats.stratified_profile(per, taus, reps=reps, seed=seed)
        b.plot(taus, prof, label=lab)
        b.fill_between(taus, band[0], band[1], alpha=0.2, lw=0)
    b.set_xlabel(r"normalised score $\tau$")
    b.set_ylabel(r"fraction of runs with score > $\tau$ (mean over tasks)")
    b.set_title("performance profiles (tasks weighted equally)", fontsize=9)
    frac, curves = stats.normalized_curve_matrix(tables, list(scores), tasks, 25, norm)
    if curves:
        iqm, ci = stats.sample_efficiency(curves, reps=max(50, reps // 10), seed=seed)
        for lab in curves:
            c.plot(frac, iqm[lab], label=lab)
            c.fill_between(frac, ci[lab][0], ci[lab][1], alpha=0.2, lw=0)
        c.set_xlabel("fraction of env-step budget")
        c.set_ylabel("IQM normalised return")
        c.set_title("sample efficiency" + (f"; {'; '.join(notes)}" if notes else ""), fontsize=7 if notes else 9)
    else:
        placeholder(c, "no curves on every task")
    return _finish(fig, (a, b, c))


#: name -> (draw function, caption); the report embeds them in this order.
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


def _save(fig: Figure, out: str | os.PathLike) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def save_figure(name: str, tables: Tables, out: str | os.PathLike, reps: int = 2000) -> Path:
    """Draw figure ``name`` (a key of :data:`FIGURES`) and write it to ``out``."""
    if name not in FIGURES:
        raise KeyError(f"figure {name!r} is not known; allowed values: {sorted(FIGURES)}")
    draw = FIGURES[name][0]
    return _save(draw(tables, reps=reps) if name == "aggregates" else draw(tables), out)


def write_all(tables: Tables, out_dir: str | os.PathLike, fmt: str = "png", reps: int = 2000) -> dict[str, Path]:
    """Every figure as ``<out_dir>/<name>.<fmt>``."""
    return {name: save_figure(name, tables, Path(out_dir) / f"{name}.{fmt}", reps=reps) for name in FIGURES}
