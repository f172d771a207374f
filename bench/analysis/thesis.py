"""The thesis's task names, budgets and maxima, as the analysis reads them.

Appendix B's budgets come from :func:`algorithms.ppo.appendix_b_budget` (iterations x
trajectories per batch x steps per trajectory), the one place that holds those numbers.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

DP, WALKER, QUAD, HUMANOID = ("thesis/double_pendulum", "thesis/walker2d", "thesis/quadruped", "thesis/humanoid")
THESIS_TASKS = (DP, WALKER, QUAD, HUMANOID)


def thesis_budgets() -> dict[str, int]:
    """Appendix B's env-step budget per thesis task."""
    from algorithms.ppo import appendix_b_budget

    return {t: appendix_b_budget(t) for t in THESIS_TASKS}


def max_return_of(tables: Any, task: str) -> float | None:
    """The task's theoretical maximum: tasks.registry's ``max_return``, else the runs' spec.json; None if neither."""
    from tasks.registry import TaskArgumentError, get_task

    try:
        mr = get_task(task).max_return
    except TaskArgumentError:  # not a task of this installation: the runs' own record may still say
        mr = None
    if mr is not None:
        return float(mr)
    for d in tables.runs[tables.runs.task == task]["run_dir"]:
        try:
            spec = json.loads((Path(d) / "spec.json").read_text())
        except (OSError, ValueError):
            continue
        for src in (spec, spec.get("config") or {}, spec.get("task_spec") or {}):
            if src.get("max_return") is not None:
                return float(src["max_return"])
    return None
