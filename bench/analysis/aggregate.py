"""Tidy tables from run records: one row per run, one row per evaluation point.

Reads only ``results/<experiment>/<profile>/runs/*/`` (CONTRACTS.md), and of those
only the runs in the experiment's current expansion (:func:`load_for_spec`, and
:func:`load_tables` whenever the experiment can be expanded): a folder whose id the
spec no longer produces (an older config, budget or version) is listed in
:attr:`Tables.stale` and never pooled. A run enters the tables only when
:func:`bench.run.store.unfinished_reason` says it is finished (the runner's own
test), its final evaluation and its metered env steps lie within its env-step
budget, and no other finished folder claims its (task, label, seed); every other
run is in :attr:`Tables.excluded` with the reason.

Budgets are read from what a run trained, not what it declared: ``steps_used``
(the harness meter) and ``stopped_by`` (env_steps / wall_s / method / unknown) are
columns of :attr:`Tables.runs`; :func:`budget_used` and :func:`short_stops` are what
claims and the leaderboard use to state the budget a comparison rests on.
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pandas as pd

from bench.run import store

#: Columns of :attr:`Tables.runs`; these identify a run in every other table.
RUN_KEYS = ["run_id", "task", "label", "method", "variant", "seed"]
#: ``env_steps`` is the final evaluation's step; ``steps_used`` the env steps the run actually trained
#: (status.json ``env_steps_used``, the harness meter; older records: provenance.json ``env_steps``, else
#: the final evaluation's step); ``stopped_by`` what ended training (:data:`STOPPED_BY`, or "unknown").
RUN_COLUMNS = RUN_KEYS + ["state", "env_steps", "steps_used", "stopped_by", "budget_env_steps", "budget_wall_s",
                          "eval_every", "wall_s", "final_return_mean", "final_return_std", "n_eval_points", "run_dir"]
#: What may end a run's training (status.json ``stopped_by``): its env-step budget, its wall-clock
#: limit, or the method itself (e.g. too few steps left for another EA generation).
STOPPED_BY = ("env_steps", "wall_s", "method")
EXCLUDED_COLUMNS = ["run_id", "task", "method", "label", "seed", "reason", "run_dir"]
#: Reason prefix of a run whose final evaluation was taken past its budget (never scored).
OVER_BUDGET = "over budget"


@dataclasses.dataclass
class Tables:
    """Everything the reporting side needs, as tidy pandas tables."""

    runs: pd.DataFrame
    curves: pd.DataFrame
    excluded: pd.DataFrame
    niches: pd.DataFrame
    candidates: pd.DataFrame
    provenance: list[dict]
    results_dir: Path | None = None
    experiment: str | None = None
    profile: str | None = None
    #: run folders on disk whose id is not in the current expansion (listed, never pooled)
    stale: pd.DataFrame = dataclasses.field(default_factory=lambda: pd.DataFrame(columns=EXCLUDED_COLUMNS))
    #: the expansion the tables were read against (run_id, task, label, method, seed, budget_env_steps);
    #: None when every folder on disk was read (tests, ad-hoc inspection)
    expected: pd.DataFrame | None = None
    #: how the tables were bound to the spec (the expansion used, or why every folder was read)
    binding: str = ""
    #: what the experiment is read from: its YAML path when it was named by path (e.g.
    #: ``examples/cem-vs-ea.yaml``), else its name; readers that expand or describe the experiment
    #: again (completeness, the report's description) pass it on
    source: str | None = None

    @property
    def empty(self) -> bool:
        return self.runs.empty


def experiment_source(arg: str) -> tuple[str, str]:
    """An experiment given as a name or as a path to its YAML file -> ``(name, source)``.

    ``source`` is what :func:`bench.run.spec.load_experiment` reads: the path for a YAML file (so
    experiments outside ``bench/experiments/`` expand), else the name itself. Nothing is remembered
    between calls: callers carry ``source`` (e.g. :attr:`Tables.source`).
    """
    p = Path(arg)
    if p.suffix in (".yaml", ".yml") and p.is_file():
        import yaml

        data = yaml.safe_load(p.read_text()) or {}
        name = str(data.get("name") or p.stem) if isinstance(data, dict) else p.stem
        return name, str(p)
    return arg, arg


def resolve_experiment(arg: str) -> str:
    """An experiment given as a name or as a path to its YAML file -> its name (:func:`experiment_source`)."""
    return experiment_source(arg)[0]


def results_dir(results_root: str | Path, experiment: str, profile: str) -> Path:
    """``<results_root>/<experiment>/<profile>``."""
    return Path(results_root) / experiment / profile


def _read_json(path: Path) -> dict:
    with open(path) as f:
        obj = json.load(f)
    if not isinstance(obj, dict):
        raise ValueError(f"{path.name} is not a JSON object")
    return obj


def _read_spec(d: Path) -> dict:
    """spec.json of run folder ``d``; ValueError when it is missing, does not parse or lacks a key field."""
    try:
        spec = _read_json(d / "spec.json")
    except (OSError, ValueError) as e:
        raise ValueError(f"spec.json missing or does not parse: {e}") from e
    for key in ("task", "method", "seed"):
        if key not in spec:
            raise ValueError(f"spec.json has no field {key!r}")
    return spec


def _read_curve(d: Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(curve.parquet, its 'main' curve) of run folder ``d``; ValueError naming what is wrong with it."""
    try:
        curve = pd.read_parquet(d / "curve.parquet")
    except Exception as e:  # pyarrow raises several types for a truncated/corrupt file; reported as the reason
        raise ValueError(f"curve.parquet missing or does not parse: {type(e).__name__}") from e
    missing = {"curve", "env_steps", "return_mean"} - set(curve.columns)
    if missing:
        raise ValueError(f"curve.parquet lacks columns {sorted(missing)}")
    main = curve[curve["curve"] == "main"]
    if main.empty:
        raise ValueError("curve.parquet has no 'main' curve")
    return curve, main


def _read_extras(d: Path) -> dict[str, pd.DataFrame]:
    """The niche and candidate tables of run folder ``d`` that exist; ValueError if one does not parse."""
    extras: dict[str, pd.DataFrame] = {}
    for name in ("niches", "candidates"):
        p = d / "extras" / f"{name}.parquet"
        if p.exists():
            try:
                extras[name] = pd.read_parquet(p)
            except Exception as e:  # as for curve.parquet: reported as the reason the run is excluded
                raise ValueError(f"extras/{name}.parquet does not parse: {type(e).__name__}") from e
    return extras


def _load_run(d: Path) -> tuple[dict, pd.DataFrame, dict[str, pd.DataFrame], dict]:
    """(run row, curve, extras, provenance) of one finished run; raises ValueError naming the problem.

    Finished means :func:`bench.run.store.unfinished_reason` is None (the runner's test);
    a final evaluation past the run's env-step budget is refused (``over budget: ...``).
    """
    why = store.unfinished_reason(d)
    if why is not None:
        raise ValueError(why)
    spec = _read_spec(d)
    curve, main = _read_curve(d)
    extras = _read_extras(d)
    try:
        prov = _read_json(d / "provenance.json")
    except (OSError, ValueError):
        prov = {}
    budget = spec.get("budget") or {}
    last = main.sort_values("env_steps").iloc[-1]
    cap = budget.get("env_steps")
    if cap is not None and int(last["env_steps"]) > int(cap):
        raise ValueError(f"{OVER_BUDGET}: final evaluation at {int(last['env_steps']):,} env steps, budget "
                         f"{int(cap):,}; a policy trained past its budget is not scored")
    wall = prov.get("wall_s")
    used, stopped = _steps_used(store.read_status(d) or {}, prov, budget, int(main["env_steps"].max()))
    if cap is not None and used > int(cap):
        raise ValueError(f"{OVER_BUDGET}: {used:,} env steps trained, budget {int(cap):,}; a policy trained past "
                         "its budget is not scored")
    row = {
        "run_id": spec.get("run_id", d.name), "task": spec["task"], "method": spec["method"],
        "label": spec.get("label") or spec["method"],
        "variant": spec.get("variant") or (spec.get("config") or {}).get("policy") or "",
        "seed": int(spec["seed"]), "state": "done",
        "env_steps": int(last["env_steps"]), "steps_used": used, "stopped_by": stopped,
        "budget_env_steps": budget.get("env_steps"), "budget_wall_s": budget.get("wall_s"),
        "eval_every": budget.get("eval_every"),
        "wall_s": float(wall) if wall is not None else float(last.get("wall_s", np.nan)),
        "final_return_mean": float(last["return_mean"]),
        "final_return_std": float(last["return_std"]) if "return_std" in last else np.nan,
        "n_eval_points": int(len(main)), "run_dir": str(d),
    }
    return row, curve, extras, prov


def _int_or_none(v: Any) -> int | None:
    if isinstance(v, bool) or v is None:
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return int(f) if np.isfinite(f) and f >= 0 else None


def _steps_used(status: dict, prov: dict, budget: dict, last_eval: int) -> tuple[int, str]:
    """(env steps the run trained, what stopped it) from its record.

    Steps: status.json ``env_steps_used`` (the harness meter, written by the runner), else
    provenance.json ``env_steps`` (the same meter in older records), else the final evaluation's
    env step. Stopped by: status.json ``stopped_by``, else (older records) ``"wall_s"`` when the
    budget has a wall-clock limit, the run's wall time reached it and it trained fewer steps than its
    env-step budget; else ``"unknown"``.
    """
    used = _int_or_none(status.get("env_steps_used"))
    if used is None:
        used = _int_or_none(prov.get("env_steps"))
    if used is None:
        used = int(last_eval)
    stopped = status.get("stopped_by")
    if stopped in STOPPED_BY:
        return used, str(stopped)
    cap, limit, wall = budget.get("env_steps"), budget.get("wall_s"), prov.get("wall_s")
    try:
        if (limit is not None and wall is not None and float(wall) >= float(limit)
                and (cap is None or used < int(cap))):
            return used, "wall_s"
    except (TypeError, ValueError):
        pass
    return used, "unknown"


def budget_used(runs: pd.DataFrame) -> float:
    """The env-step budget a comparison of ``runs`` (rows of :attr:`Tables.runs`) may claim: the
    smallest ``steps_used`` over them, i.e. what every compared run actually trained (not the
    declared ``budget_env_steps``). NaN for no runs."""
    if runs is None or len(runs) == 0:
        return float("nan")
    col = runs["steps_used"] if "steps_used" in runs.columns else runs["env_steps"]
    v = pd.to_numeric(col, errors="coerce")
    return float(v.min()) if v.notna().any() else float("nan")


def short_stops(runs: pd.DataFrame) -> pd.DataFrame:
    """The rows of ``runs`` whose training was ended by the wall-clock limit (``stopped_by ==
    "wall_s"``): they never count as having trained their declared env-step budget."""
    if runs is None or len(runs) == 0 or "stopped_by" not in runs.columns:
        return (runs.iloc[0:0] if runs is not None else pd.DataFrame(columns=RUN_COLUMNS))
    return runs[runs["stopped_by"] == "wall_s"]


def short_stop_text(runs: pd.DataFrame) -> str:
    """``"run <id> (<task> <label> seed <s>: <used> of <budget> env steps)"`` for every short stop, or ``""``."""
    return "; ".join(f"{r.run_id} ({r.task} {r.label} seed {r.seed}: {int(r.steps_used):,} of "
                     + (f"{int(r.budget_env_steps):,}" if pd.notna(r.budget_env_steps) else "?")
                     + " env steps, stopped by its wall_s limit)" for r in short_stops(runs).itertuples())


def score_problem(d: str | Path) -> str | None:
    """None when the readers score the run in ``d``; else why not (unfinished, corrupt, over budget)."""
    try:
        _load_run(Path(d))
    except ValueError as e:
        return str(e)
    return None


def _with_keys(df: pd.DataFrame, row: dict) -> pd.DataFrame:
    df = df.copy()
    for k in RUN_KEYS:
        df[k] = row[k]
    return df[RUN_KEYS + [c for c in df.columns if c not in RUN_KEYS]]


def _spec_info(d: Path) -> dict[str, Any]:
    try:
        spec = _read_json(d / "spec.json")
    except (OSError, ValueError):
        return {}
    info = {k: spec.get(k) for k in ("task", "method", "label", "seed")}
    info["label"] = info["label"] or info["method"]
    return info


#: Reason prefix of a finished run left out because another finished folder claims its (task, label, seed).
DUPLICATE = "duplicate seed"


def _bind(path: Path, experiment: str | None, profile: str | None) -> tuple[pd.DataFrame | None, str, str | None,
                                                                        str | None]:
    """(expected, note, experiment, profile) for ``load_tables``: the experiment's current expansion when
    it is given or read from ``results/<experiment>/<profile>`` and expands, else None (with why)."""
    name, source = experiment_source(experiment) if experiment else (path.parent.name or None,) * 2
    prof = profile or path.name or None
    if not name or not prof:
        return None, "not bound to a spec (no experiment/profile given or in the path): every folder read", name, prof
    exp, note = expected_matrix(name, prof, source=source)
    if exp is None:
        return None, f"not bound to a spec: {note}; every folder read", name, prof
    return exp, note, name, prof


def _dedup(rows: list[dict], expected: pd.DataFrame | None) -> tuple[set[str], list[dict]]:
    """Run ids to drop so that no (task, label, seed) is pooled twice, and their excluded rows.

    With ``expected`` the folder must be the expansion's run id for its (task, label, seed) (a folder
    under a current id whose spec.json names another cell is dropped). Without it, two finished
    folders claiming one (task, label, seed) are both dropped: nothing on disk says which is current.
    """
    drop, out = set(), []
    want = {}
    if expected is not None and {"run_id", "task", "label", "seed"} <= set(expected.columns):
        want = {(str(t), str(lab), int(sd)): rid for rid, t, lab, sd in
                expected[["run_id", "task", "label", "seed"]].itertuples(index=False)}
        for r in rows:
            key = (str(r["task"]), str(r["label"]), int(r["seed"]))
            if want.get(key) != r["run_id"]:
                drop.add(r["run_id"])
                out.append({**{k: r[k] for k in ("run_id", "task", "method", "label", "seed", "run_dir")},
                            "reason": f"{DUPLICATE}: spec.json says {key[0]} {key[1]} seed {key[2]}, whose "
                                      f"current run id is {want.get(key)!r}, not this folder's"})
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        if r["run_id"] not in drop:
            groups.setdefault((r["task"], r["label"], int(r["seed"])), []).append(r)
    for (t, lab, sd), g in groups.items():
        if len(g) < 2:
            continue
        ids = sorted(r["run_id"] for r in g)
        for r in g:
            drop.add(r["run_id"])
            others = ", ".join(i for i in ids if i != r["run_id"])
            out.append({**{k: r[k] for k in ("run_id", "task", "method", "label", "seed", "run_dir")},
                        "reason": f"{DUPLICATE}: {t} {lab} seed {sd} is also finished in run(s) {others}; "
                                  "neither is pooled (no expected matrix says which is current)"})
    return drop, out


def load_tables(path: str | Path, experiment: str | None = None, profile: str | None = None,
                expected: pd.DataFrame | None = None, *, bind: bool = True) -> Tables:
    """Tidy tables of the runs under ``path`` (a ``results/<experiment>/<profile>`` directory).

    Binding to the spec: ``expected`` (columns run_id, task, label, method, seed; :func:`expected_matrix`)
    restricts the tables to those run ids; every other folder goes to :attr:`Tables.stale`. When
    ``expected`` is None and ``bind`` is true (the default), the experiment and profile are taken from
    the arguments, else from the path (``<experiment>/<profile>``), and if that experiment expands at
    that profile its expansion is ``expected`` (what :func:`load_for_spec` does). Only when nothing
    expands (synthetic folders, an invalid experiment file) or with ``bind=False`` is every folder
    read: ``bind=False`` is the explicit way for tests and ad-hoc inspection to read every folder
    under a real experiment's path. :attr:`Tables.binding` says which happened.

    One (task, label, seed) is never pooled twice. With an expected matrix only its run id for that
    cell counts (a folder under a current id whose spec.json names another cell is excluded). Without
    one, every finished folder claiming a (task, label, seed) that another finished folder also claims
    is excluded, all of them, each with a reason naming the others (``duplicate seed: ...``): nothing
    on disk says which is current, so none is trusted. A missing or empty directory gives empty tables.
    """
    path = Path(path)
    source = experiment_source(experiment)[1] if experiment else None
    if expected is None and bind:
        expected, binding, experiment, profile = _bind(path, experiment, profile)
    elif expected is None:
        binding = "not bound to a spec (bind=False): every folder read"
    else:
        binding = "expected matrix given by the caller"
    runs, loaded, excluded, stale = _scan(path, None if expected is None else set(expected["run_id"]))
    drop, dups = _dedup(runs, expected)
    excluded += dups
    t = _assemble(runs, loaded, excluded, drop)
    t.results_dir, t.expected, t.binding, t.source = path, expected, binding, source or experiment
    t.experiment = experiment or (path.parent.name if path.parent.name else None)
    t.profile = profile or path.name
    t.stale = pd.DataFrame(stale, columns=EXCLUDED_COLUMNS)
    return t


def _scan(path: Path, want: set[str] | None) -> tuple[list[dict], list[tuple], list[dict], list[dict]]:
    """Read every run folder under ``path/runs``: (run rows, their loaded parts, excluded rows, stale rows).

    A folder whose id is not in ``want`` (when given) is stale; one that does not load is excluded with
    the reason.
    """
    runs, loaded, excluded, stale = [], [], [], []
    run_dirs = sorted(p for p in (path / "runs").glob("*") if p.is_dir()) if (path / "runs").is_dir() else []
    for d in run_dirs:
        if want is not None and d.name not in want:
            stale.append({"run_id": d.name, "run_dir": str(d), **_spec_info(d),
                          "reason": "not in the current spec (another config, budget or version)"})
            continue
        try:
            row, curve, extras, prov = _load_run(d)
        except ValueError as e:
            excluded.append({"run_id": d.name, "run_dir": str(d), **_spec_info(d), "reason": str(e)})
            continue
        runs.append(row)
        loaded.append((row, curve, extras, prov))
    return runs, loaded, excluded, stale


def _assemble(runs: list[dict], loaded: list[tuple], excluded: list[dict], drop: set[str]) -> Tables:
    """The tables of the loaded runs not in ``drop`` (sorted by task, label, seed; excluded by run id)."""
    curves, niches, cands, provs = [], [], [], []
    runs = [r for r in runs if r["run_id"] not in drop]
    for row, curve, extras, prov in loaded:
        if row["run_id"] in drop:
            continue
        curves.append(_with_keys(curve, row))
        if "niches" in extras:
            niches.append(_with_keys(extras["niches"], row))
        if "candidates" in extras:
            cands.append(_with_keys(extras["candidates"], row))
        provs.append({"run_id": row["run_id"], **prov})
    runs_df = pd.DataFrame(runs, columns=RUN_COLUMNS)
    if not runs_df.empty:
        runs_df = runs_df.sort_values(["task", "label", "seed"]).reset_index(drop=True)
    curves_df = (pd.concat(curves, ignore_index=True) if curves
                 else pd.DataFrame(columns=RUN_KEYS + ["curve", "env_steps", "return_mean", "return_std"]))
    excl_df = pd.DataFrame(excluded, columns=EXCLUDED_COLUMNS)
    if not excl_df.empty:
        excl_df = excl_df.sort_values("run_id", kind="stable").reset_index(drop=True)
    return Tables(
        runs=runs_df, curves=curves_df, excluded=excl_df,
        niches=pd.concat(niches, ignore_index=True) if niches else pd.DataFrame(columns=RUN_KEYS),
        candidates=pd.concat(cands, ignore_index=True) if cands else pd.DataFrame(columns=RUN_KEYS),
        provenance=provs)


def load_for_spec(results_root: str | Path, experiment: str, profile: str) -> Tables:
    """The tables every reader uses: the runs of ``experiment``'s current expansion at ``profile``.

    Raises :class:`bench.run.spec.ExperimentError` when the experiment or profile is invalid.
    """
    name, source = experiment_source(experiment)
    exp = expansion(name, profile, source=source)
    t = load_tables(results_dir(results_root, name, profile), name, profile, expected=exp)
    t.binding = f"expected matrix: the current expansion of {name!r} at {profile!r}"
    t.source = source
    return t


# -- selections -----------------------------------------------------------
def labels_of(runs: pd.DataFrame, task: str, method: str, variant: str | None = None) -> list[str]:
    """Leaderboard labels of ``method`` (optionally ``variant``) on ``task``."""
    sel = runs[(runs["task"] == task) & (runs["method"] == method)]
    if variant is not None:
        sel = sel[sel["variant"] == variant]
    return sorted(sel["label"].unique())


def pick_label(runs: pd.DataFrame, task: str, method: str, variant: str | None = None) -> str | None:
    """The one label standing for ``method`` on ``task``: the label equal to the method name if
    present, else the FFNN variant, else the first; None when there is none."""
    labels = labels_of(runs, task, method, variant)
    if not labels:
        return None
    if method in labels:
        return method
    if variant is None:
        ff = labels_of(runs, task, method, "ffnn")
        if ff:
            return ff[0]
    return labels[0]


def select(tables_or_df: Tables | pd.DataFrame, task: str, label: str) -> pd.DataFrame:
    df = tables_or_df.runs if isinstance(tables_or_df, Tables) else tables_or_df
    return df[(df["task"] == task) & (df["label"] == label)]


def final_returns(runs: pd.DataFrame, task: str, label: str) -> np.ndarray:
    """Final return (mean over evaluation episodes) per seed, in seed order."""
    return select(runs, task, label).sort_values("seed")["final_return_mean"].to_numpy(dtype=float)


# -- curves on a common grid ---------------------------------------------
def common_grid(curves: pd.DataFrame, n: int = 100, upto: str = "min") -> np.ndarray:
    """``n`` env-step points from 0 to the shortest (``upto="min"``) or longest run's last step."""
    if curves.empty:
        return np.zeros(0)
    last = curves.groupby("run_id")["env_steps"].max()
    hi = float(last.min() if upto == "min" else last.max())
    return np.linspace(0.0, hi, n)


def interpolate(curves: pd.DataFrame, grid: np.ndarray, value: str = "return_mean",
                curve: str = "main") -> pd.DataFrame:
    """Each run's ``curve`` linearly interpolated onto ``grid``: rows = runs (run keys), columns = grid.

    Seeds evaluate at different env steps (EA generations differ in length), so
    averaging over seeds needs one grid. Points past a run's last step are NaN.
    """
    sel = curves[curves["curve"] == curve]
    rows, ids = [], []
    for rid, g in sel.groupby("run_id", sort=True):
        g = g.sort_values("env_steps", kind="stable")
        x = g["env_steps"].to_numpy(dtype=float)
        y = g[value].to_numpy(dtype=float)
        # the first point at step 0 is the initial policy; a run starting later is NaN before it
        rows.append(np.interp(grid, x, y, left=np.nan, right=np.nan))
        ids.append(rid)
    # built from one array: a grid with repeated steps (every evaluation of a run at one env step,
    # e.g. one EA generation that spent the budget) is a valid column index, never a reindex
    return pd.DataFrame(np.array(rows).reshape(len(rows), len(grid)), index=pd.Index(ids, name="run_id"),
                        columns=pd.Index(np.asarray(grid, dtype=float)))


def mean_std_curve(curves: pd.DataFrame, run_ids: Iterable[str], grid: np.ndarray,
                   curve: str = "main") -> tuple[np.ndarray, np.ndarray, int]:
    """Mean and std over seeds (runs) on ``grid``, and the number of runs."""
    sel = curves[curves["run_id"].isin(list(run_ids))]
    mat = interpolate(sel, grid, curve=curve)
    if mat.empty:
        return np.full(grid.size, np.nan), np.full(grid.size, np.nan), 0
    vals = mat.to_numpy(dtype=float)
    with np.errstate(all="ignore"), _quiet():
        return np.nanmean(vals, axis=0), np.nanstd(vals, axis=0), vals.shape[0]


class _quiet:
    """Silence numpy's all-NaN-slice warnings (a grid point past every run is simply NaN)."""

    def __enter__(self):
        import warnings
        self._w = warnings.catch_warnings()
        self._w.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *exc):
        self._w.__exit__(*exc)


def steps_to_reach(curves: pd.DataFrame, run_id: str, threshold: float, curve: str = "main") -> float:
    """First evaluated env step at which ``return_mean >= threshold``; inf if never."""
    g = curves[(curves["run_id"] == run_id) & (curves["curve"] == curve)].sort_values("env_steps")
    hit = g[g["return_mean"] >= threshold]
    return float(hit["env_steps"].iloc[0]) if len(hit) else float("inf")


# -- completeness ----------------------------------------------------------
def expansion(experiment: str, profile: str, source: str | None = None) -> pd.DataFrame:
    """The experiment's runs at ``profile`` from ``bench.run.runner.expand``: run_id, task, label,
    method, seed, budget_env_steps. ``source``: the file to expand (:func:`experiment_source`; default
    ``experiment``, a name or a path). Raises ExperimentError on a bad experiment or profile."""
    from bench.run.runner import expand

    rows = [{"run_id": s.run_id, "task": s.task, "label": s.label, "method": s.method, "seed": s.seed,
             "budget_env_steps": s.budget.get("env_steps")}
            for s in expand(source or experiment, profile)]
    return pd.DataFrame(rows, columns=["run_id", "task", "label", "method", "seed", "budget_env_steps"])


def expected_matrix(experiment: str, profile: str, source: str | None = None) -> tuple[pd.DataFrame | None, str]:
    """:func:`expansion` (of ``source``, default ``experiment``) and a note, or ``(None, note)`` when the
    experiment cannot be expanded."""
    try:
        return expansion(experiment, profile, source), f"expected matrix: the current expansion of {experiment!r} at {profile!r}"
    except Exception as e:  # an invalid experiment file: completeness is judged from what is on disk
        return None, f"{experiment!r} at {profile!r} cannot be expanded ({e}); completeness is judged from what is on disk"


def completeness(tables: Tables, expected: pd.DataFrame | None = None) -> pd.DataFrame:
    """Per (task, label): expected, done, excluded and missing seeds.

    Without an expected matrix, the expectation is every (task, label) on disk
    times every seed seen for that task (so a seed present for one method and
    absent for another shows as missing).
    """
    done = tables.runs[["task", "label", "seed"]].copy()
    excl = tables.excluded.dropna(subset=["task"])[["task", "label", "seed"]] if not tables.excluded.empty \
        else pd.DataFrame(columns=["task", "label", "seed"])
    if expected is None:
        allr = pd.concat([done, excl], ignore_index=True).dropna(subset=["task", "label"])
        if allr.empty:
            return pd.DataFrame(columns=["task", "label", "expected", "done", "excluded", "missing_seeds"])
        seeds_per_task = allr.groupby("task")["seed"].apply(lambda s: sorted({int(x) for x in s.dropna()}))
        pairs = allr[["task", "label"]].drop_duplicates()
        expected = pd.DataFrame([{"task": t, "label": lab, "seed": s}
                                 for t, lab in pairs.itertuples(index=False) for s in seeds_per_task[t]])
    by_id = "run_id" in expected.columns and expected["run_id"].notna().all()
    rows = []
    for (t, lab), g in expected.groupby(["task", "label"], sort=True):
        want = sorted({int(s) for s in g["seed"]})
        if by_id:  # a seed counts only through its current run id (never a stale folder's)
            ids = set(g["run_id"])
            got = sorted({int(s) for s in tables.runs[tables.runs.run_id.isin(ids)]["seed"]})
            ex = tables.excluded
            bad = sorted({int(s) for s in ex[ex.run_id.isin(ids)]["seed"].dropna()})
        else:
            got = sorted({int(s) for s in done[(done.task == t) & (done.label == lab)]["seed"]})
            bad = sorted({int(s) for s in excl[(excl.task == t) & (excl.label == lab)]["seed"].dropna()})
        missing = [s for s in want if s not in got]
        rows.append({"task": t, "label": lab, "expected": len(want), "done": len(got),
                     "excluded": len([s for s in bad if s in want]), "missing_seeds": missing})
    return pd.DataFrame(rows)
