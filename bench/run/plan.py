"""What an experiment will cost before any compute: env steps and wall time per cell.

The estimate divides each run's env-step budget (budgets are hard, so it is an upper
bound on the steps a run takes) by a measured rate: env steps per wall second of whole
runs (evaluation and start-up included), as the harness recorded them in
``provenance.json`` on finished runs. ``locobench perf rates EXP --profile P`` measures
the rate table from a results folder; it lives in the repository
(``bench/experiments/rates.json``) with the machine, the commit and the number of runs
that executed at once when it was measured.

Wall-time model (stated in every plan it prints):
- local backend: the machine is shared as it was during the measurement (``jobs`` runs
  at once on ``cores`` cores), so the matrix takes sum(run seconds) / jobs_measured,
  whatever ``--jobs`` is (on a saturated machine more jobs do not add cores);
- Ray with ``--jobs N``: N slots, each as fast as one run slot of the measuring machine
  (cores / jobs cores per run), runs handed out longest first (the LPT makespan).
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
import heapq
import json
from pathlib import Path
from typing import Any, Iterable

RATES = Path(__file__).resolve().parents[1] / "experiments" / "rates.json"


class RateTableError(ValueError):
    """The rate table is missing, unreadable or has no rate for a cell."""


@dataclasses.dataclass(frozen=True)
class RateTable:
    """env steps/s per (task, row label), measured on ``machine`` with ``jobs`` runs at once."""

    rates: dict[str, dict[str, float]]
    machine: dict[str, Any]
    jobs: int
    source: str = ""

    def rate(self, task: str, label: str, method: str | None = None) -> float | None:
        per_task = self.rates.get(task, {})
        return per_task.get(label, per_task.get(method) if method else None)

    def to_json(self) -> dict:
        return {"machine": self.machine, "jobs": self.jobs, "source": self.source,
                "rates": {t: {k: float(v) for k, v in sorted(r.items())} for t, r in sorted(self.rates.items())}}


def load_rates(path: str | Path = RATES) -> RateTable:
    path = Path(path)
    try:
        d = json.loads(path.read_text())
        return RateTable(rates={t: {k: float(v) for k, v in r.items()} for t, r in d["rates"].items()},
                         machine=dict(d.get("machine", {})), jobs=int(d.get("jobs", 1)), source=d.get("source", ""))
    except FileNotFoundError:
        raise RateTableError(f"no rate table at {path}: measure one with "
                             "`locobench perf rates EXP --profile P --results DIR`") from None
    except (ValueError, KeyError, TypeError, AttributeError) as e:
        raise RateTableError(f"rate table {path} is unreadable ({type(e).__name__}: {e}); "
                             "expected {'machine': {...}, 'jobs': n, 'rates': {task: {label: steps_per_s}}}") from None


@dataclasses.dataclass(frozen=True)
class CellPlan:
    task: str
    label: str
    runs: int
    env_steps: int          # sum of the runs' budgets
    rate: float | None      # env steps/s, None when the table has none
    seconds: float | None   # sum of run seconds at that rate


@dataclasses.dataclass(frozen=True)
class Plan:
    cells: list[CellPlan]
    wall_s: float | None     # None when some cell has no rate
    backend: str
    jobs: int
    table: RateTable

    @property
    def env_steps(self) -> int:
        return sum(c.env_steps for c in self.cells)

    @property
    def missing(self) -> list[tuple[str, str]]:
        return [(c.task, c.label) for c in self.cells if c.rate is None]

    @property
    def run_seconds(self) -> float:
        return sum(c.seconds or 0.0 for c in self.cells)


def lpt_makespan(durations: Iterable[float], slots: int) -> float:
    """Finish time of ``durations`` on ``slots`` parallel slots, longest first to the least loaded."""
    loads = [0.0] * max(1, int(slots))
    for d in sorted(durations, reverse=True):
        heapq.heapreplace(loads, loads[0] + d)
    return max(loads)


def make_plan(specs: list, table: RateTable, backend: str = "local", jobs: int | None = None) -> Plan:
    """Expected env steps and wall time of ``specs`` (``bench.run.runner.RunSpec``) under ``table``."""
    if backend not in ("local", "ray", "inline"):
        raise ValueError(f"backend={backend!r}; allowed: ['local', 'ray', 'inline']")
    jobs = int(jobs or table.jobs)
    if jobs < 1:
        raise ValueError(f"jobs={jobs} must be >= 1")
    cells: dict[tuple[str, str], list] = {}
    for s in specs:
        cells.setdefault((s.task, s.label), []).append(s)
    out, per_run = [], []
    for (task, label), runs in cells.items():
        rate = table.rate(task, label, runs[0].method)
        steps = [int(r.budget["env_steps"]) for r in runs]
        secs = [n / rate for n in steps] if rate else None
        per_run += secs or []
        out.append(CellPlan(task, label, len(runs), sum(steps), rate, sum(secs) if secs else None))
    wall = None
    if all(c.rate for c in out):
        if backend == "ray":
            wall = lpt_makespan(per_run, jobs)
        else:   # the machine shared as during the measurement
            wall = sum(per_run) / max(1, table.jobs)
    return Plan(out, wall, backend, jobs, table)


def fmt_duration(s: float | None) -> str:
    if s is None:
        return "unknown"
    s = float(s)
    if s < 120:
        return f"{s:.0f} s"
    if s < 2 * 3600:
        return f"{s / 60:.0f} min"
    if s < 3 * 86400:
        return f"{s / 3600:.1f} h"
    if s < 730 * 86400:
        return f"{s / 86400:.1f} days"
    return f"{s / (365 * 86400):.1f} years"


def machine_line(t: RateTable) -> str:
    m = t.machine
    return (f"rates measured on {m.get('host', '?')} ({m.get('cpu', '?')}, {m.get('cores', '?')} cores) "
            f"with {t.jobs} run(s) at once, {m.get('date', '?')}, commit {str(m.get('commit', '?'))[:10]}")


def summary_line(plan: Plan) -> str:
    """The one line ``locobench run`` prints first."""
    runs = sum(c.runs for c in plan.cells)
    how = (f"--backend ray --jobs {plan.jobs}, slots like the measuring machine's" if plan.backend == "ray"
           else "this machine shared as when measured")
    miss = f"; no rate for {len(plan.missing)} cell(s): {plan.missing[:3]}" if plan.missing else ""
    return (f"plan: {runs} runs, {plan.env_steps:,} env steps, expected wall time {fmt_duration(plan.wall_s)} "
            f"({how}; {machine_line(plan.table)}){miss}")


def plan_lines(plan: Plan) -> list[str]:
    head = f"{'task':<24} {'row':<10} {'runs':>4} {'env steps':>16} {'steps/s':>9} {'run time':>12}"
    lines = [head, "-" * len(head)]
    for c in sorted(plan.cells, key=lambda c: (c.task, c.label)):
        lines.append(f"{c.task:<24} {c.label:<10} {c.runs:>4} {c.env_steps:>16,} "
                     f"{(f'{c.rate:,.0f}' if c.rate else '-'):>9} {fmt_duration(c.seconds):>12}")
    lines += ["-" * len(head),
              (f"{'total':<35} {sum(c.runs for c in plan.cells):>4} {plan.env_steps:>16,} {'':>9} "
               f"{fmt_duration(plan.run_seconds):>12}  (sum of run times)"), "",
              summary_line(plan)]
    if plan.backend == "ray":
        per = plan.table.machine.get("cores", 0) / max(1, plan.table.jobs)
        lines.append(f"model: {plan.jobs} Ray slots of ~{per:g} core(s) each, as fast as one run slot of the "
                     "measuring machine; runs handed out longest first")
    else:
        lines.append(f"model: sum of run times / {plan.table.jobs} (runs at once when measured); "
                     "more --jobs than cores add no speed")
    lines.append("rates come from runs at the measured budgets; much longer runs (e.g. a growing EA "
                 "population, longer episodes as a policy learns) can be slower or faster per step")
    return lines


# -- measuring the table from finished runs --------------------------------------
def measure_rates(specs: list, results: str | Path, jobs: int, source: str = "") -> RateTable:
    """env steps / wall seconds per (task, label), summed over the finished runs of ``specs``."""
    from bench.run import provenance, store

    acc: dict[tuple[str, str], list[float]] = {}
    for s in specs:
        rd = store.run_dir(results, s.experiment, s.profile, s.run_id)
        if store.unfinished_reason(rd) is not None:   # the one definition of "finished"
            continue
        prov = json.loads((rd / "provenance.json").read_text())
        if prov.get("wall_s") and prov.get("env_steps"):
            a = acc.setdefault((s.task, s.label), [0.0, 0.0])
            a[0] += float(prov["env_steps"])
            a[1] += float(prov["wall_s"])
    if not acc:
        raise RateTableError(f"no finished runs of this spec under {results}: run it first")
    rates: dict[str, dict[str, float]] = {}
    for (task, label), (steps, wall) in acc.items():
        rates.setdefault(task, {})[label] = round(steps / wall, 1)
    host = provenance.host()
    git = provenance.git_state()
    machine = {"host": host.get("hostname"), "cpu": host.get("cpu"), "cores": host.get("cpu_count"),
               "date": _dt.date.today().isoformat(), "commit": git.get("commit"), "dirty": git.get("dirty")}
    return RateTable(rates=rates, machine=machine, jobs=int(jobs), source=source)
