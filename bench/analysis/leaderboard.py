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

Besides the final return at each row's own budget, every task ranks all its rows at a matched budget
read from their learning curves (:data:`MATCHED_RULE`; the ``<task> matched_*`` columns of
:func:`leaderboard_table`, one table per task from :func:`task_tables` / :func:`per_task`), so rows of
different budgets (the EA at 8M and PPO at 20M env steps) are set side by side at the budget both trained.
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


#: The matched-budget rule (the ``<task> matched_*`` columns, :func:`task_tables`).
MATCHED_RULE = ("Matched budget (per task): the largest env-step count every compared row reached, i.e. the fewest "
                "env steps any compared run trained (its steps_used, never past its own budget). Each run is read "
                "there at its last evaluation at or before that step (no interpolation: the score is that of a "
                "policy trained within the matched budget, never one trained past it). Rows are ranked by the IQM "
                "of those per-seed scores (ties share a rank); 'CI overlaps the leader's' marks a row whose 95% "
                "bootstrap CI overlaps the leader's, i.e. not shown to be behind it. Rows with a run stopped by "
                "its wall-clock limit (wall_s) neither set the matched budget nor are ranked.")
#: The column of the final return at each row's own budget in the per-task tables.
FINAL_HEADER = "final @ own budget: IQM [95% CI] n"
#: :func:`per_task` columns, in order (see its docstring).
TASK_COLUMNS = ["rank", "label", "method", "seeds", "final_iqm", "final_lo", "final_hi", "final_n", "final_metric",
                "budget", "used", "short", "block", "block_rank", "matched_steps", "matched_iqm", "matched_lo",
                "matched_hi", "matched_n", "matched_metric", "vs_leader"]
_MATCHED = ("steps", "iqm", "lo", "hi", "n", "metric", "rank", "vs_leader")
LEADER, OVERLAP, BEHIND = "leader", "CI overlaps the leader's", "behind the leader (CIs disjoint)"
NO_CI, WALL_S = "no CI (fewer than 2 seeds)", "not ranked: a run stopped by wall_s"


def steps_text(steps: float) -> str:
    """A step count for a heading: ``8.0M``, ``40k``, else exact with thousands separators."""
    if not np.isfinite(steps):
        return "-"
    if steps >= 1e6 and steps % 1e5 == 0:
        return f"{steps / 1e6:.1f}M"
    if steps >= 1e3 and steps % 1e3 == 0:
        return f"{steps / 1e3:g}k"
    return f"{steps:,.0f}"


def matched_header(steps: float) -> str:
    """The matched-budget column's heading, e.g. ``@ matched 8.0M env steps: IQM [95% CI] n``."""
    return f"@ matched {steps_text(steps)} env steps: IQM [95% CI] n"


def _reach(runs: pd.DataFrame) -> float:
    """The env steps every run of ``runs`` trained: the fewest of ``steps_used`` (capped at each run's budget)."""
    used = pd.to_numeric(runs["steps_used"], errors="coerce").to_numpy(float)
    cap = pd.to_numeric(runs["budget_env_steps"], errors="coerce").to_numpy(float)
    return float(np.nanmin(np.fmin(used, cap))) if len(runs) else float("nan")


def _value_at(curve: pd.DataFrame, steps: float) -> float:
    """The run's ``main`` curve at ``steps``: its last evaluation at or before it (NaN if none)."""
    g = curve[(curve["curve"] == "main") & (pd.to_numeric(curve["env_steps"]) <= steps)]
    if g.empty:
        return float("nan")
    return float(g.sort_values("env_steps", kind="stable")["return_mean"].iloc[-1])


def _iqm_ci(v: np.ndarray, label: str, reps: int, seed: int) -> tuple[float, float, float]:
    e = stats.interval_estimates({label: v[:, None]}, ("iqm",), reps=reps, seed=seed).iloc[0]
    return (e.value, e.ci_low, e.ci_high) if v.size >= 2 else (e.value, np.nan, np.nan)


def matched_budget(tables: Tables, task: str) -> float:
    """The matched budget of ``task`` (:data:`MATCHED_RULE`): the fewest env steps a run of a compared row
    trained (its ``steps_used``, capped at its budget); rows with a wall_s stop are not compared. NaN for none."""
    tr = tables.runs[tables.runs.task == task]
    short = set(short_stops(tr).label)
    tr = tr[~tr.label.isin(short)]
    return _reach(tr) if len(tr) else float("nan")


def _matched(tables: Tables, task: str, reps: int, seed: int) -> dict[str, dict]:
    """label -> the ``matched_*`` values of ``task`` (:data:`_MATCHED`)."""
    runs, curves = tables.runs[tables.runs.task == task], tables.curves
    m = matched_budget(tables, task)
    short = set(short_stops(runs).label)
    by_run = dict(tuple(curves[curves.run_id.isin(set(runs.run_id))].groupby("run_id", sort=False)))
    out: dict[str, dict] = {}
    for lab, g in runs.groupby("label", sort=True):
        g = g.sort_values("seed")
        vals = np.array([_value_at(by_run[rid], m) if rid in by_run else np.nan for rid in g.run_id]) \
            if np.isfinite(m) and _reach(g) >= m else np.zeros(0)
        vals = vals[np.isfinite(vals)]
        r = {"steps": m, "n": int(vals.size), "metric": stats.metric_name(vals.size) if vals.size else "",
             "rank": pd.NA, "vs_leader": WALL_S if lab in short else ""}
        r["iqm"], r["lo"], r["hi"] = _iqm_ci(vals, lab, reps, seed) if vals.size else (np.nan,) * 3
        out[lab] = r
    ranked = {lab: r for lab, r in out.items() if lab not in short and np.isfinite(r["iqm"])}
    if ranked:
        iqm = pd.Series({lab: r["iqm"] for lab, r in ranked.items()})
        ranks = iqm.rank(ascending=False, method="min").astype(int)
        lead = ranked[iqm.idxmax()]
        for lab, r in ranked.items():
            r["rank"] = int(ranks[lab])
            if r["rank"] == 1:
                r["vs_leader"] = LEADER
            elif not (np.isfinite(r["lo"]) and np.isfinite(lead["lo"])):
                r["vs_leader"] = NO_CI
            else:
                r["vs_leader"] = OVERLAP if r["hi"] >= lead["lo"] and r["lo"] <= lead["hi"] else BEHIND
    return out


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


#: Sort-key offsets of the budget blocks (:func:`_order_blocks`): larger than any budget ratio, so rows
#: sort first by kind (the common budget, then other budgets, then rows with a wall_s stop) and only
#: then by ratio (larger budgets before smaller).
_OTHER_BUDGET_KEY = 1e9
_SHORT_STOP_KEY = 1e10


def leaderboard_table(tables: Tables, reps: int = stats.DEFAULT_REPS, seed: int = stats.DEFAULT_SEED,
                      norm_version: str = stats.DEFAULT_VERSION) -> tuple[pd.DataFrame, list[str]]:
    """(leaderboard, notes). Columns: ``block, rank, label, method, <task> IQM/lo/hi/n/metric/budget/used/
    short, ..., aggregate_iqm, aggregate_ci_low, aggregate_ci_high, aggregate_n, seeds, tasks, full, short``,
    then per task the matched-budget columns ``<task> matched_steps/matched_iqm/matched_lo/matched_hi/
    matched_n/matched_metric/matched_rank`` and ``<task> vs_leader`` (:data:`MATCHED_RULE`; :func:`per_task`
    reshapes them into one table per task); ``rank`` is the aggregate's rank within the budget block;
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
    agg_tasks = _aggregate_tasks(tasks, norm, norm_version, notes)
    full_budget = {t: _common_budget(runs, t) for t in tasks}
    rows = []
    for lab in sorted(runs.label.unique()):
        lr = runs[runs.label == lab]
        row = {"label": lab, "method": ",".join(sorted(lr.method.unique())), "seeds": int(lr.seed.nunique())}
        ratios, budgets = _task_cells(row, lr, tasks, full_budget, reps, seed, notes)
        _set_block(row, lr, ratios, budgets, notes)
        _set_aggregate(row, lr, agg_tasks, len(ratios) == 1, norm, reps, seed, notes)
        rows.append(row)
    _add_matched(rows, tables, tasks, reps, seed)
    return _order_blocks(pd.DataFrame(rows)), notes


def _aggregate_tasks(tasks: list[str], norm: dict, norm_version: str, notes: list[str]) -> list[str]:
    """The tasks that enter the aggregate: those with a valid normalization entry (the others noted)."""
    agg_tasks = [t for t in tasks if t in norm]
    if len(agg_tasks) < len(tasks):
        notes.append(f"not in the aggregate (no normalization entry in {norm_version}): "
                     f"{[t for t in tasks if t not in norm]}")
    for t in list(agg_tasks):
        problem = stats.check_normalization(t, norm)
        if problem:
            agg_tasks.remove(t)
            notes.append(f"not in the aggregate: {problem}")
    return agg_tasks


def _task_cells(row: dict, lr: pd.DataFrame, tasks: list[str], full_budget: dict[str, float], reps: int,
                seed: int, notes: list[str]) -> tuple[set[float], dict[str, float]]:
    """Fill ``row``'s per-task columns (final-return IQM and CI, budget, used, short) for label runs ``lr``;
    returns the budget ratios against each task's common budget and the budget per task."""
    lab = row["label"]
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
    return ratios, budgets


def _set_block(row: dict, lr: pd.DataFrame, ratios: set[float], budgets: dict[str, float],
               notes: list[str]) -> None:
    """``row``'s ``short``, ``budget_ratio`` and ``block``: its budget block, or why it is not ranked."""
    row["short"] = int(len(short_stops(lr)))
    row["budget_ratio"] = min(ratios) if len(ratios) == 1 and not row["short"] else np.nan
    row["block"] = SHORT_BLOCK if row["short"] else _block_name(row["budget_ratio"], budgets) \
        if len(ratios) == 1 else \
        "mixed budgets across tasks (" + ", ".join(f"{t.split('/')[-1]} {b:,.0f}" for t, b in budgets.items()) + \
        "): not ranked"
    if row["short"]:
        notes.append(f"{row['label']}: {row['short']} run(s) stopped by the wall-clock limit before the env-step "
                     f"budget, so the row is not ranked as a {'/'.join(f'{b:,.0f}' for b in budgets.values())}"
                     f"-step row: {short_stop_text(lr)}")


def _set_aggregate(row: dict, lr: pd.DataFrame, agg_tasks: list[str], one_budget: bool, norm: dict, reps: int,
                   seed: int, notes: list[str]) -> None:
    """``row``'s ``tasks``, ``full`` and normalized aggregate columns over the aggregate tasks it has."""
    lab = row["label"]
    have = [t for t in agg_tasks if (lr.task == t).any()]
    row["tasks"] = f"{len(have)}/{len(agg_tasks)}"
    row["full"] = bool(agg_tasks) and have == agg_tasks and one_budget and not row["short"]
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


def _add_matched(rows: list[dict], tables: Tables, tasks: list[str], reps: int, seed: int) -> None:
    """Each row's matched-budget columns per task (:func:`_matched`; empty where the label has none)."""
    for t in tasks:
        mt = _matched(tables, t, reps, seed)
        for row in rows:
            r = mt.get(row["label"], {"steps": np.nan, "iqm": np.nan, "lo": np.nan, "hi": np.nan, "n": 0,
                                      "metric": "", "rank": pd.NA, "vs_leader": ""})
            for k in _MATCHED:
                row[f"{t} {'' if k == 'vs_leader' else 'matched_'}{k}"] = r[k]


def _order_blocks(df: pd.DataFrame) -> pd.DataFrame:
    """Sort rows into budget blocks (common, larger, smaller, wall_s stops), by aggregate IQM within a
    block, and rank the full rows of each block; ``block`` and ``rank`` become the first columns."""
    df["_order"] = (df["budget_ratio"] != 1.0).astype(int) * _OTHER_BUDGET_KEY - df["budget_ratio"].fillna(-1.0) \
        + (df["short"] > 0).astype(int) * _SHORT_STOP_KEY
    df = df.sort_values(["_order", "block", "full", "aggregate_iqm"], ascending=[True, True, False, False],
                        na_position="last").drop(columns="_order")
    ranked = df["aggregate_iqm"].where(df["full"])
    df.insert(0, "rank", ranked.groupby(df["block"]).rank(ascending=False, method="min").astype("Int64"))
    df.insert(0, "block", df.pop("block"))
    return df.reset_index(drop=True)


def per_task(board: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """One table per task from a :func:`leaderboard_table` result, rows ranked at the task's matched budget
    (:data:`MATCHED_RULE`), unranked rows last. Columns (:data:`TASK_COLUMNS`):

    - ``rank``: rank at the matched budget (Int64; NA: not ranked, e.g. a wall_s stop);
    - ``label``, ``method``, ``seeds``;
    - ``final_iqm, final_lo, final_hi, final_n, final_metric``: the final return at the row's own budget
      (IQM, 95% CI, seeds, "iqm" or "mean" under 4 seeds), heading :data:`FINAL_HEADER`;
    - ``budget``, ``used``, ``short``: the row's env-step budget, the fewest env steps a seed trained, the
      number of its runs stopped by wall_s;
    - ``block``, ``block_rank``: the row's budget block and its rank there (by the aggregate, as in the
      leaderboard's blocks);
    - ``matched_steps``: the matched budget (one number per task; heading :func:`matched_header`);
    - ``matched_iqm, matched_lo, matched_hi, matched_n, matched_metric``: each seed's return at the matched
      budget, IQM with 95% CI;
    - ``vs_leader``: :data:`LEADER`, :data:`OVERLAP`, :data:`BEHIND`, :data:`NO_CI` or :data:`WALL_S`.
    """
    out: dict[str, pd.DataFrame] = {}
    if board.empty:
        return out
    tasks = [c[:-4] for c in board.columns if c.endswith(" IQM")]
    for t in tasks:
        if f"{t} matched_steps" not in board.columns:
            continue
        b = board[board[f"{t} n"] > 0]
        d = pd.DataFrame({
            "rank": pd.array(b[f"{t} matched_rank"], dtype="Int64"), "label": b["label"], "method": b["method"],
            "seeds": b[f"{t} n"].astype(int), "final_iqm": b[f"{t} IQM"], "final_lo": b[f"{t} lo"],
            "final_hi": b[f"{t} hi"], "final_n": b[f"{t} n"].astype(int), "final_metric": b[f"{t} metric"],
            "budget": b[f"{t} budget"], "used": b[f"{t} used"], "short": b[f"{t} short"].astype(int),
            "block": b["block"], "block_rank": pd.array(b["rank"], dtype="Int64"),
            "matched_steps": b[f"{t} matched_steps"].astype(float), "matched_iqm": b[f"{t} matched_iqm"],
            "matched_lo": b[f"{t} matched_lo"], "matched_hi": b[f"{t} matched_hi"],
            "matched_n": b[f"{t} matched_n"].astype(int), "matched_metric": b[f"{t} matched_metric"],
            "vs_leader": b[f"{t} vs_leader"]}, columns=TASK_COLUMNS)
        d = d.sort_values(["rank", "matched_iqm", "label"], ascending=[True, False, True], na_position="last")
        out[t] = d.reset_index(drop=True)
    return out


def task_tables(tables: Tables, reps: int = stats.DEFAULT_REPS, seed: int = stats.DEFAULT_SEED,
                norm_version: str = stats.DEFAULT_VERSION) -> dict[str, pd.DataFrame]:
    """task -> its table: every row of the task with its final return at its own budget and its rank at
    the task's matched budget (:data:`MATCHED_RULE`); columns in :func:`per_task`. The numbers are
    :func:`leaderboard_table`'s (``per_task(leaderboard_table(tables)[0])``)."""
    return per_task(leaderboard_table(tables, reps=reps, seed=seed, norm_version=norm_version)[0])


def display_task_table(t: pd.DataFrame) -> pd.DataFrame:
    """A :func:`per_task` table for reading: estimate, CI and n in one cell per budget, both labelled."""
    m = float(t["matched_steps"].dropna().iloc[0]) if t["matched_steps"].notna().any() else float("nan")
    return pd.DataFrame({
        "rank @ matched": [("-" if pd.isna(r) else int(r)) for r in t["rank"]],
        "label": t["label"], "method": t["method"],
        FINAL_HEADER: [_fmt_cell(*x) for x in zip(t.final_iqm, t.final_lo, t.final_hi, t.final_n, t.final_metric)],
        "steps used / budget": [_fmt_steps(u, b, k) for u, b, k in zip(t.used, t.budget, t["short"])],
        matched_header(m): [_fmt_cell(*x) for x in zip(t.matched_iqm, t.matched_lo, t.matched_hi, t.matched_n,
                                                       t.matched_metric)],
        "vs leader @ matched": t["vs_leader"].fillna(""),
    })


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
          f"wall-clock limit before the budget, such rows are never ranked. In the budget blocks rows are ranked "
          f"(by the aggregate) only within their block; the per-task tables rank every row of a task at its "
          f"matched budget. Aggregate: {stats.AGGREGATE_RULE}.")


def _task_heading(task: str, t: pd.DataFrame) -> str:
    m = float(t["matched_steps"].dropna().iloc[0]) if t["matched_steps"].notna().any() else float("nan")
    return f"{task}: final @ own budget, ranked @ matched {steps_text(m)} env steps"


def _md_table(heading: str, g: pd.DataFrame) -> list[str]:
    cols = list(g.columns)
    return ([f"### {heading}", "", "| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
            + ["| " + " | ".join(str(v) for v in r) + " |" for r in g.itertuples(index=False)] + [""])


_CSS = """
body { font: 14px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; color: #1d232a; margin: 2em auto;
       max-width: 100em; padding: 0 1.5em; }
h1 { font-size: 1.5em; margin-bottom: .2em; } h2 { font-size: 1.2em; margin-top: 2em; border-bottom: 1px solid #d0d7de; }
h3 { font-size: 1.02em; margin: 1.4em 0 .4em; }
.wrap { overflow-x: auto; }
table { border-collapse: collapse; margin: .3em 0 1em; font-variant-numeric: tabular-nums; }
th, td { padding: .3em .7em; border-bottom: 1px solid #e3e7eb; text-align: left; vertical-align: top; }
th { background: #f3f5f7; cursor: pointer; user-select: none; min-width: 4em; max-width: 16em; }
td { white-space: nowrap; } td.vs { white-space: normal; min-width: 9em; }
th:hover { background: #e6ebf0; } th.asc::after { content: " \\25B2"; } th.desc::after { content: " \\25BC"; }
tbody tr:nth-child(even) { background: #fafbfc; } tbody tr:hover { background: #eef4fb; }
td.leader { color: #116329; font-weight: 600; } td.overlap { color: #9a6700; } td.unranked { color: #6e7781; }
.notes { color: #57606a; font-size: .9em; } .notes p { margin: .4em 0; }
"""

_JS = """
document.querySelectorAll("table.sortable").forEach(function (table) {
  table.querySelectorAll("th").forEach(function (th, col) {
    th.addEventListener("click", function () {
      var asc = !th.classList.contains("asc");
      table.querySelectorAll("th").forEach(function (h) { h.classList.remove("asc", "desc"); });
      th.classList.add(asc ? "asc" : "desc");
      var key = function (tr) {
        var s = tr.children[col].textContent.trim(), x = parseFloat(s.replace(/,/g, ""));
        return isNaN(x) ? s : x;
      };
      var body = table.tBodies[0], rows = Array.prototype.slice.call(body.rows);
      rows.sort(function (a, b) {
        var x = key(a), y = key(b), nx = typeof x === "number", ny = typeof y === "number";
        if (nx !== ny) { return nx ? -1 : 1; }          /* numbers first, "-" last either way */
        var c = nx ? x - y : String(x).localeCompare(String(y));
        return asc ? c : -c;
      });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
});
"""


def _html_table(g: pd.DataFrame) -> str:
    from html import escape

    head = "".join(f"<th>{escape(str(c))}</th>" for c in g.columns)
    body = []
    for r in g.itertuples(index=False):
        cells = []
        for c, v in zip(g.columns, r):
            cls = ""
            if c == "vs leader @ matched":
                cls = "vs " + {LEADER: "leader", OVERLAP: "overlap"}.get(v, "unranked" if str(v).startswith("not")
                                                                          else "")
            cells.append(f'<td class="{cls.strip()}">{escape(str(v))}</td>' if cls else f"<td>{escape(str(v))}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return (f'<div class="wrap"><table class="sortable"><thead><tr>{head}</tr></thead>\n<tbody>\n'
            + "\n".join(body) + "\n</tbody></table></div>\n")


def _html_page(disp: pd.DataFrame, tasks: dict[str, pd.DataFrame], notes: list[str], title: str) -> str:
    from html import escape

    parts = [f"<h1>{escape(title)}</h1>",
             ("<p>Per task: every row's final return at its own budget and its rank at the matched budget. "
              "Click a column heading to sort.</p>")]
    if disp.empty:
        parts.append("<p>No finished in-budget runs: nothing to rank.</p>")
    if tasks:
        parts.append("<h2>Per task: final @ own budget and ranked @ matched budget</h2>")
        for task, t in tasks.items():
            parts.append(f"<h3>{escape(_task_heading(task, t))}</h3>\n" + _html_table(display_task_table(t)))
    if not disp.empty:
        parts.append("<h2>Aggregate, ranked within each budget block</h2>")
        for b, g in disp.groupby("block", sort=False):
            parts.append(f"<h3>{escape(b)}</h3>\n" + _html_table(g.drop(columns="block")))
    parts.append('<div class="notes">' + "".join(f"<p>{escape(n)}</p>\n" for n in notes) + "</div>")
    return (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">\n<title>{escape(title)}</title>\n'
            f"<style>{_CSS}</style>\n</head>\n<body>\n" + "\n".join(parts)
            + f"\n<script>{_JS}</script>\n</body>\n</html>\n")


def render(df: pd.DataFrame, fmt: str, notes: list[str] | None = None, title: str = "locobench leaderboard") -> str:
    """The leaderboard as Markdown (one table per budget block, then one per task: final @ own budget and
    ranked @ matched budget), CSV (raw numbers, the matched-budget columns included) or HTML (a standalone
    page: inline CSS, the same tables, sortable by a few lines of inline JavaScript; ``title`` its heading)."""
    if fmt not in FORMATS:
        raise ValueError(f"--format {fmt!r} is not allowed; allowed values: {list(FORMATS)}")
    if fmt == "csv":
        return df.to_csv(index=False)
    disp = display_table(df)
    tasks = per_task(df)
    notes = [LEGEND] + ([MATCHED_RULE] if tasks else []) + list(notes or [])
    if fmt == "html":
        return _html_page(disp, tasks, notes if not disp.empty else notes[1:], title)
    if disp.empty:
        return "_no finished in-budget runs_\n" + "".join(f"\n_{n}_" for n in notes[1:]) + "\n"
    lines: list[str] = []
    for b, g in disp.groupby("block", sort=False):
        lines += _md_table(b, g.drop(columns="block"))
    for task, t in tasks.items():
        lines += _md_table(_task_heading(task, t), display_task_table(t))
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
