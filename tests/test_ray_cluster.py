"""Intra-run parallelism on a Ray cluster of several nodes on this machine (``ray.cluster_utils.Cluster``).

``make test`` runs the parity checks; ``make test-slow`` adds a node removed mid-run and a Ray driver
killed mid-run (each about a minute here).

The EA's population evaluation over Ray actors gives the local evaluator's returns bit for bit,
whatever the number of actors, and still does when a worker node is removed mid-run.
"""
from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray")

from algorithms.policies import PolicySpec  # noqa: E402
from algorithms.population_eval import PopulationEvaluator, episode_seed  # noqa: E402
from algorithms.population_ray import RayPopulationEvaluator  # noqa: E402
from tasks.registry import get_task  # noqa: E402

TASK = "thesis/walker2d"


ROOT = Path(__file__).resolve().parents[1]


def _population(p: int, episodes: int, generation: int):
    task = get_task(TASK)
    spec = PolicySpec.make(task.layers, "ffnn", dtype="float32")
    rng = np.random.default_rng(generation)
    flats = spec.xavier(rng, n=p) * rng.uniform(0.5, 2.0, size=(p, 1))
    seeds = np.array([[episode_seed(7, generation, i, e) for e in range(episodes)] for i in range(p)])
    priority = rng.uniform(50, 100, size=p)
    return task, spec, flats, seeds, priority


def _local(task, spec, flats, seeds, priority, record=None):
    with PopulationEvaluator(task.body(), spec, task.horizon, workers=1) as ev:
        return ev.evaluate(flats, seeds, record, priority)


@pytest.mark.parametrize("actors", [1, 3])
def test_ray_actors_give_the_local_returns_bit_for_bit(cluster, actors):
    task, spec, flats, seeds, priority = _population(96, 2, generation=1)
    want = _local(task, spec, flats, seeds, priority, record=(20, 3))
    with RayPopulationEvaluator(task.body(), spec, task.horizon, actors=actors, batch=16) as ev:
        got = ev.evaluate(flats, seeds, (20, 3), priority)
        assert ev.lost == 0
    assert np.array_equal(got.returns, want.returns) and np.array_equal(got.lengths, want.lengths)
    assert all(np.array_equal(a, b) for a, b in zip(got.observations, want.observations))


EA_EXPERIMENT = """
name: ray-layout
tasks: [thesis/walker2d]
methods:
  - method: ea
    config: {lockstep_batch: 16}
seeds: [2]
profiles:
  smoke:
    budget: {env_steps: 30000, eval_every: 10000, eval_episodes: 1}
"""


def test_an_ea_run_spread_over_the_cluster_gives_the_local_record(cluster, tmp_path):
    """`run --backend ray --run-cores 2`: the run's population evaluation on two actors of other nodes;
    the record's numbers equal a local run's (the layout is not part of the run id either)."""
    from bench.run import runner, store
    from bench.run.merge import fingerprint

    exp = tmp_path / "ray-layout.yaml"
    exp.write_text(EA_EXPERIMENT)
    local = runner.run_matrix(exp, "smoke", results=tmp_path / "local", backend="local", jobs=1, progress=False)
    spread = runner.run_matrix(exp, "smoke", results=tmp_path / "ray", backend="ray", jobs=1, progress=False,
                               run_cores=2)
    assert set(local.states.values()) == set(spread.states.values()) == {"done"}
    (rid,) = spread.states
    rds = [store.run_dir(tmp_path / r, "ray-layout", "smoke", rid) for r in ("local", "ray")]
    assert fingerprint(rds[0]) == fingerprint(rds[1])


@pytest.mark.slow
def test_a_ray_driver_killed_mid_run_resumes_from_its_checkpoint(cluster, tmp_path):
    """`locobench run --backend ray --address` on the cluster, SIGKILLed after its first checkpoints (written
    through the head node); the same command again resumes there and ends with an uninterrupted run's record."""
    from bench.run import runner, store
    from bench.run.merge import fingerprint
    from tests.test_checkpoint import _experiment, kill_after_marks

    c, _, mark = cluster
    exp = _experiment(tmp_path)
    ref = runner.run_matrix(exp, "smoke", results=tmp_path / "ref", backend="local", jobs=1, progress=False)
    (rid,) = ref.states
    mark.unlink(missing_ok=True)
    cmd = [sys.executable, "-m", "bench.cli", "run", str(exp), "--profile", "smoke", "--results", str(tmp_path / "ray"),
           "--backend", "ray", "--address", c.address, "--jobs", "1", "--no-progress"]
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    kill_after_marks(p, mark, 2, 0.0)
    rd = store.run_dir(tmp_path / "ray", "ckpt-test", "smoke", rid)
    assert store.read_state(rd) == "pending" and (rd / "checkpoint.pkl").is_file()
    again = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-2000:]
    assert fingerprint(rd) == fingerprint(store.run_dir(tmp_path / "ref", "ckpt-test", "smoke", rid))
    import json
    assert json.loads((rd / "provenance.json").read_text())["checkpoint"]["resumed_at_env_steps"] > 0


@pytest.mark.slow
def test_a_node_removed_mid_run_changes_no_number(cluster):
    """Three generations on three actors (one per node); a worker node is removed during the first.
    The lost actor's chunks are rerun by the others: every generation's returns are the local ones."""
    c, workers, _ = cluster
    task, spec, *_ = _population(1, 1, 0)
    gens = [_population(1536, 2, generation=g)[2:] for g in range(3)]
    with RayPopulationEvaluator(task.body(), spec, task.horizon, actors=3) as ev:
        timer = threading.Timer(0.5, lambda: c.remove_node(workers[-1]))
        timer.start()
        got = [ev.evaluate(f, s, None, p) for f, s, p in gens]
        timer.join()
        assert ev.lost >= 1
    for (f, s, p), g in zip(gens, got):
        want = _local(task, spec, f, s, p)
        assert np.array_equal(g.returns, want.returns) and np.array_equal(g.lengths, want.lengths)
