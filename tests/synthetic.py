"""Synthetic results directories in the exact CONTRACTS.md layout, for tests only.

Records are written with the runner's own writer (:func:`bench.run.store.write_record`),
so :func:`bench.run.store.unfinished_reason` judges them as it judges real runs.

Nothing here trains: curves are saturating exponentials with seeded noise, so a
test can build a matrix whose statistics it knows in advance (who wins, by how
much, when a threshold is reached).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np
import pandas as pd

from bench.run import store

#: The thesis tasks and the theoretical/typical return levels the synthetic matrix uses.
THESIS_TASKS = ("thesis/double_pendulum", "thesis/walker2d", "thesis/quadruped", "thesis/humanoid")


@dataclasses.dataclass
class SynthRun:
    """One synthetic run: the curve is ``final * (1 - exp(-steps / tau)) + noise``."""

    task: str
    method: str
    seed: int
    final: float
    tau: float = 2e4
    label: str | None = None
    variant: str = "ffnn"
    budget: int = 100_000
    eval_every: int = 5_000
    noise: float = 0.02
    state: str = "done"
    #: hybrid: (niche_id, final return) per candidate; EA: number of niches.
    candidates: Sequence[tuple[int, float]] = ()
    niches: int = 0
    #: "ok", "no-status", "bad-curve", "bad-status", "running"
    corrupt: str = "ok"
    step_jitter: int = 0
    policy: dict[str, np.ndarray] | None = None
    wall_s: float = 60.0
    #: env steps past the budget of the final evaluation (0: within budget)
    over_budget: int = 0
    #: spec.json overrides (e.g. another run_id for a stale record)
    run_id: str | None = None
    #: env steps the run trained (the curve ends there; status.json env_steps_used); None: the budget
    steps_used: int | None = None
    #: status.json stopped_by ("env_steps", "wall_s", "method"); None: not written
    stopped_by: str | None = None
    #: the budget's wall_s limit in spec.json (None: no limit)
    wall_limit: float | None = None
    #: a record from before status.json had env_steps_used/stopped_by: steps_used goes to
    #: provenance.json env_steps instead
    legacy: bool = False
    #: write validation returns (status.json final_validation_mean; candidates' final_validation): the
    #: evaluation return plus validation_noise x |final| x N(0, 1) (seeded), as another set of episodes gives
    validation: bool = True
    validation_noise: float = 0.01


def run_id_of(r: SynthRun, experiment: str, profile: str) -> str:
    key = json.dumps([experiment, profile, r.task, r.method, r.label or r.method, r.variant, r.seed,
                      r.budget], sort_keys=True)
    return hashlib.sha1(key.encode()).hexdigest()[:12]


def _curve(r: SynthRun, rng: np.random.Generator, final: float, start: int = 0, tag: str = "main") -> pd.DataFrame:
    hi = r.budget if r.steps_used is None else r.steps_used
    steps = np.arange(start, hi + 1, r.eval_every, dtype=np.int64)
    if r.steps_used is not None and steps[-1] != hi:
        steps = np.append(steps, np.int64(hi))
    if r.over_budget:
        steps[-1] = r.budget + r.over_budget
    if r.step_jitter:
        jit = rng.integers(0, r.step_jitter + 1, size=steps.size)
        jit[0] = 0
        steps = np.minimum(steps + jit, r.budget + r.over_budget)
        steps = np.maximum.accumulate(steps)
    level = final * (1.0 - np.exp(-(steps - start) / r.tau))
    noise = r.noise * abs(final) * rng.standard_normal(steps.size)
    mean = level + noise
    mean[-1] = final + r.noise * abs(final) * rng.standard_normal() * 0.1
    std = np.abs(0.05 * mean) + 1e-3
    return pd.DataFrame({
        "curve": tag, "env_steps": steps, "wall_s": steps / max(1, r.budget) * r.wall_s,
        "return_mean": mean, "return_std": std, "return_min": mean - 2 * std, "return_max": mean + 2 * std,
        "length_mean": np.full(steps.size, 100.0),
        "generation": np.arange(steps.size, dtype=np.int64) if r.method in ("ea", "hybrid") else -1,
        "iteration": np.arange(steps.size, dtype=np.int64),
    })


def write_run(root: Path, r: SynthRun, experiment: str = "synthetic", profile: str = "smoke") -> Path:
    """Write one run under ``root/<experiment>/<profile>/runs/<run_id>/``; return its directory."""
    rid = r.run_id or run_id_of(r, experiment, profile)
    d = Path(root) / experiment / profile / "runs" / rid
    (d / "extras").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(int(hashlib.sha1(rid.encode()).hexdigest()[:8], 16))
    vrng = np.random.default_rng([int(hashlib.sha1(rid.encode()).hexdigest()[:8], 16), 1])  # validation draws
    label = r.label or r.method
    spec = {
        "run_id": rid, "experiment": experiment, "profile": profile, "task": r.task, "method": r.method,
        "label": label, "variant": r.variant, "seed": r.seed,
        "config": {"policy": r.variant},
        "budget": {"env_steps": r.budget, "wall_s": r.wall_limit, "eval_every": r.eval_every, "eval_episodes": 5},
        "versions": {"locobench": "0.1.0", "synthetic": "1"},
    }
    files: dict[str, bytes] = {"spec.json": store.json_bytes(spec)}
    files["provenance.json"] = store.json_bytes({
        "versions": {"locobench": "0.1.0", "python": "3.11", "mujoco": "synthetic", "numpy": np.__version__},
        "git_commit": "0" * 40, "git_dirty": False, "host": "synthetic-host", "cpu": "synthetic cpu",
        "start": "2024-01-01T00:00:00", "end": "2024-01-01T00:01:00", "wall_s": r.wall_s,
        "cpu_s": r.wall_s, "steps_per_s": r.budget / r.wall_s,
        **({"env_steps": r.steps_used} if r.legacy and r.steps_used is not None else {})})
    curve = _curve(r, rng, r.final)
    cand_rows = []
    if r.candidates:
        handoff = int(r.budget * 0.3)
        for k, (niche, fin) in enumerate(r.candidates):
            c = _curve(r, rng, fin, start=handoff - handoff % r.eval_every, tag=f"candidate-{k}")
            c["ppo_steps"] = c["env_steps"] - c["env_steps"].iloc[0]
            curve = pd.concat([curve, c], ignore_index=True)
            cand_rows.append({"candidate": k, "niche_id": int(niche), "niche_rank": k,
                              "ea_fitness": float(0.3 * fin + 100 * k), "handoff_return": float(0.3 * fin),
                              "final_return": float(c["return_mean"].iloc[-1]), "curve": f"candidate-{k}",
                              "ea_steps": handoff})
            if r.validation:
                cand_rows[-1]["final_validation"] = float(
                    c["return_mean"].iloc[-1] + r.validation_noise * abs(fin) * vrng.standard_normal())
        files["extras/candidates.parquet"] = _pq(pd.DataFrame(cand_rows))
    if r.niches:
        rows = []
        n_gen = 10
        for g in range(n_gen):
            n_alive = max(1, r.niches - g // 3)
            for nid in range(n_alive):
                best = r.final * (1 - np.exp(-(g + 1) / 3)) * (1 - 0.1 * nid)
                rows.append({"generation": g, "env_steps": int((g + 1) * r.budget / n_gen), "niche_id": nid,
                             "size": 128 // n_alive, "best": best, "mean": 0.8 * best, "std": 0.1 * abs(best),
                             "mean_dist_to_others": 5.0 + nid, "min_dist_to_others": 4.0})
        files["extras/niches.parquet"] = _pq(pd.DataFrame(rows))
    files["curve.parquet"] = b"not a parquet file" if r.corrupt == "bad-curve" else _pq(curve)
    files["scalars.parquet"] = _pq(pd.DataFrame({"env_steps": [r.budget], "wall_s": [r.wall_s], "loss": [0.1]}))
    files["policy.npz"] = store.npz_bytes(r.policy if r.policy is not None else {"flat": np.zeros(1)})
    final_mean = float(curve[curve["curve"] == "main"]["return_mean"].iloc[-1])
    if r.corrupt in ("no-status", "running"):
        for rel, data in files.items():
            store.atomic_write_bytes(d / rel, data)
        return d
    if r.corrupt == "bad-status":
        for rel, data in files.items():
            store.atomic_write_bytes(d / rel, data)
        (d / "status.json").write_text("{not json")
        return d
    status = {"state": r.state, "error": None if r.state == "done" else "synthetic failure",
              "traceback": None, "final_return_mean": final_mean if r.state == "done" else None}
    if r.validation and r.state == "done":
        status["final_validation_mean"] = final_mean + r.validation_noise * abs(r.final) * float(vrng.standard_normal())
    if not r.legacy:
        if r.steps_used is not None:
            status["env_steps_used"] = int(r.steps_used)
        if r.stopped_by is not None:
            status["stopped_by"] = r.stopped_by
    if r.corrupt == "bad-curve":  # status lists a file that does not parse, as a torn write would leave
        store.write_record(d, files, status)
        return d
    store.write_record(d, files, status)
    return d


def _pq(df: pd.DataFrame) -> bytes:
    import io

    buf = io.BytesIO()
    df.to_parquet(buf)
    return buf.getvalue()


def write_runs(root: Path, runs: Iterable[SynthRun], experiment: str = "synthetic",
               profile: str = "smoke") -> Path:
    """Write several runs; return ``root/<experiment>/<profile>``."""
    for r in runs:
        write_run(root, r, experiment, profile)
    return Path(root) / experiment / profile


def thesis_like_runs(seeds: int = 3, budget: int = 100_000, corrupt: bool = True) -> list[SynthRun]:
    """A full thesis matrix whose outcomes follow the thesis (plus one failed and one corrupt run).

    Double pendulum: EA and PPO both reach 7200 (EA faster); walker2d: PPO beats EA,
    the best hybrid candidate beats PPO, its worst is far worse, RNN beats FFNN;
    quadruped: all alike; humanoid: EA == PPO == hybrid (fig 5.10's reading).
    """
    out: list[SynthRun] = []
    dp, w, q, h = THESIS_TASKS
    for s in range(seeds):
        j = 0.01 * (s - (seeds - 1) / 2)  # small, symmetric seed-to-seed spread
        out += [
            SynthRun(dp, "ea", s, 7200 * (1 + j / 10), tau=3e3, niches=4, step_jitter=700),
            SynthRun(dp, "ppo", s, 7200 * (1 + j / 10), tau=2e4),
            SynthRun(w, "ea", s, 3000 * (1 + j), niches=5, step_jitter=700),
            SynthRun(w, "ea", s, 3600 * (1 + j), label="ea_rnn", variant="rnn", niches=5, step_jitter=700),
            SynthRun(w, "ppo", s, 7000 * (1 + j)),
            SynthRun(w, "hybrid", s, 8000 * (1 + j), candidates=[(0, 8000 * (1 + j)), (2, 6500), (3, 2000)]),
            SynthRun(q, "ea", s, 1500 * (1 + 5 * j), niches=3, step_jitter=700),
            SynthRun(q, "ppo", s, 1500 * (1 - 5 * j)),
            SynthRun(q, "hybrid", s, 1500 * (1 + 5 * j * (-1) ** s), candidates=[(0, 1500), (1, 1400)]),
            SynthRun(h, "ea", s, 400 * (1 + j), niches=6, step_jitter=700),
            SynthRun(h, "ppo", s, 400 * (1 + 5 * j)),
            SynthRun(h, "hybrid", s, 400 * (1 - 5 * j), candidates=[(0, 400), (1, 380)]),
        ]
    if corrupt:
        out += [SynthRun(dp, "ppo", seeds, 7000, state="failed"),
                SynthRun(w, "ppo", seeds, 7000, corrupt="bad-curve")]
    return out


def make_thesis_results(root: Path, experiment: str = "thesis-synthetic", profile: str = "smoke", seeds: int = 3,
                        corrupt: bool = True, budget: int = 100_000) -> Path:
    """Write :func:`thesis_like_runs` under ``root``; return ``root/<experiment>/<profile>``.

    The default experiment name is not a real experiment: under ``thesis/smoke`` the readers bind to
    the real thesis expansion (:func:`bench.analysis.aggregate.load_tables`), whose run ids these
    synthetic records do not have, so every folder would be stale."""
    return write_runs(root, thesis_like_runs(seeds, budget, corrupt), experiment, profile)


def write_spec_runs(root: Path, experiment: str | Path, profile: str, finals: dict[tuple[str, str], float],
                    **kw: Any) -> tuple[Path, list]:
    """Synthetic records under the run ids the experiment's current expansion gives (task, label and
    budget from each RunSpec; final return ``finals[(task, label)]``, seed-spread 1%); returns
    (``root/<name>/<profile>``, the RunSpecs). Cells missing from ``finals`` are not written."""
    from bench.run.runner import expand

    specs = expand(experiment, profile)
    for s in specs:
        if (s.task, s.label) not in finals:
            continue
        b = int(s.budget["env_steps"])
        write_run(root, SynthRun(s.task, s.method, s.seed, finals[(s.task, s.label)] * (1 + 0.01 * s.seed),
                                 label=s.label, variant=s.variant or "ffnn", budget=b,
                                 eval_every=int(s.budget.get("eval_every") or b // 4), run_id=s.run_id, **kw),
                  specs[0].experiment, profile)
    return Path(root) / specs[0].experiment / profile, specs
