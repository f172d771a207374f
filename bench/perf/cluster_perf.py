"""``locobench perf cluster``: one run spread over simulated nodes against the same run on the local backend.

On a ``ray.cluster_utils.Cluster`` of a head and ``--nodes`` worker nodes (one CPU each) on this
machine, the same walker2d run (``--method ea`` or ``ppo``) is made twice through the runner: ``--backend local --jobs 1`` and
``--backend ray --run-cores N`` (its parallel part, the EA's population evaluation or PPO's
rollouts, on N actors of the worker nodes). Printed: both
wall times and rates, their ratio, whether the records agree (bench.run.merge.fingerprint), the
checkpoint cost and size from the spread run's provenance, and the cluster's round trip and
bandwidth (bench.perf.layout), from which the per-generation broadcast of the population follows.

The simulated nodes share this machine's cores, so the ratio says what the spread costs here (its
overheads), not what a real cluster gains; the planner's model (bench.run.cluster) is compared with
the measured spread run in the same output.
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

#: the measured runs: a budget a few times the start-up costs, several checkpoints
RUNS = {"ea": ("{population: 96, lockstep_batch: 16}", 150_000, 30_000),
        "ppo": ("{traj_per_batch: 32}", 120_000, 30_000)}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--method", choices=sorted(RUNS), default="ea", help="the method of the measured run")
    p.add_argument("--nodes", type=int, default=2, help="simulated worker nodes of one CPU each (default 2)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def _experiment(work: Path, method: str) -> Path:
    config, steps, every = RUNS[method]
    exp = work / f"perf-cluster-{method}.yaml"
    exp.write_text(f"name: perf-cluster-{method}\ntasks: [thesis/walker2d]\nmethods:\n  - method: {method}\n"
                   f"    config: {config}\nseeds: [0]\nprofiles:\n  smoke:\n    budget: {{env_steps: {steps}, "
                   f"eval_every: {steps}, eval_episodes: 1, checkpoint_every: {every}}}\n")
    return exp


def _timed(fn: Any) -> tuple[Any, float]:
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def measure(method: str, nodes: int) -> dict[str, Any]:
    """Both runs and the cluster's numbers (module doc)."""
    import ray
    from ray.cluster_utils import Cluster

    from bench.perf.layout import _probe
    from bench.run import runner, store
    from bench.run.merge import fingerprint

    with tempfile.TemporaryDirectory(prefix="locobench-perf-cluster-") as tmp:
        work = Path(tmp)
        exp = _experiment(work, method)
        local, local_s = _timed(lambda: runner.run_matrix(exp, "smoke", results=work / "local", backend="local",
                                                          jobs=1, progress=False))
        c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
        for _ in range(nodes):
            c.add_node(num_cpus=1, resources={"other": 1})
        ray.init(address=c.address, log_to_driver=False)
        try:
            c.wait_for_nodes()
            spread, spread_s = _timed(lambda: runner.run_matrix(exp, "smoke", results=work / "ray", backend="ray",
                                                                jobs=1, progress=False, run_cores=nodes))
            net = _probe(ray)
        finally:
            ray.shutdown()
            c.shutdown()
        (rid,) = local.states
        rds = [store.run_dir(work / r, exp.stem, "smoke", rid) for r in ("local", "ray")]
        provs = [json.loads((rd / "provenance.json").read_text()) for rd in rds]
        same = fingerprint(rds[0]) == fingerprint(rds[1])
        model = _model_seconds(exp, nodes)
    steps = int(provs[0]["env_steps"])
    return {"model_spread_wall_s": round(model, 2), "model_over_measured": round(model / provs[1]["wall_s"], 3),"method": method, "task": "thesis/walker2d", "nodes": nodes, "env_steps": steps,
            "local_wall_s": round(provs[0]["wall_s"], 2), "spread_wall_s": round(provs[1]["wall_s"], 2),
            "local_steps_per_s": round(steps / provs[0]["wall_s"], 1),
            "spread_steps_per_s": round(steps / provs[1]["wall_s"], 1),
            "rate_ratio": round(provs[0]["wall_s"] / provs[1]["wall_s"], 3), "records_identical": same,
            "matrix_wall_s": {"local": round(local_s, 1), "ray": round(spread_s, 1)},
            "checkpoint": provs[1].get("checkpoint"), "generations": provs[1].get("method", {}).get("generations"),
            "population_eval_s": provs[1].get("method", {}).get("population_eval_s"),
            "method_meta": provs[1].get("method", {}), **net}


def _model_seconds(exp: Path, cores: int) -> float:
    """The cluster planner's time for the spread run (bench.run.cluster, committed rate and layout tables)."""
    from bench.run import cluster, plan, runner

    (spec,) = runner.expand(exp, "smoke")
    m = cluster.model_run(spec, plan.load_rates(), cluster.load_layout())
    return m.seconds(cores)


def main(args: argparse.Namespace) -> int:
    out = measure(args.method, int(args.nodes))
    if args.json:
        print(json.dumps(out, sort_keys=True))
        return 0
    ck = out["checkpoint"] or {}
    print(f"{out['method']} on {out['task']}, {out['env_steps']:,} env steps: local {out['local_wall_s']} s, "
          f"spread over {out['nodes']} simulated nodes {out['spread_wall_s']} s (ratio {out['rate_ratio']}); "
          f"records identical: {out['records_identical']}")
    print(f"checkpoints: {ck.get('checkpoints_saved')} saved, {ck.get('checkpoint_save_s')} s in all, "
          f"{ck.get('checkpoint_bytes')} bytes each (last)")
    print(f"planner's model for the spread run: {out['model_spread_wall_s']} s ({out['model_over_measured']} x the "
          "measured time)")
    print(f"cluster: round trip {out['rtt_s'] * 1e3:.2f} ms, bandwidth {out['bandwidth_bytes_s'] / 1e6:.0f} MB/s, "
          f"actor start {out['actor_start_s']} s")
    return 0 if out["records_identical"] else 1
