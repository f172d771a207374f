"""``locobench perf cluster``: one run spread over simulated nodes against the same run on the local backend.

On a ``ray.cluster_utils.Cluster`` of a head and ``--nodes`` worker nodes (one CPU each) on this
machine, the same walker2d run (``--method ea`` or ``ppo``) is made three times through the runner:
``--backend local --run-cores 1`` (one core), ``--backend local --run-cores N`` and ``--backend ray
--run-cores N`` (its parallel part, the EA's population evaluation or PPO's rollouts, on N actors).
Printed: the wall times and rates, the local-to-spread ratio, whether the three records agree
(bench.run.merge.fingerprint), the spread run's checkpoint cost and size, the cluster's round trip,
bandwidth, actor start and cost of one synchronisation (bench.perf.layout).

And the check of the planner's model (bench.run.cluster): :func:`bench.run.cluster.model_from_run`
predicts the spread run from the one-core run's own numbers (its wall time, the part it spent in
what a spread run hands to actors, its synchronisations) and this cluster's probes; printed next to
the measured spread run, with whether it is within 2x. The simulated nodes share this machine's
cores with the driver and the raylets, so the spread part gains less than N here than on N real
nodes: the model (which assumes a core per actor) is expected to be optimistic on this machine.
"""
from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path
from typing import Any

#: the measured runs: budgets at which the spread part dominates (the EA's end-of-budget rounds start at
#: population x horizon = 96k steps, PPO's local tail is traj_per_batch x horizon = 64k), several checkpoints
RUNS = {"ea": ("{population: 96, lockstep_batch: 16}", 600_000, 150_000),
        "ppo": ("{traj_per_batch: 32}", 400_000, 100_000)}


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


def measure(method: str, nodes: int) -> dict[str, Any]:
    """The three runs and the cluster's numbers (module doc)."""
    import ray
    from ray.cluster_utils import Cluster

    from bench.perf.layout import _probe
    from bench.run import runner, store
    from bench.run.merge import fingerprint

    with tempfile.TemporaryDirectory(prefix="locobench-perf-cluster-") as tmp:
        work = Path(tmp)
        exp = _experiment(work, method)
        for name, cores in (("one core", 1), ("local", nodes)):
            runner.run_matrix(exp, "smoke", results=work / name, backend="local", jobs=1, progress=False,
                              run_cores=cores)
        c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
        for _ in range(nodes):
            c.add_node(num_cpus=1, resources={"other": 1})
        ray.init(address=c.address, log_to_driver=False)
        try:
            c.wait_for_nodes()
            runner.run_matrix(exp, "smoke", results=work / "ray", backend="ray", jobs=1, progress=False,
                              run_cores=nodes)
            net = _probe(ray, actors=nodes)
        finally:
            ray.shutdown()
            c.shutdown()
        (spec,) = runner.expand(exp, "smoke")
        rds = {r: store.run_dir(work / r, exp.stem, "smoke", spec.run_id) for r in ("one core", "local", "ray")}
        provs = {r: json.loads((rd / "provenance.json").read_text()) for r, rd in rds.items()}
        same = len({fingerprint(rd) for rd in rds.values()}) == 1
    return _summary(method, nodes, spec, provs, net, same)


def _summary(method: str, nodes: int, spec: Any, provs: dict, net: dict, same: bool) -> dict[str, Any]:
    """The measured numbers, and the planner's model of the spread run (bench.run.cluster.model_from_run)
    with its terms from the one-core run and this cluster's probes."""
    import dataclasses

    from bench.run import cluster, plan

    lay = dataclasses.replace(cluster.load_layout(), **{k: net[k] for k in ("rtt_s", "bandwidth_bytes_s",
                                                                              "actor_start_s", "ea_call_s",
                                                                              "ppo_call_s")})
    m = cluster.model_from_run(spec, provs["one core"], nodes, lay)
    model, measured = m.seconds(nodes), float(provs["ray"]["wall_s"])
    planner = cluster.model_run(spec, plan.load_rates(), cluster.load_layout())   # the committed tables' terms
    steps = int(provs["local"]["env_steps"])
    wall = {r: round(float(p["wall_s"]), 2) for r, p in provs.items()}
    return {"method": method, "task": spec.task, "nodes": nodes, "env_steps": steps,
            "one_core_wall_s": wall["one core"], "local_wall_s": wall["local"], "spread_wall_s": wall["ray"],
            "local_steps_per_s": round(steps / wall["local"], 1), "spread_steps_per_s": round(steps / wall["ray"], 1),
            "rate_ratio": round(wall["local"] / wall["ray"], 3), "records_identical": same,
            "model_spread_wall_s": round(model, 2), "model_over_measured": round(model / measured, 3),
            "model_within_2x": 0.5 <= model / measured <= 2.0,
            # the no-speedup guess (the one-core time) against the same measurement, for scale
            "no_speedup_over_measured": round(wall["one core"] / measured, 3),
            # the planner's own terms (committed rate and layout tables): its speedup against the measured one
            "planner_speedup": round(planner.seconds(1) / planner.seconds(nodes), 3),
            "measured_speedup": round(wall["one core"] / measured, 3),
            "model_terms": {"serial_s": round(m.serial_s, 3), "parallel_s": round(m.single_s - m.serial_s, 3),
                            "syncs": m.syncs, "sync_s": round(m.sync_at(nodes), 5), "start_s": round(m.start_s, 3)},
            "checkpoint": provs["ray"].get("checkpoint"), "method_meta": provs["ray"].get("method", {}),
            "one_core_meta": provs["one core"].get("method", {}), **net}


def _model_note(out: dict) -> str:
    t = out["model_terms"]
    return (f"planner's model of the spread run (terms from the one-core run, {out['one_core_wall_s']} s): serial "
            f"{t['serial_s']} s + parallel {t['parallel_s']} s / {out['nodes']} + {t['syncs']} syncs x "
            f"{t['sync_s'] * 1e3:.1f} ms + actor start {t['start_s']} s = {out['model_spread_wall_s']} s, "
            f"{out['model_over_measured']} x the measured {out['spread_wall_s']} s "
            f"({'within' if out['model_within_2x'] else 'NOT within'} 2x; the one-core time as a no-speedup guess: "
            f"{out['no_speedup_over_measured']} x). The planner's own terms (committed tables) predict a speedup of "
            f"{out['planner_speedup']} over one core; measured: {out['measured_speedup']}")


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
    print(_model_note(out))
    print(f"cluster: round trip {out['rtt_s'] * 1e3:.2f} ms, bandwidth {out['bandwidth_bytes_s'] / 1e6:.0f} MB/s, "
          f"actor start {out['actor_start_s']} s; one synchronisation: EA {out['ea_call_s'] * 1e3:.1f} ms, "
          f"PPO {out['ppo_call_s'] * 1e3:.1f} ms")
    return 0 if out["records_identical"] and out["model_within_2x"] else 1
