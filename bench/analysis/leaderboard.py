"""The leaderboard: one row per method label, per-task IQM of the final return with 95% CIs, the
aggregate IQM of normalised final return, each row's budget and steps used, and a rank.

Per-task columns are in raw return (readable next to the thesis numbers); the
aggregate is over the tasks with a normalisation entry (bench/normalization), every seed
of every task with the tasks weighted equally (:func:`bench.analysis.stats.stratified_aggregate`,
:data:`bench.analysis.stats.AGGREGATE_RULE`: a 10-seed task counts as much as a 3-seed one), so
adding a method moves no other method's numbers. Steps are the env steps the runs trained
(``steps_used``: the fewest over a cell's seeds), not their declared budget; a row with a run
stopped by its wall-clock limit (``stopped_by == "wall_s"``) never counts as having had its
declared budget: it is its own unranked block and every such run is named in the notes. Rows are ranked only against rows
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
from bench.analysis.aggregate import Tables, budget_used, short_stop_text, short_stops

FORMATS = ("md", "csv", "html")
#: Cells with fewer seeds than this are flagged (the thesis averages 5 runs).
FLAG_N = 5
#: The display column of the aggregate (the rule is in its name: :data:`stats.AGGREGATE_RULE`).
AGGREGATE_HEADER = "aggregate IQM (normalised, tasks weighted equally) [95% CI] n"
#: The block of rows with a run stopped by its wall-clock limit before its env-step budget.
SHORT_BLOCK = ("stopped by the wall-clock limit (wall_s) before the env-step budget: trained fewer steps than "
               "declared, not ranked")


def _block_name(ratio: float, budgets: dict[str, float]) -> str:
    """A budget block's heading; ``ratio`` is against the task's common budget (most rows')."""
    per = ", ".join(f"{t.split('/')[-1]} {b:,.0f}" for t, b in budgets.items())
    if ratio == 1.0:
        return f"common budget ({per} env steps per run)"
    kind = "scaled-down" if ratio < 1.0 else "larger"
    return f"{kind} budget, {ratio:g}x the common rows ({per} env steps per run): ranked only among themselves"


def _common_budget(runs: pd.DataFrame, task: str) -> float:
    """The budget most labels have on ``task`` (ties: the largest), the reference of the blocks; labels
    with a run stopped by its wall-clock limit do not count (they did not train that budget)."""
    tr = runs[runs.task == task]
    short = set(short_stops(tr).label)
    if short and not tr.label.isin(short).all():
        tr = tr[~tr.label.isin(short)]
    per_label = pd.to_numeric(tr.groupby("label").budget_env_steps.max(), errors="coerce")
    counts = per_label.value_counts()
    return float(max(counts[counts == counts.max()].index))


def leaderboard_table(tables: Tables, reps: int = stats.DEFAULT_REPS, seed: int = stats.DEFAULT_SEED,
                      norm_version: str = stats.DEFAULT_VERSION) -> tuple[pd.DataFrame, list[str]]:
    """(leaderboard, notes). Columns: ``block, rank, label, method, <task> IQM/lo/hi/n/metric/budget/used/
    short, ..., aggregate_iqm, aggregate_ci_low, aggregate_ci_high, aggregate_n, seeds, tasks, full, short``;
    ``<task> used`` is the fewest env steps a seed of the cell trained (:func:`budget_used`), ``<task> short``
    the number of its runs stopped by the wall-clock limit, ``short`` their total. Blocks by budget (the
    common budget first, then larger, then smaller, then rows with a wall_s stop, never ranked), sorted by
    aggregate IQM within a block. The aggregate weighs tasks equally (:data:`stats.AGGREGATE_RULE`)."""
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
                row[f"{t} metric"], row[f"{t} short"] = "", 0
                continue
            e = stats.interval_estimates({lab: v[:, None]}, ("iqm",), reps=reps, seed=seed).iloc[0]
            lo, hi = (e.ci_low, e.ci_high) if v.size >= 2 else (np.nan, np.nan)
            row[f"{t} IQM"], row[f"{t} lo"], row[f"{t} hi"] = e.value, lo, hi
            row[f"{t} metric"] = stats.metric_name(v.size)
            b = pd.to_numeric(tr.budget_env_steps, errors="coerce")
            if b.nunique() > 1:
                notes.append(f"{lab} on {t}: seeds with different budgets {sorted(b.unique())}")
            row[f"{t} budget"], row[f"{t} used"] = float(b.max()), budget_used(tr)
            row[f"{t} short"] = int(len(short_stops(tr)))
            budgets[t] = float(b.max())
            ratios.add(round(float(b.max()) / full_budget[t], 6))
        row["short"] = int(len(short_stops(lr)))
        row["budget_ratio"] = min(ratios) if len(ratios) == 1 and not row["short"] else np.nan
        row["block"] = SHORT_BLOCK if row["short"] else _block_name(row["budget_ratio"], budgets) \
            if len(ratios) == 1 else \
            "mixed budgets across tasks (" + ", ".join(f"{t.split('/')[-1]} {b:,.0f}" for t, b in budgets.items()) + \
            "): not ranked"
        if row["short"]:
            notes.append(f"{lab}: {row['short']} run(s) stopped by the wall-clock limit before the env-step "
                         f"budget, so the row is not ranked as a {'/'.join(f'{b:,.0f}' for b in budgets.values())}"
                         f"-step row: {short_stop_text(lr)}")
        have = [t for t in agg_tasks if (lr.task == t).any()]
        row["tasks"] = f"{len(have)}/{len(agg_tasks)}"
        row["full"] = bool(agg_tasks) and have == agg_tasks and len(ratios) == 1 and not row["short"]
        if have:
            per = [stats.normalize(lr[lr.task == t]["final_return_mean"].to_numpy(float), t, norm) for t in have]
            v, lo, hi, n = stats.stratified_aggregate(per, "iqm", reps=reps, seed=seed)
            row["aggregate_iqm"], row["aggregate_ci_low"], row["aggregate_ci_high"] = v, lo, hi
            row["aggregate_n"], row["aggregate_metric"] = n, "iqm"  # weighted: the trim cuts weight, never nothing
        else:
            row["aggregate_iqm"] = row["aggregate_ci_low"] = row["aggregate_ci_high"] = np.nan
            row["aggregate_n"], row["aggregate_metric"] = 0, ""
        if have != agg_tasks and agg_tasks:
            notes.append(f"{lab}: aggregate over {len(have)} of {len(agg_tasks)} tasks (missing "
                         f"{[t for t in agg_tasks if t not in have]}), not ranked")
        rows.append(row)
    df = pd.DataFrame(rows)
    df["_order"] = (df["budget_ratio"] != 1.0).astype(int) * 1e9 - df["budget_ratio"].fillna(-1.0) \
        + (df["short"] > 0).astype(int) * 1e10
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


def _fmt_steps(used: float, budget: float, short: int = 0) -> str:
    """``used / budget``; `` (wall_s stop: k)`` when k runs were stopped by the wall-clock limit."""
    if not np.isfinite(budget):
        return "-"
    return f"{used:,.0f} / {budget:,.0f}" + (f" (wall_s stop: {int(short)})" if short else "")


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
        shorts = df[f"{t} short"] if f"{t} short" in df.columns else [0] * len(df)
        out[f"{short} steps used / budget"] = [_fmt_steps(u, b, k) for u, b, k in
                                               zip(df[f"{t} used"], df[f"{t} budget"], shorts)]
    out[AGGREGATE_HEADER] = [
        _fmt_cell(*x, digits=3) for x in zip(df["aggregate_iqm"], df["aggregate_ci_low"], df["aggregate_ci_high"],
                                             df["aggregate_n"], df["aggregate_metric"])]
    return out


LEGEND = (f"n: seeds in the cell; no CI under 2 seeds; '(mean)': fewer than 4 seeds, where the IQM's 25% trim "
          f"removes nothing; '!': fewer than {FLAG_N} seeds. Steps used: the fewest env steps a seed of the cell "
          f"trained (the harness meter), not the declared budget; '(wall_s stop: k)': k runs ended by the "
          f"wall-clock limit before the budget, such rows are never ranked. Rows are ranked only within their "
          f"budget block. Aggregate: {stats.AGGREGATE_RULE}.")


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
    if tables.expected is None and tables.binding:  # every folder read: say so
        notes.append(tables.binding)
    if tables.runs.empty:
        notes.append(f"no finished in-budget runs of the spec under {tables.results_dir}")
    return notes
