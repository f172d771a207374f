"""``locobench perf layout``: the numbers the cluster planner (bench.run.cluster) models runs with.

Measured here, each in the same invocation:

* per thesis task, one EA run of about ``--seconds`` of work (the rate table's rate times it): the
  share of its wall time outside the population evaluation (provenance ``method``), its env
  steps per generation and its mean population;
* per thesis task, ``locobench perf ppo --task T --workers 1``: the learner's share of a PPO run on
  one core (the part that stays serial when rollouts are spread);
* on a two-node ``ray.cluster_utils.Cluster`` on this machine: the round trip of an actor call, the
  object-store bandwidth between the nodes (a 32 MB array), the start of an actor, and the fixed
  cost of one synchronisation of a spread run on two actors (:func:`call_costs`: a population
  evaluation, a PPO rollout batch; ``--cluster-only`` measures just these and keeps the rest).

It writes ``bench/experiments/layout.json`` (``--out``) with the machine and the command.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

THESIS_TASKS = ("thesis/double_pendulum", "thesis/walker2d", "thesis/quadruped", "thesis/humanoid")
#: bytes moved in the bandwidth probe (large enough that the round trip is a small part of it)
PROBE_BYTES = 32 << 20
#: synchronisations timed per kind in :func:`call_costs`
CALL_PROBES = 15


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seconds", type=float, default=60.0,
                   help="work per EA measurement run, at the committed rates (default 60)")
    p.add_argument("--tasks", nargs="*", default=list(THESIS_TASKS), help="thesis tasks to measure")
    p.add_argument("--out", default=None, help="where to write the table (default: bench/experiments/layout.json)")
    p.add_argument("--cluster-only", action="store_true",
                   help="measure only the cluster's numbers (round trip, bandwidth, actor start, one "
                        "synchronisation's cost) and keep the table's EA and PPO numbers")
    p.add_argument("--json", action="store_true", help="print the table as JSON")


def ea_numbers(task: str, seconds: float, results: Path) -> dict[str, float]:
    """One EA run of ``seconds`` of work on ``task`` through the runner: serial share, steps per
    generation, mean population."""
    import pandas as pd

    from bench.run import plan, runner, store

    rate = plan.load_rates().rate(task, "ea", "ea")
    steps = int(rate * seconds)
    exp = results / f"layout-{task.split('/')[-1]}.yaml"
    exp.write_text(f"name: layout-{task.split('/')[-1]}\ntasks: [{task}]\nmethods:\n  - method: ea\nseeds: [0]\n"
                   f"profiles:\n  smoke:\n    budget: {{env_steps: {steps}, eval_every: {steps}, eval_episodes: 1}}\n")
    res = runner.run_matrix(exp, "smoke", results=results, backend="local", jobs=1, progress=False)
    (rid,) = res.states
    rd = store.run_dir(results, f"layout-{task.split('/')[-1]}", "smoke", rid)
    prov = json.loads((rd / "provenance.json").read_text())
    meta = prov.get("method", {})
    sc = pd.read_parquet(rd / "scalars.parquet")
    wall = float(prov["wall_s"])
    return {"serial_share": round(1.0 - float(meta["population_eval_s"]) / wall, 4),
            "steps_per_generation": round(float(sc["eval_steps"].mean()), 1),
            "population": round(float(sc["population"].mean()), 1), "env_steps": steps, "wall_s": round(wall, 2)}


def ppo_learner_share(task: str) -> float:
    out = subprocess.run([sys.executable, "-m", "bench.cli", "perf", "ppo", "--task", task, "--workers", "1",
                          "--json"], capture_output=True, text=True, check=True)
    d = json.loads(out.stdout.strip().splitlines()[-1])
    return round(float(d["learner_s"]) / (float(d["learner_s"]) + float(d["rollout_s"])), 4)


def ray_numbers() -> dict[str, float]:
    """Round trip, inter-node bandwidth and actor start on a two-node cluster on this machine."""
    import ray
    from ray.cluster_utils import Cluster

    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "resources": {"head": 1}})
    c.add_node(num_cpus=1, resources={"other": 1})
    ray.init(address=c.address, log_to_driver=False)
    try:
        c.wait_for_nodes()
        return _probe(ray, actors=2)   # one actor per node for the synchronisations
    finally:
        ray.shutdown()
        c.shutdown()


def _probe(ray: Any, actors: int = 1) -> dict[str, float]:
    """Round trip, bandwidth and actor start (an echo actor on another node), and the cost of one
    synchronisation on ``actors`` actors (:func:`call_costs`)."""
    @ray.remote(num_cpus=1, resources={"other": 1})
    class Echo:
        def ping(self) -> int:
            return 0

        def size(self, a: np.ndarray) -> int:
            return int(a.nbytes)

    t0 = time.perf_counter()
    actor = Echo.remote()
    ray.get(actor.ping.remote())
    start = time.perf_counter() - t0
    rtts = []
    for _ in range(50):
        t0 = time.perf_counter()
        ray.get(actor.ping.remote())
        rtts.append(time.perf_counter() - t0)
    rtt = float(np.median(rtts))
    moves = []
    for k in range(5):
        a = np.full(PROBE_BYTES // 8, float(k))
        t0 = time.perf_counter()
        ray.get(actor.size.remote(ray.put(a)))
        moves.append(time.perf_counter() - t0 - rtt)
    bandwidth = PROBE_BYTES / max(1e-6, float(np.median(moves)))
    ray.kill(actor)
    return {"rtt_s": round(rtt, 5), "bandwidth_bytes_s": round(bandwidth, -3), "actor_start_s": round(start, 3),
            **call_costs(actors)}


def _median_s(fn: Any, n: int) -> float:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def call_costs(actors: int, task: str = "thesis/walker2d", calls: int = CALL_PROBES) -> dict[str, float]:
    """The fixed cost of one synchronisation of a spread run on the running Ray instance: one population
    evaluation (the EA's generation: genomes out in chunks, returns back) and one PPO rollout batch
    (weights out, rows back), on ``actors`` actors, with episodes cut to one step (horizon 1) so that
    what is timed is the hand-out, the round trips and the gather, not the physics. The episodes still
    reset their envs (work a real call also does, inside its parallel part), and the cost is measured at
    ``actors`` actors but applied at any number: an upper bound of the fixed part, at this count. Medians
    of ``calls``."""
    from algorithms import ea
    from algorithms.base import Budget, RunLog
    from algorithms.population_eval import episode_seed
    from algorithms.population_ray import CHUNKS_PER_ACTOR, RayPopulationEvaluator
    from algorithms.ppo import PPO
    from algorithms.ppo_rollout_ray import RayRollout, actor_policy, flat_weights
    from algorithms.torch_private import torch_scope
    from tasks.registry import get_task

    spec_t = get_task(task)
    spec = ea.policy_spec(spec_t, ea.resolve_config(spec_t, {}))
    P = CHUNKS_PER_ACTOR * int(actors)   # one individual per chunk: every chunk a round trip
    X = spec.xavier(np.random.default_rng(0), P)
    seeds = np.array([[episode_seed(0, 0, i)] for i in range(P)])
    with RayPopulationEvaluator(spec_t.body(), spec, 1, actors=int(actors), batch=4) as ev:
        ev.evaluate(X, seeds)   # the actors started, their plans built
        ea_call = _median_s(lambda: ev.evaluate(X, seeds), calls)
    b = Budget(env_steps=10**12).bind(lambda s: spec_t.make_env(s))
    with torch_scope(threads=1, seed=0):
        ppo = PPO(spec_t, b, 0, None, RunLog(b))
    T, fixed, flat = int(ppo.cfg["traj_per_batch"]), ppo._fixed_sigma(None), flat_weights(ppo)
    with RayRollout(spec_t.body(), 1, actor_policy(ppo), int(actors), slots=ppo.n_envs) as rr:
        rr.collect(flat, fixed, 0, T)
        ppo_call = _median_s(lambda: rr.collect(flat, fixed, 0, T), calls)
    ppo.close()
    return {"ea_call_s": round(ea_call, 5), "ppo_call_s": round(ppo_call, 5), "call_actors": int(actors)}


def measure(tasks: list[str], seconds: float, work: Path) -> dict[str, Any]:
    from bench.run import provenance

    ea = {t: ea_numbers(t, seconds, work) for t in tasks}
    ppo = {t: ppo_learner_share(t) for t in tasks}
    host, git = provenance.host(), provenance.git_state()
    out = {"ea_serial_share": {t: v["serial_share"] for t, v in ea.items()},
           "ea_steps_per_generation": {t: v["steps_per_generation"] for t, v in ea.items()},
           "ea_population": {t: v["population"] for t, v in ea.items()},
           "ppo_learner_share": ppo, **ray_numbers(),
           "ea_runs": ea,
           "machine": {"host": host.get("hostname"), "cpu": host.get("cpu"), "cores": host.get("cpu_count"),
                       "date": time.strftime("%Y-%m-%d"), "commit": git.get("commit")},
           "source": f"locobench perf layout --seconds {seconds:g} (EA runs of that much work at the committed "
                     "rates; perf ppo --workers 1; a two-node ray.cluster_utils.Cluster on this machine)"}
    return out


def main(args: argparse.Namespace) -> int:
    import tempfile

    from bench.run.cluster import LAYOUT

    out = Path(args.out) if args.out else LAYOUT
    if args.cluster_only:
        table = json.loads(LAYOUT.read_text())
        table.update(ray_numbers())
        table["cluster_source"] = (f"locobench perf layout --cluster-only, {time.strftime('%Y-%m-%d')} (a two-node "
                                   "ray.cluster_utils.Cluster on this machine)")
    else:
        with tempfile.TemporaryDirectory(prefix="locobench-layout-") as tmp:
            table = measure(list(args.tasks), float(args.seconds), Path(tmp))
    out.write_text(json.dumps(table, indent=1, sort_keys=True) + "\n")
    if args.json:
        print(json.dumps(table, sort_keys=True))
    else:
        print(f"wrote {out}: " + json.dumps({k: table[k] for k in ("ea_serial_share", "ppo_learner_share", "rtt_s",
                                                                   "bandwidth_bytes_s", "actor_start_s",
                                                                   "ea_call_s", "ppo_call_s")}))
    return 0
