"""``locobench leaderboard EXP --profile P``: one row per method label, per-task IQM of the
final return with 95% CIs, the aggregate IQM of normalised final return and a rank.

Per-task columns are in raw return (readable next to the thesis numbers); the
aggregate is over the tasks with a normalisation entry (bench/normalization),
so adding a method moves no other method's numbers.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from bench.analysis import stats
from bench.analysis.aggregate import (
    Tables,
    load_tables,
    resolve_experiment,
    results_dir,
)

FORMATS = ("md", "csv", "html")


def leaderboard_table(tables: Tables, reps: int = stats.DEFAULT_REPS, seed: int = stats.DEFAULT_SEED,
                      norm_version: str = stats.DEFAULT_VERSION) -> tuple[pd.DataFrame, list[str]]:
    """(leaderboard, notes). Columns: ``rank, label, method, <task> IQM, <task> CI, ..., aggregate IQM,
    aggregate CI, seeds``; sorted by aggregate IQM (best first)."""
    runs = tables.runs
    notes: list[str] = []
    if runs.empty:
        return pd.DataFrame(columns=["rank", "label", "method", "aggregate_iqm", "aggregate_ci_low",
                                     "aggregate_ci_high"]), ["no finished runs"]
    norm = stats.load_normalization(norm_version)
    tasks = sorted(runs.task.unique())
    agg_tasks = [t for t in tasks if t in norm]
    if len(agg_tasks) < len(tasks):
        notes.append(f"not in the aggregate (no normalization entry in {norm_version}): "
                     f"{[t for t in tasks if t not in norm]}")
    rows = []
    for lab in sorted(runs.label.unique()):
        lr = runs[runs.label == lab]
        row = {"label": lab, "method": ",".join(sorted(lr.method.unique())), "seeds": int(lr.seed.nunique())}
        for t in tasks:
            v = lr[lr.task == t].sort_values("seed")["final_return_mean"].to_numpy(float)
            if v.size == 0:
                row[f"{t} IQM"], row[f"{t} lo"], row[f"{t} hi"] = np.nan, np.nan, np.nan
                continue
            e = stats.interval_estimates({lab: v[:, None]}, ("iqm",), reps=reps, seed=seed).iloc[0]
            row[f"{t} IQM"], row[f"{t} lo"], row[f"{t} hi"] = e.value, e.ci_low, e.ci_high
        have = [t for t in agg_tasks if (lr.task == t).any()]
        row["tasks"] = f"{len(have)}/{len(agg_tasks)}"
        row["full"] = bool(agg_tasks) and have == agg_tasks
        if have:
            scores, n = stats.final_score_matrix(lr, [lab], have, norm)
            notes += n
            e = stats.interval_estimates(scores, ("iqm",), reps=reps, seed=seed).iloc[0]
            row["aggregate_iqm"], row["aggregate_ci_low"], row["aggregate_ci_high"] = e.value, e.ci_low, e.ci_high
        else:
            row["aggregate_iqm"] = row["aggregate_ci_low"] = row["aggregate_ci_high"] = np.nan
        if not row["full"] and agg_tasks:
            notes.append(f"{lab}: aggregate over {len(have)} of {len(agg_tasks)} tasks (missing "
                         f"{[t for t in agg_tasks if t not in have]}), not ranked")
        rows.append(row)
    df = pd.DataFrame(rows)
    df = df.sort_values(["full", "aggregate_iqm"], ascending=[False, False], na_position="last")
    ranked = df["aggregate_iqm"].where(df["full"])
    df.insert(0, "rank", ranked.rank(ascending=False, method="min").astype("Int64"))
    return df.reset_index(drop=True), notes


def _fmt_ci(v: float, lo: float, hi: float, digits: int = 1) -> str:
    if not np.isfinite(v):
        return "-"
    return f"{v:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def display_table(df: pd.DataFrame) -> pd.DataFrame:
    """The leaderboard with each estimate and CI joined into one ``value [low, high]`` cell."""
    if df.empty:
        return df
    tasks = [c[:-4] for c in df.columns if c.endswith(" IQM")]
    out = pd.DataFrame({"rank": [("-" if pd.isna(r) else int(r)) for r in df["rank"]], "label": df["label"],
                        "method": df["method"], "seeds": df["seeds"], "tasks": df["tasks"]})
    for t in tasks:
        out[f"{t.split('/')[-1]} IQM [95% CI]"] = [_fmt_ci(*x) for x in zip(df[f"{t} IQM"], df[f"{t} lo"], df[f"{t} hi"])]
    out["aggregate IQM (normalised) [95% CI]"] = [
        _fmt_ci(*x, digits=3) for x in zip(df["aggregate_iqm"], df["aggregate_ci_low"], df["aggregate_ci_high"])]
    return out


def render(df: pd.DataFrame, fmt: str, notes: list[str] | None = None) -> str:
    """The leaderboard as Markdown, CSV (raw numbers) or HTML."""
    if fmt not in FORMATS:
        raise ValueError(f"--format {fmt!r} is not allowed; allowed values: {list(FORMATS)}")
    if fmt == "csv":
        return df.to_csv(index=False)
    disp = display_table(df)
    if fmt == "html":
        body = disp.to_html(index=False, border=0)
        return body + "".join(f"<p><em>{n}</em></p>\n" for n in (notes or []))
    if disp.empty:
        return "_no finished runs_\n"
    cols = list(disp.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    lines += ["| " + " | ".join(str(v) for v in r) + " |" for r in disp.itertuples(index=False)]
    return "\n".join(lines) + "\n" + "".join(f"\n_{n}_" for n in (notes or [])) + ("\n" if notes else "")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("experiment", help="experiment name or YAML path (reads results/<name>/<profile>)")
    p.add_argument("--profile", required=True, help="profile: smoke, quick or thesis")
    p.add_argument("--results", default="results", help="results root directory (default: results)")
    p.add_argument("--format", default="md", choices=FORMATS, help="output format (default: md)")
    p.add_argument("--out", default=None, help="also write to this file")
    p.add_argument("--reports", default="reports", help="reports directory (default: reports)")
    p.add_argument("--reps", type=int, default=stats.DEFAULT_REPS, help="bootstrap replications (default: 2000)")


def main(args: argparse.Namespace) -> int:
    args.experiment = resolve_experiment(args.experiment)
    path = results_dir(args.results, args.experiment, args.profile)
    tables = load_tables(path, args.experiment, args.profile)
    df, notes = leaderboard_table(tables, reps=args.reps)
    if not tables.excluded.empty:
        notes.append(f"{len(tables.excluded)} run(s) excluded (failed/unfinished/corrupt): "
                     + ", ".join(f"{r.run_id} ({r.reason})" for r in tables.excluded.itertuples()))
    if tables.runs.empty:
        notes.append(f"no finished runs under {path}")
    text = render(df, args.format, notes)
    sys.stdout.write(text)
    targets = [Path(args.reports) / f"{args.experiment}-{args.profile}-leaderboard.{args.format}"]
    if args.out:
        targets.append(Path(args.out))
    for t in targets:
        t.parent.mkdir(parents=True, exist_ok=True)
        t.write_text(text)
    print(f"written: {', '.join(str(t) for t in targets)}", file=sys.stderr)
    return 0
