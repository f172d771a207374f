"""The leaderboard: one row per method label, per-task IQM of the final return with 95% CIs, the
aggregate IQM of normalised final return, each row's budget and steps used, and a rank.

Per-task columns are in raw return (readable next to the thesis numbers); the
aggregate is over the tasks with a normalisation entry (bench/normalization), pooled
over every seed of every task (:func:`bench.analysis.stats.stratified_aggregate`), so
adding a method moves no other method's numbers. Rows are ranked only against rows
with the same budget on every task: each budget is its own labelled block, named
against the budget most rows have (the scaled-down SB3 baselines get theirs, and
so does a hybrid row given several times PPO's budget for PPO-length candidates). Every cell shows its n; a cell of fewer than
2 seeds has no CI, fewer than :data:`FLAG_N` is flagged ``!``, and an "IQM" over fewer
than 4 seeds is labelled a mean.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from bench.analysis import stats
from bench.analysis.aggregate import Tables

FORMATS = ("md", "csv", "html")
#: Cells with fewer seeds than this are flagged (the thesis averages 5 runs).
FLAG_N = 5


def _block_name(ratio: float, budgets: dict[str, float]) -> str:
    """A budget block's heading; ``ratio`` is against the task's common budget (most rows')."""
    per = ", ".join(f"{t.split('/')[-1]} {b:,.0f}" for t, b in budgets.items())
    if ratio == 1.0:
        return f"common budget ({per} env steps per run)"
    kind = "scaled-down" if ratio < 1.0 else "larger"
    return f"{kind} budget, {ratio:g}x the common rows ({per} env steps per run): ranked only among themselves"


def _common_budget(runs: pd.DataFrame, task: str) -> float:
    """The budget most labels have on ``task`` (ties: the largest), the reference of the blocks."""
    per_label = pd.to_numeric(runs[runs.task == task].groupby("label").budget_env_steps.max(), errors="coerce")
    counts = per_label.value_counts()
    return float(max(counts[counts == counts.max()].index))


def leaderboard_table(tables: Tables, reps: int = stats.DEFAULT_REPS, seed: int = stats.DEFAULT_SEED,
                      norm_version: str = stats.DEFAULT_VERSION) -> tuple[pd.DataFrame, list[str]]:
    """(leaderboard, notes). Columns: ``block, rank, label, method, <task> IQM/lo/hi/n/metric/budget/used,
    ..., aggregate_iqm, aggregate_ci_low, aggregate_ci_high, aggregate_n, seeds, tasks, full``;
    blocks by budget (the common budget first, then larger, then smaller), sorted by aggregate IQM within
    a block."""
    runs = tables.runs
    notes: list[str] = []
    if runs.empty:
        return pd.DataFrame(columns=["block", "rank", "label", "method", "aggregate_iqm", "aggregate_ci_low",
                                     "aggregate_ci_high"]), []
    norm = stats.load_normalization(norm_version)
    tasks = sorted(runs.task.unique())
    agg_tasks = [t for t in tasks if t in norm]
    if len(agg_tasks) < len(tasks):
        notes.append(f"not in the aggregate (no normalization entry in {norm_version}): "
                     f"{[t for t in tasks if t not in norm]}")
    for t in list(agg_tasks):
        problem = stats.check_normalization(t, norm)
        if problem:
            agg_tasks.remove(t)
            notes.append(f"not in the aggregate: {problem}")
    full_budget = {t: _common_budget(runs, t) for t in tasks}
    rows = []
    for lab in sorted(runs.label.unique()):
        lr = runs[runs.label == lab]
        row = {"label": lab, "method": ",".join(sorted(lr.method.unique())), "seeds": int(lr.seed.nunique())}
        ratios, budgets = set(), {}
        for t in tasks:
            tr = lr[lr.task == t].sort_values("seed")
            v = tr["final_return_mean"].to_numpy(float)
            row[f"{t} n"] = int(v.size)
            if v.size == 0:
                for k in ("IQM", "lo", "hi", "budget", "used"):
                    row[f"{t} {k}"] = np.nan
                row[f"{t} metric"] = ""
                continue
            e = stats.interval_estimates({lab: v[:, None]}, ("iqm",), reps=reps, seed=seed).iloc[0]
            lo, hi = (e.ci_low, e.ci_high) if v.size >= 2 else (np.nan, np.nan)
            row[f"{t} IQM"], row[f"{t} lo"], row[f"{t} hi"] = e.value, lo, hi
            row[f"{t} metric"] = stats.metric_name(v.size)
            b = pd.to_numeric(tr.budget_env_steps, errors="coerce")
            if b.nunique() > 1:
                notes.append(f"{lab} on {t}: seeds with different budgets {sorted(b.unique())}")
            row[f"{t} budget"], row[f"{t} used"] = float(b.max()), float(tr.env_steps.max())
            budgets[t] = float(b.max())
            ratios.add(round(float(b.max()) / full_budget[t], 6))
        row["budget_ratio"] = min(ratios) if len(ratios) == 1 else np.nan
        row["block"] = _block_name(row["budget_ratio"], budgets) if len(ratios) == 1 else \
            "mixed budgets across tasks (" + ", ".join(f"{t.split('/')[-1]} {b:,.0f}" for t, b in budgets.items()) + \
            "): not ranked"
        have = [t for t in agg_tasks if (lr.task == t).any()]
        row["tasks"] = f"{len(have)}/{len(agg_tasks)}"
        row["full"] = bool(agg_tasks) and have == agg_tasks and len(ratios) == 1
        if have:
            per = [stats.normalize(lr[lr.task == t]["final_return_mean"].to_numpy(float), t, norm) for t in have]
            v, lo, hi, n = stats.stratified_aggregate(per, "iqm", reps=reps, seed=seed)
            row["aggregate_iqm"], row["aggregate_ci_low"], row["aggregate_ci_high"] = v, lo, hi
            row["aggregate_n"], row["aggregate_metric"] = n, stats.metric_name(n)
        else:
            row["aggregate_iqm"] = row["aggregate_ci_low"] = row["aggregate_ci_high"] = np.nan
            row["aggregate_n"], row["aggregate_metric"] = 0, ""
        if have != agg_tasks and agg_tasks:
            notes.append(f"{lab}: aggregate over {len(have)} of {len(agg_tasks)} tasks (missing "
                         f"{[t for t in agg_tasks if t not in have]}), not ranked")
        rows.append(row)
    df = pd.DataFrame(rows)
    df["_order"] = (df["budget_ratio"] != 1.0).astype(int) * 1e9 - df["budget_ratio"].fillna(-1.0)
    df = df.sort_values(["_order", "block", "full", "aggregate_iqm"], ascending=[True, True, False, False],
                        na_position="last").drop(columns="_order")
    ranked = df["aggregate_iqm"].where(df["full"])
    df.insert(0, "rank", ranked.groupby(df["block"]).rank(ascending=False, method="min").astype("Int64"))
    df.insert(0, "block", df.pop("block"))
    return df.reset_index(drop=True), notes


def _fmt_cell(v: float, lo: float, hi: float, n: int, metric: str, digits: int = 1) -> str:
    """``value [low, high] n=k``; no CI under 2 seeds, ``(mean)`` under 4, ``!`` under FLAG_N."""
    if not np.isfinite(v):
        return "-"
    s = f"{v:.{digits}f}" + (f" [{lo:.{digits}f}, {hi:.{digits}f}]" if np.isfinite(lo) else "")
    s += f" n={n}" + (" (mean)" if metric == "mean" else "") + (" !" if n < FLAG_N else "")
    return s


def _fmt_steps(used: float, budget: float) -> str:
    return "-" if not np.isfinite(budget) else f"{used:,.0f} / {budget:,.0f}"


def display_table(df: pd.DataFrame) -> pd.DataFrame:
    """The leaderboard with estimate, CI and n joined into one cell, and steps used / budget per task."""
    if df.empty:
        return df
    tasks = [c[:-4] for c in df.columns if c.endswith(" IQM")]
    out = pd.DataFrame({"block": df["block"], "rank": [("-" if pd.isna(r) else int(r)) for r in df["rank"]],
                        "label": df["label"], "method": df["method"], "seeds": df["seeds"], "tasks": df["tasks"]})
    for t in tasks:
        short = t.split("/")[-1]
        out[f"{short} IQM [95% CI] n"] = [_fmt_cell(*x) for x in zip(df[f"{t} IQM"], df[f"{t} lo"], df[f"{t} hi"],
                                                                     df[f"{t} n"], df[f"{t} metric"])]
        out[f"{short} steps used / budget"] = [_fmt_steps(u, b) for u, b in zip(df[f"{t} used"], df[f"{t} budget"])]
    out["aggregate IQM (normalised) [95% CI] n"] = [
        _fmt_cell(*x, digits=3) for x in zip(df["aggregate_iqm"], df["aggregate_ci_low"], df["aggregate_ci_high"],
                                             df["aggregate_n"], df["aggregate_metric"])]
    return out


LEGEND = (f"n: seeds in the cell; no CI under 2 seeds; '(mean)': fewer than 4 seeds, where the IQM's 25% trim "
          f"removes nothing; '!': fewer than {FLAG_N} seeds. Rows are ranked only within their budget block.")


def render(df: pd.DataFrame, fmt: str, notes: list[str] | None = None) -> str:
    """The leaderboard as Markdown (one table per budget block), CSV (raw numbers) or HTML."""
    if fmt not in FORMATS:
        raise ValueError(f"--format {fmt!r} is not allowed; allowed values: {list(FORMATS)}")
    if fmt == "csv":
        return df.to_csv(index=False)
    disp = display_table(df)
    notes = [LEGEND] + list(notes or [])
    if fmt == "html":
        body = "".join(f"<h3>{b}</h3>\n" + g.drop(columns="block").to_html(index=False, border=0)
                       for b, g in disp.groupby("block", sort=False)) if not disp.empty else "<p>no finished runs</p>"
        return body + "".join(f"<p><em>{n}</em></p>\n" for n in notes)
    if disp.empty:
        return "_no finished in-budget runs_\n" + "".join(f"\n_{n}_" for n in notes[1:]) + "\n"
    lines: list[str] = []
    for b, g in disp.groupby("block", sort=False):
        g = g.drop(columns="block")
        cols = list(g.columns)
        lines += [f"### {b}", "", "| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
        lines += ["| " + " | ".join(str(v) for v in r) + " |" for r in g.itertuples(index=False)] + [""]
    return "\n".join(lines) + "".join(f"\n_{n}_" for n in notes) + "\n"


def excluded_notes(tables: Tables) -> list[str]:
    """Notes naming every run of the spec left out (unfinished, failed, corrupt, over budget) and
    every folder not in the current spec."""
    notes = []
    if not tables.excluded.empty:
        notes.append(f"{len(tables.excluded)} run(s) of the spec not scored: "
                     + "; ".join(f"{r.run_id} ({r.task} {r.label} seed {r.seed}: {r.reason})"
                                 for r in tables.excluded.itertuples()))
    if not tables.stale.empty:
        notes.append(f"{len(tables.stale)} run folder(s) not in the current spec, never pooled: "
                     + ", ".join(tables.stale.run_id))
    return notes


def all_notes(tables: Tables, notes: list[str]) -> list[str]:
    """The notes ``locobench leaderboard`` prints under the table: the table's own, every run left
    out, and an empty spec said as such."""
    notes = list(notes) + excluded_notes(tables)
    if tables.runs.empty:
        notes.append(f"no finished in-budget runs of the spec under {tables.results_dir}")
    return notes
