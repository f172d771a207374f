"""The hybrid's candidates as parallel Ray tasks, replayed into the run's record bit for bit.

After the EA phase and the selection, the K candidates of a ``candidate_budget: each`` run are
independent but for three things the serial path shares: the meter (a candidate's
:meth:`~algorithms.hybrid._Candidates.allocation` reads it), the global ``env_steps`` stamps of its
rows, and the ``main`` curve's point after each candidate. When
:func:`algorithms.hybrid.candidates_in_parallel` holds, every allocation is exactly P whatever the
other candidates cost, so a candidate's numbers do not depend on its predecessors. Then each
candidate runs as a task (:func:`_run_candidate`) on a budget of its own whose meter starts at 0,
with a log of its own; the driver keeps up to ``cores`` tasks in flight and takes their results in
candidate order, replaying each (:func:`replay`) into the run's log and meter with every step stamp
shifted by the run's meter count at that candidate's start in the serial order. The record -- curve
rows (their ``ppo_steps`` clock is relative already), scalars, the ``candidates`` and ``validation``
rows, the main curve, the returned policy and the meter -- is then the serial run's, bit for bit; the
``wall_s`` columns say when (the driver's elapsed time at the task's dispatch plus the task's own).

A task's nets run with one torch thread and torch seeded by the run's seed, as ``hybrid.train`` runs
the serial path; every other random stream of a candidate is seeded from the run seed and its index.
"""
from __future__ import annotations

import collections
import dataclasses
from collections.abc import Iterator
from typing import Any

from algorithms.base import Budget, Layout, RunLog, StepMeter
from algorithms.policies import NetworkPolicy

#: CPUs a candidate's task asks Ray for; its PPO steps its vector env on that many processes unless the
#: config names ``ppo.workers`` (the numbers do not depend on the number of workers)
TASK_CPUS = 1
#: step-stamped columns of the rows a task returns, shifted by the candidate's start on replay
_STAMPED = ("env_steps",)
_ROW_STAMPED = ("env_steps_start", "env_steps_end")


@dataclasses.dataclass(frozen=True)
class _Job:
    """What a task needs of the run to play one candidate as the serial path would."""

    task: Any
    env_factory: Any
    evaluator: Any
    seed: int
    cfg: dict
    plan: Any
    spec: Any
    ea_used: int
    n: int
    val_seeds: list[int]
    eval_every: int
    eval_episodes: int
    rollout_cores: int = 1   # > 1: the candidate's PPO spreads its rollouts over that many Ray actors


def _run_candidate(job: _Job, c: Any) -> dict:
    """One candidate from hand-off to final validation on a budget of its own (meter at 0, limit its worst
    case 2 x ``validation_one`` + P), its PPO's rollouts on ``job.rollout_cores`` Ray actors when that is
    more than one (:mod:`algorithms.ppo_rollout_ray`: the same rows); what :func:`replay` needs."""
    from algorithms.hybrid import _Candidates
    from algorithms.torch_private import torch_scope

    p = job.plan
    worst = 2 * p.validation_one + p.ppo_budget
    layout = Layout("ray", cores=int(job.rollout_cores)) if job.rollout_cores > 1 else Layout()
    budget = Budget(env_steps=worst, eval_every=job.eval_every, eval_episodes=job.eval_episodes,
                    meter=StepMeter(worst), layout=layout).bind(job.env_factory)
    log = RunLog(budget, job.evaluator)
    ppo_cfg = {**job.cfg["ppo"], "workers": job.cfg["ppo"].get("workers") or TASK_CPUS}
    run = _Candidates(job.task, budget, job.seed, {**job.cfg, "ppo": ppo_cfg}, p, log, job.spec, job.ea_used, job.n,
                      job.val_seeds)
    with torch_scope(threads=1, seed=job.seed):
        policy, final_val = run.run(c, alloc=p.ppo_budget)
    return {"policy": policy, "final_val": final_val, "rows": run.rows, "val_rows": run.val_rows,
            "finals": run.finals, "log": log.state_dict(), "count": int(budget.meter.count),
            "closed": bool(budget.meter.closed)}


def _shift(row: dict, cols: tuple[str, ...], by: int) -> dict:
    return {**row, **{k: int(row[k]) + by for k in cols if k in row}}


def _merge_meta(meta: dict, theirs: dict) -> None:
    """A candidate's provenance notes into the run's: its spread-rollout counts added to the earlier
    candidates' (``ppo_rollout``), anything else as the serial path leaves it (the later value)."""
    for k, v in theirs.items():
        if k == "ppo_rollout" and k in meta:
            v = {**v, **{n: meta[k].get(n, 0) + v.get(n, 0) for n in ("spread_batches", "lost_actors")}}
        meta[k] = v


def replay(run: Any, out: dict, wall0: float) -> tuple[NetworkPolicy, float]:
    """Append a task's result to the run (``run``: the driver's ``_Candidates``) as if it had run there now:
    its step stamps shifted by the run's meter count, its wall times by ``wall0`` (the driver's elapsed
    seconds at dispatch); the run's meter advanced by the candidate's steps."""
    log, meter, off = run.log, run.budget.meter, int(run.budget.meter.count)
    st = out["log"]
    for row in st["curve"]:
        row = {**_shift(row, _STAMPED, off), "wall_s": float(row["wall_s"]) + wall0}
        log.curve.append(row)
        if log.on_record is not None:
            log.on_record(row)
    log.scalar_rows.extend({**_shift(r, _STAMPED, off), "wall_s": float(r["wall_s"]) + wall0}
                           for r in st["scalar_rows"])
    for name, rows in st["extras"].items():
        log.extra(name, [_shift(r, _STAMPED, off) for r in rows])
    _merge_meta(log.meta, st["meta"])
    for curve, (origin, every, column) in st["clock"].items():
        log._clock[curve] = (int(origin) + off, every, column)
    for curve, nxt in st["next_eval"].items():
        log._next_eval[curve] = int(nxt) + off
    run.rows.extend(_shift(r, _ROW_STAMPED, off) for r in out["rows"])
    run.val_rows.extend(_shift(r, _STAMPED, off) for r in out["val_rows"])
    run.finals.update(out["finals"])
    meter.add(out["count"])
    if out["closed"]:
        meter.close()
    return out["policy"], out["final_val"]


def make_job(run: Any, rollout_cores: int = 1) -> _Job:
    """The part of the run (``run``: the driver's ``_Candidates``) that every candidate's task reads."""
    b = run.budget
    return _Job(run.task, b._env_factory, run.log.evaluator, run.seed, run.cfg, run.plan, run.spec, run.ea_used,
                run.n, list(run.val_seeds), int(b.eval_every), int(b.eval_episodes), int(rollout_cores))


def rollout_share(cores: int, in_flight: int) -> int:
    """Rollout actors per candidate task when ``in_flight`` tasks share ``cores``: each task's own core (its
    learner) counted, the rest split evenly; 1 (rollouts in the task itself) when no core is left over."""
    return max(1, (int(cores) - int(in_flight)) // max(1, int(in_flight)))


def run_candidates(run: Any, cands: list[Any], cores: int) -> Iterator[tuple[NetworkPolicy, float]]:
    """The candidates as Ray tasks, up to ``cores`` at once, replayed in candidate order (module doc); yields
    each one's (policy, final validation) after its replay, as the serial loop does. With more cores than
    candidates, each task spreads its PPO's rollouts over its share of them (:func:`rollout_share`; the
    numbers are the same)."""
    import ray

    if not ray.is_initialized():
        raise RuntimeError("the hybrid's parallel candidates need a running Ray instance (ray.init), as the "
                           "harness's Ray backend starts")
    b = run.budget
    in_flight = max(1, min(len(cands), int(cores)))
    job = ray.put(make_job(run, rollout_cores=rollout_share(int(cores), in_flight)))
    remote = ray.remote(num_cpus=TASK_CPUS)(_run_candidate)   # a task lost with its node is retried: same numbers
    todo, pending = collections.deque(cands), collections.deque()
    while todo or pending:
        while todo and len(pending) < in_flight:
            pending.append((remote.remote(job, todo.popleft()), float(b.elapsed())))
        ref, wall0 = pending.popleft()
        yield replay(run, ray.get(ref), wall0)
