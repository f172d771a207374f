"""Reference results: the outputs of one ``locobench report`` in a folder that can be committed,
and ``locobench compare``'s judgement of a new run against them.

A reference folder (CONTRACTS.md, "Reference results") holds ``report.pdf``,
``leaderboard.md``, ``leaderboard.csv`` (one row per task x label cell),
``claims.json`` (exactly ``locobench claims --json``), ``seeds.json`` (each cell's
per-seed final returns, from format 2 on), ``figures/<name>.png`` and ``meta.json``
(experiment, profile, commit, date, machine, packages, lock drift, run counts,
bootstrap settings). Raw runs are never copied.

:func:`compare` recomputes claims and cells from a results root for the reference's
spec. A claim agrees when its verdict is the same. A cell is *identical* when both
sides hold the same seeds with the same final returns bit for bit; otherwise Welch's
t-test compares the two samples of final returns and Holm's step-down adjusts the
p-values over all cells tested at once: *inconsistent* when the adjusted p-value is at
most :data:`ALPHA`, else *consistent*. With 3 seeds a side a bootstrap CI is about the
sample's range, so "outside each other's CI" happens by chance alone in some of 21
cells; the test with Holm's adjustment does not cry wolf there. A side under
:data:`MIN_SEEDS` seeds is "too few seeds to tell"; a cell on one side only, at another
budget, or (format-1 reference, no per-seed returns) not bit-equal in its aggregates
"cannot compare". The overall answer rests on the claims first: it differs when a
claim's verdict differs or a cell is inconsistent after Holm.
"""
from __future__ import annotations

import hashlib
import json
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats as sps

from bench.analysis import claims, leaderboard, stats
from bench.analysis.aggregate import Tables

#: meta.json's layout version, bumped when a field changes meaning (what each changed: docs/HISTORY.md).
FORMAT = 2
CELL_COLUMNS = ["task", "label", "method", "block", "rank", "budget_env_steps", "env_steps_used", "n",
                "statistic", "value", "ci_low", "ci_high"]
#: claim statuses
AGREE, DIFFERS, CANNOT = "agree", "differs", "cannot compare"
#: cell statuses (and CANNOT)
IDENTICAL, CONSISTENT, INCONSISTENT, TOO_FEW = "identical", "consistent", "inconsistent", "too few seeds to tell"
#: Per-seed final returns this close (relative) on the same seeds are the float rounding of another CPU
#: type (tests/test_golden.py allows the same), never a difference to test.
ROUNDING_REL = 1e-4
CELL_STATUSES = (IDENTICAL, CONSISTENT, INCONSISTENT, TOO_FEW, CANNOT)
#: family-wise error rate of the cell tests (Holm over every cell tested)
ALPHA = 0.05
#: seeds a side below which a cell is not tested: 2 points give a variance on 1 degree of freedom, and
#: Welch's p-value on ~1-2 degrees of freedom says nothing about RL returns, which are not normal
MIN_SEEDS = 3
SEEDS_FILE = "seeds.json"
#: the web page (bench/report/render.py) and its assets; replays/ holds the gait replays (JSON, its
#: file:// twin .js, the PDF's still frames) or the filmstrips, assets/ the replay viewer (make web-assets)
WEB_FILES = ("index.html", "report.css", "report.js", "assets/", "replays/")
FILES = ("report.pdf", "leaderboard.md", "leaderboard.csv", "claims.json", SEEDS_FILE, "meta.json", "figures/",
         *WEB_FILES)


class ReferenceError(ValueError):
    """A reference folder that cannot be read; the message names the file and what is wrong."""


# -- writing -----------------------------------------------------------------------------------
def cells(board: pd.DataFrame) -> pd.DataFrame:
    """The leaderboard's (task x label) cells in long form (:data:`CELL_COLUMNS`); ``statistic`` is
    "IQM", or "mean" under 4 seeds (the IQM's trim removes nothing); no CI under 2 seeds."""
    rows = []
    tasks = [c[:-4] for c in board.columns if c.endswith(" IQM")]
    for r in board.to_dict(orient="records"):
        for t in tasks:
            if not r.get(f"{t} n"):
                continue
            rows.append({"task": t, "label": r["label"], "method": r["method"], "block": r["block"],
                         "rank": None if pd.isna(r["rank"]) else int(r["rank"]),
                         "budget_env_steps": r[f"{t} budget"], "env_steps_used": r[f"{t} used"],
                         "n": int(r[f"{t} n"]), "statistic": "mean" if r[f"{t} metric"] == "mean" else "IQM",
                         "value": r[f"{t} IQM"], "ci_low": r[f"{t} lo"], "ci_high": r[f"{t} hi"]})
    df = pd.DataFrame(rows, columns=CELL_COLUMNS)
    return df.sort_values(["task", "label"]).reset_index(drop=True) if not df.empty else df


def per_seed(tables: Tables) -> dict[tuple[str, str], dict[str, list]]:
    """(task, label) -> {"seeds", "run_ids", "final_returns"} of the scored runs, in seed order: the
    samples behind each leaderboard cell."""
    out: dict[tuple[str, str], dict[str, list]] = {}
    if tables.runs.empty:
        return out
    for (t, lab), g in tables.runs.sort_values("seed").groupby(["task", "label"], sort=True):
        out[(t, lab)] = {"seeds": [int(x) for x in g.seed], "run_ids": [str(x) for x in g.run_id],
                         "final_returns": [float(x) for x in g.final_return_mean]}
    return out


def seeds_json(tables: Tables) -> str:
    """seeds.json: each cell's per-seed final returns (JSON floats round-trip bit for bit)."""
    rows = [{"task": t, "label": lab, **v} for (t, lab), v in per_seed(tables).items()]
    return json.dumps({"format": FORMAT, "what": "final return (mean over the final evaluation's episodes) per "
                       "seed, per task x label cell", "cells": rows}, indent=1) + "\n"


def _unique(vals) -> Any:
    """One value when all agree, the sorted distinct values when they do not, None when none."""
    got: dict[str, Any] = {}
    for v in vals:
        if v is not None and not (isinstance(v, float) and math.isnan(v)):
            got.setdefault(str(v), v)
    vs = [got[k] for k in sorted(got)]
    return None if not vs else vs[0] if len(vs) == 1 else vs


def experiment_file(experiment: str) -> Path | None:
    """The YAML file ``experiment`` (a name or a path) is read from, or None."""
    from bench.run.spec import ExperimentError, find_experiment

    try:
        return find_experiment(experiment)
    except ExperimentError:
        return None


def meta(tables: Tables, experiment: str, profile: str, reps: int, experiment_arg: str | None = None
         ) -> dict[str, Any]:
    """meta.json: where the reference came from (the runs' provenance) and how it was scored."""
    from bench.report.report import _flat_provenance
    from bench.run.provenance import git_state, now_iso

    prov = [_flat_provenance(p) for p in tables.provenance]
    packages: dict[str, Any] = {}
    for p in prov:
        for k, v in (p.get("versions") or {}).items():
            packages.setdefault(k, []).append(v)
    drift_seen = [p["lock_drift"] for p in tables.provenance if "lock_drift" in p]
    drift = sorted({(d["package"], d["locked"], d["installed"]) for ds in drift_seen for d in ds}, key=str)
    src = experiment_file(experiment_arg or experiment)
    wall = [p.get("wall_s") for p in prov if isinstance(p.get("wall_s"), (int, float))]
    dirty = [p.get("git_dirty") for p in prov if p.get("git_dirty") is not None]
    return {
        "format": FORMAT, "experiment": experiment, "profile": profile,
        "experiment_file": str(experiment_arg) if experiment_arg and experiment_arg != experiment else None,
        "experiment_sha256": hashlib.sha256(src.read_bytes()).hexdigest() if src else None,
        "date": now_iso(),
        "git": {"commit": _unique(p.get("git_commit") for p in prov), "dirty": any(dirty) if dirty else None},
        "report_git": git_state(),
        "machine": {"host": _unique(p.get("host") for p in prov), "cpu": _unique(p.get("cpu") for p in prov),
                    "cores": _unique(p.get("cpu_count") for p in prov)},
        "packages": {k: _unique(v) for k, v in sorted(packages.items())},
        "lock_drift": None if not drift_seen else [{"package": a, "locked": b, "installed": c} for a, b, c in drift],
        "runs": {"scored": len(tables.runs), "not_scored": len(tables.excluded),
                 "not_in_current_spec": len(tables.stale),
                 "expected": None if tables.expected is None else len(tables.expected),
                 "first_start": _unique([min((p["start"] for p in prov if p.get("start")), default=None)]),
                 "last_end": _unique([max((p["end"] for p in prov if p.get("end")), default=None)]),
                 "total_wall_s": float(np.sum(wall)) if wall else None},
        "scoring": {"reps": reps, "bootstrap_seed": stats.DEFAULT_SEED, "normalization": stats.DEFAULT_VERSION,
                    "ci": "95% percentile bootstrap"},
    }


def web_files(out_dir: str | Path) -> list[str]:
    """The web page's files in ``out_dir`` (relative paths): index.html, its CSS and JS, the figures (SVG
    and PNG), the replay viewer (assets/) and the replays (replays/); those the report wrote."""
    out = Path(out_dir)
    files = [f for f in WEB_FILES if not f.endswith("/") and (out / f).is_file()]
    for sub in ("figures", *(f.rstrip("/") for f in WEB_FILES if f.endswith("/"))):
        if (out / sub).is_dir():
            files += [p.relative_to(out).as_posix() for p in sorted((out / sub).rglob("*")) if p.is_file()]
    return files


def write_reference(out_dir: str | Path, tables: Tables, experiment: str, profile: str, reps: int,
                    claims_df: pd.DataFrame, board: tuple[pd.DataFrame, list[str]], pdf: str | Path | None = None,
                    experiment_arg: str | None = None) -> dict[str, Path]:
    """Write the reference files into ``out_dir`` (figures are written by the report into
    ``out_dir/figures``); returns name -> path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    df, notes = board
    paths = {"leaderboard.md": out / "leaderboard.md", "leaderboard.csv": out / "leaderboard.csv",
             "claims.json": out / "claims.json", SEEDS_FILE: out / SEEDS_FILE, "meta.json": out / "meta.json"}
    paths["leaderboard.md"].write_text(leaderboard.render(df, "md", leaderboard.all_notes(tables, notes)))
    cells(df).to_csv(paths["leaderboard.csv"], index=False)
    paths["claims.json"].write_text(claims.claims_json(tables, profile, claims_df) + "\n")
    paths[SEEDS_FILE].write_text(seeds_json(tables))
    if pdf is not None:
        paths["report.pdf"] = out / "report.pdf"
        if Path(pdf).resolve() != paths["report.pdf"].resolve():
            shutil.copyfile(pdf, paths["report.pdf"])
    m = meta(tables, experiment, profile, reps, experiment_arg)
    m["files"] = sorted([*paths, *web_files(out)])
    paths["meta.json"].write_text(json.dumps(m, indent=2) + "\n")
    return paths


# -- reading -----------------------------------------------------------------------------------
def _read_json(path: Path, what: str) -> dict:
    if not path.is_file():
        raise ReferenceError(f"{path}: missing ({what}); is {path.parent} a folder written by "
                             "`locobench report ... --reference-out`?")
    try:
        obj = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ReferenceError(f"{path}: unreadable ({what}): {e}") from None
    if not isinstance(obj, dict):
        raise ReferenceError(f"{path}: not a JSON object ({what})")
    return obj


def load_reference(ref_dir: str | Path) -> tuple[dict, pd.DataFrame, pd.DataFrame]:
    """(meta, claims, cells) of a reference folder; raises ReferenceError naming the bad file."""
    d = Path(ref_dir)
    if not d.is_dir():
        raise ReferenceError(f"--reference {d}: not a directory")
    m = _read_json(d / "meta.json", "the reference's experiment, profile and provenance")
    for key in ("experiment", "profile"):
        if not isinstance(m.get(key), str) or not m[key]:
            raise ReferenceError(f"{d / 'meta.json'}: field {key!r} is missing or not a string")
    cj = _read_json(d / "claims.json", "the reference's claims")
    if not isinstance(cj.get("claims"), list):
        raise ReferenceError(f"{d / 'claims.json'}: field 'claims' is missing or not a list")
    cl = pd.DataFrame(cj["claims"])
    if len(cl) and not {"claim", "verdict"} <= set(cl.columns):
        raise ReferenceError(f"{d / 'claims.json'}: claims lack 'claim' or 'verdict'")
    try:
        cel = pd.read_csv(d / "leaderboard.csv")
    except FileNotFoundError:
        raise ReferenceError(f"{d / 'leaderboard.csv'}: missing (the reference's leaderboard cells)") from None
    except (OSError, ValueError) as e:
        raise ReferenceError(f"{d / 'leaderboard.csv'}: unreadable: {e}") from None
    if cel.empty and not len(cel.columns):
        cel = pd.DataFrame(columns=CELL_COLUMNS)
    missing = set(CELL_COLUMNS) - set(cel.columns)
    if missing:
        raise ReferenceError(f"{d / 'leaderboard.csv'}: lacks columns {sorted(missing)}")
    return m, cl, cel


def load_seeds(ref_dir: str | Path) -> dict[tuple[str, str], dict[str, list]] | None:
    """The reference's per-seed final returns by (task, label), or None for a reference without
    seeds.json (format 1, written before it existed); raises ReferenceError for a bad file."""
    path = Path(ref_dir) / SEEDS_FILE
    if not path.exists():
        return None
    obj = _read_json(path, "the reference's per-seed final returns")
    out = {}
    try:
        for c in obj["cells"]:
            seeds, rets = [int(x) for x in c["seeds"]], [float(x) for x in c["final_returns"]]
            if len(seeds) != len(rets):
                raise ValueError(f"{c['task']} {c['label']}: {len(seeds)} seeds but {len(rets)} returns")
            out[(str(c["task"]), str(c["label"]))] = {"seeds": seeds, "final_returns": rets}
    except (KeyError, TypeError, ValueError) as e:
        raise ReferenceError(f"{path}: malformed cells ({type(e).__name__}: {e})") from None
    return out


# -- comparing ---------------------------------------------------------------------------------
def _num(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def _side(c: dict | None, samples: dict | None = None) -> dict | None:
    """One side of a cell: the leaderboard's numbers and, when known, the per-seed final returns."""
    if c is None:
        return None
    return {"statistic": c["statistic"], "value": _num(c["value"]), "ci_low": _num(c["ci_low"]),
            "ci_high": _num(c["ci_high"]), "n": int(c["n"]), "budget_env_steps": _num(c["budget_env_steps"]),
            "env_steps_used": _num(c["env_steps_used"]),
            "seeds": None if samples is None else list(samples["seeds"]),
            "final_returns": None if samples is None else list(samples["final_returns"])}


def _same_bits(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def welch_p(x: Any, y: Any) -> float:
    """Two-sided p-value of Welch's t-test (unequal variances) of samples ``x`` and ``y``; with no
    spread on either side it is 1 for equal means and 0 for different ones."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if np.var(x) == 0 and np.var(y) == 0:
        return 1.0 if x.mean() == y.mean() else 0.0
    return float(sps.ttest_ind(x, y, equal_var=False).pvalue)


def holm(pvalues: list[float]) -> list[float]:
    """Holm's step-down adjusted p-values, in the input's order: the i-th smallest p times (m - i + 1),
    made non-decreasing in that order and capped at 1. Reject where the adjusted value <= alpha."""
    m = len(pvalues)
    order = sorted(range(m), key=lambda i: pvalues[i])
    out, run = [0.0] * m, 0.0
    for rank, i in enumerate(order):
        run = max(run, min(1.0, (m - rank) * pvalues[i]))
        out[i] = run
    return out


def judge_cell(ref: dict | None, new: dict | None) -> tuple[str, str, float | None]:
    """(status, reason, raw p-value) of one cell before Holm's adjustment: identical, too few seeds to
    tell or cannot compare are final; "tested" cells carry Welch's p-value (:func:`compare_cells`)."""
    if ref is None or new is None:
        return CANNOT, "only in the " + ("new results" if ref is None else "reference"), None
    if ref["budget_env_steps"] != new["budget_env_steps"]:
        return CANNOT, (f"different budgets (reference {ref['budget_env_steps']:,.0f}, new "
                        f"{new['budget_env_steps']:,.0f} env steps)"), None
    if ref["final_returns"] is None or new["final_returns"] is None:  # a format-1 reference: aggregates only
        if ref["n"] == new["n"] and all(_same_bits(ref[k], new[k]) for k in ("value", "ci_low", "ci_high")):
            return IDENTICAL, (f"{ref['statistic']} and 95% CI equal bit for bit (the reference stores no "
                               "per-seed returns)"), None
        return CANNOT, ("the reference stores no per-seed returns (written before seeds.json; rewrite it with "
                        "`locobench report ... --reference-out DIR`), and its aggregates differ"), None
    r = dict(zip(ref["seeds"], ref["final_returns"]))
    n = dict(zip(new["seeds"], new["final_returns"]))
    if r.keys() == n.keys() and all(_same_bits(r[k], n[k]) for k in r):
        return IDENTICAL, f"the same final returns bit for bit on all {len(r)} seeds", None
    if r.keys() == n.keys() and all(math.isclose(r[k], n[k], rel_tol=ROUNDING_REL, abs_tol=1e-8) for k in r):
        return CONSISTENT, (f"the same seeds, final returns equal within rounding (relative {ROUNDING_REL:g}, as "
                            f"the golden test allows on another CPU) on all {len(r)} seeds"), None
    if min(len(r), len(n)) < MIN_SEEDS:
        return TOO_FEW, f"under {MIN_SEEDS} seeds on a side (reference n={len(r)}, new n={len(n)})", None
    return "tested", "", welch_p(ref["final_returns"], new["final_returns"])


def compare_cells(pairs: list[tuple[dict | None, dict | None]], alpha: float = ALPHA) -> list[dict[str, Any]]:
    """Per (reference, new) pair: status, reason, p (Welch, raw) and p_holm (adjusted over every tested
    pair); a tested pair is inconsistent when p_holm <= alpha, else consistent."""
    out = []
    for ref, new in pairs:
        st, why, p = judge_cell(ref, new)
        out.append({"status": st, "reason": why, "p": p, "p_holm": None})
    tested = [x for x in out if x["status"] == "tested"]
    for x, adj in zip(tested, holm([x["p"] for x in tested])):
        x["p_holm"] = adj
        x["status"] = INCONSISTENT if adj <= alpha else CONSISTENT
        x["reason"] = (f"Welch p = {x['p']:.3g}, Holm-adjusted over {len(tested)} cell"
                       f"{'s' if len(tested) != 1 else ''} {adj:.3g} "
                       + ("<=" if adj <= alpha else ">") + f" {alpha:g}")
    return out


def _package_notes(ref_meta: dict, new_meta: dict) -> list[str]:
    notes = []
    rp, np_ = ref_meta.get("packages") or {}, new_meta.get("packages") or {}
    diff = [f"{k} {rp.get(k)} (reference) vs {np_.get(k)} (new)" for k in sorted(set(rp) | set(np_))
            if rp.get(k) != np_.get(k)]
    if diff:
        notes.append("packages differ from the reference's: " + "; ".join(diff))
    if new_meta.get("lock_drift"):
        notes.append("the new runs differ from requirements.lock: " + "; ".join(
            f"{d['package']} locked {d['locked']}, installed {d['installed'] or 'missing'}"
            for d in new_meta["lock_drift"]))
    if ref_meta.get("experiment_sha256") and new_meta.get("experiment_sha256") and \
            ref_meta["experiment_sha256"] != new_meta["experiment_sha256"]:
        notes.append("the experiment file differs from the one the reference was made with")
    return notes


def compare(ref_dir: str | Path, tables: Tables, reps: int, experiment: str, profile: str,
            experiment_arg: str | None = None) -> dict[str, Any]:
    """The comparison of ``tables`` (new results of the reference's spec) with the reference in
    ``ref_dir``: per claim and per cell a status (agree / differs / cannot compare) and reason,
    notes, a summary and the exit code (0 all comparable agree, 1 otherwise)."""
    ref_meta, ref_claims, ref_cells = load_reference(ref_dir)
    ref_seeds, new_seeds = load_seeds(ref_dir), per_seed(tables)
    new_claims = claims.check_claims(tables, reps=reps)
    new_cells = cells(leaderboard.leaderboard_table(tables, reps=reps)[0])
    claim_rows = []
    rc = {r["claim"]: r for r in ref_claims.to_dict(orient="records")}
    nc = {r["claim"]: r for r in new_claims.to_dict(orient="records")}
    for name in list(rc) + [k for k in nc if k not in rc]:
        r, n = rc.get(name), nc.get(name)
        if r is None or n is None:
            status, why = CANNOT, "only in the " + ("new results" if r is None else "reference")
        elif r["verdict"] == n["verdict"]:
            status, why = AGREE, f"both {n['verdict']}"
        else:
            status, why = DIFFERS, f"reference {r['verdict']}, new {n['verdict']}"
        claim_rows.append({"claim": name, "source": (r or n).get("source", ""), "status": status, "reason": why,
                           "reference_verdict": None if r is None else r["verdict"],
                           "new_verdict": None if n is None else n["verdict"],
                           "new_reason": None if n is None else n["reason"]})
    rcel, ncel = ({(x["task"], x["label"]): x for x in df.to_dict(orient="records")} for df in (ref_cells, new_cells))
    keys = sorted(set(rcel) | set(ncel))
    sides = [(_side(rcel.get(k), None if ref_seeds is None else ref_seeds.get(k)),
              _side(ncel.get(k), new_seeds.get(k))) for k in keys]
    cell_rows = [{"task": k[0], "label": k[1], **x, "reference": r, "new": n}
                 for k, (r, n), x in zip(keys, sides, compare_cells(sides))]
    cc = {s: sum(x["status"] == s for x in claim_rows) for s in (AGREE, DIFFERS, CANNOT)}
    ce = {s: sum(x["status"] == s for x in cell_rows) for s in CELL_STATUSES}
    summary, exit_code = _verdict(cc, ce, ref_seeds is not None)
    agree = exit_code == 0
    new_meta = meta(tables, experiment, profile, reps, experiment_arg)
    return {"reference": str(ref_dir), "results": str(tables.results_dir), "experiment": experiment,
            "profile": profile, "reps": reps,
            "reference_meta": {k: ref_meta.get(k) for k in ("date", "git", "machine", "runs")},
            "new_runs": new_meta["runs"], "notes": _package_notes(ref_meta, new_meta),
            "claims": claim_rows, "cells": cell_rows, "summary": summary, "agree": agree,
            "per_seed_reference": ref_seeds is not None, "alpha": ALPHA, "exit_code": exit_code}


def _verdict(cc: dict[str, int], ce: dict[str, int], per_seed_ref: bool) -> tuple[str, int]:
    """(summary line, exit code) from the claim and cell counts: the claims first (a different verdict
    differs), then cells inconsistent after Holm; 1 also when nothing at all could be compared."""
    tested = ce[CONSISTENT] + ce[INCONSISTENT]
    cells_txt = (f"cells: {ce[IDENTICAL]} identical, {ce[CONSISTENT]} consistent, {ce[INCONSISTENT]} inconsistent "
                 f"(Welch, Holm over {tested} tested), {ce[TOO_FEW]} too few seeds to tell, {ce[CANNOT]} cannot compare")
    claims_txt = f"claims: {cc[AGREE]} same verdict, {cc[DIFFERS]} differ, {cc[CANNOT]} cannot compare"
    if cc[DIFFERS]:
        why, rc = f"DIFFERS from the reference: {cc[DIFFERS]} claim verdict(s) differ", 1
    elif ce[INCONSISTENT]:
        why, rc = (f"DIFFERS from the reference: the claims agree, but {ce[INCONSISTENT]} cell(s) are inconsistent "
                   "after Holm's adjustment"), 1
    elif cc[AGREE] == 0 and ce[IDENTICAL] + tested + ce[TOO_FEW] == 0:
        why, rc = "NOTHING COMPARABLE: no claim or cell could be compared", 1
    else:
        why, rc = "AGREES with the reference: the claims agree and no cell is inconsistent", 0
        if not per_seed_ref and ce[CANNOT]:
            why += " (the reference has no per-seed returns, so cells that are not bit-identical were not tested)"
    return f"{claims_txt}; {cells_txt} -> {why}", rc


def _fmt_side(s: dict | None) -> str:
    if s is None:
        return "-"
    ci = f" [{s['ci_low']:.1f}, {s['ci_high']:.1f}]" if np.isfinite(s["ci_low"]) else ""
    return f"{s['statistic']} {s['value']:.1f}{ci} n={s['n']}"


def comparison_lines(c: dict[str, Any]) -> list[str]:
    """The comparison as text: a header, claim by claim, cell by cell, notes, the summary line."""
    rm = c["reference_meta"]
    git = (rm.get("git") or {}).get("commit")
    head = (f"{c['experiment']} / {c['profile']}: results {c['results']} ({c['new_runs']['scored']} runs scored) "
            f"vs reference {c['reference']} (commit {git or '?'}, {rm.get('date') or '?'}, "
            f"{(rm.get('runs') or {}).get('scored', '?')} runs)")
    lines = [head, "", "Claims (agree: the same verdict):"]
    w = max([len(CANNOT)] + [len(x["status"]) for x in c["claims"]])
    for x in c["claims"]:
        lines.append(f"  {x['status'].upper():<{w}}  {x['claim']}: {x['reason']}")
    lines += ["", ("Cells, task x label (identical: the same per-seed final returns bit for bit; otherwise "
                   f"Welch's t-test per cell, Holm-adjusted over the cells tested: inconsistent at <= {c['alpha']:g}, "
                   f"else consistent; under {MIN_SEEDS} seeds a side: too few seeds to tell):")]
    w = max([w] + [len(x["status"]) for x in c["cells"]])
    for x in c["cells"]:
        lines.append(f"  {x['status'].upper():<{w}}  {x['task']} {x['label']}: new {_fmt_side(x['new'])}; "
                     f"reference {_fmt_side(x['reference'])} ({x['reason']})")
    if c["notes"]:
        lines += [""] + [f"note: {n}" for n in c["notes"]]
    return lines + ["", c["summary"]]


def jsonable(obj: Any) -> Any:
    """NaN/inf -> None, numpy scalars -> Python, recursively (JSON has no NaN)."""
    if isinstance(obj, dict):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj
