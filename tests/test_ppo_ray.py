"""PPO's whole-trajectory rollouts on Ray rollout actors (algorithms/ppo_rollout_ray.py), on the 3-node
test cluster (tests/conftest.py): the rows of a spread batch are the local collector's bit for bit,
for any number of actors, FFNN or RNN, through the runner too, and when a node is removed mid-run."""
from __future__ import annotations

import threading

import numpy as np
import pytest

ray = pytest.importorskip("ray")

from algorithms import ppo_rollout, ppo_rollout_ray  # noqa: E402
from algorithms.base import Budget, Layout, RunLog  # noqa: E402
from algorithms.ppo import PPO  # noqa: E402
from algorithms.torch_private import torch_scope  # noqa: E402
from tasks.registry import get_task  # noqa: E402

TASK = "thesis/walker2d"
ROW_NAMES = ("obs", "actions", "rewards", "next obs", "terms", "ends", "hidden")


def _ppo(cfg: dict, layout: Layout = Layout(), steps: int = 10**7) -> PPO:
    task = get_task(TASK)
    b = Budget(env_steps=steps, layout=layout).bind(lambda s: task.make_env(s))
    return PPO(task, b, 3, dict({"traj_per_batch": 6}, **cfg), RunLog(b))


def _assert_same_rows(got: tuple, want: tuple) -> None:
    for name, g, w in zip(ROW_NAMES, got[:7], want[:7]):
        assert (g is None) == (w is None), name
        if w is not None:
            assert g.dtype == w.dtype and np.array_equal(g, w), name
    assert got[7] == want[7] and got[8] == want[8]   # episode returns, lengths


def test_rollout_inference_does_not_depend_on_the_rows_grouped_with_it():
    """np_forward on 7 rows equals each row alone and any subset of them, bit for bit (FFNN, RNN, float64)."""
    for cfg in ({}, {"policy": "rnn"}, {"dtype": "float64"}):
        with torch_scope(threads=1, seed=0):
            ppo = _ppo(cfg)
        rng = np.random.default_rng(1)
        obs = rng.normal(size=(7, ppo.task.obs_dim))
        h = rng.normal(size=(7, ppo.spec.recurrent)).astype(ppo.net_spec.np_dtype) if ppo.spec.recurrent else None
        out, h_new = ppo._np_forward(obs, h)
        for rows in ([3], [0, 6], [1, 2, 4]):
            o, hn = ppo._np_forward(obs[rows], None if h is None else h[rows])
            assert np.array_equal(o, out[rows])
            assert h is None or np.array_equal(hn, h_new[rows])


def _local_and_spread(cfg: dict, actors: int, batches: int = 2) -> None:
    """``batches`` batches (the weights changed between them) collected locally and on ``actors`` actors."""
    with torch_scope(threads=1, seed=0):
        ppo = _ppo(cfg)
    with ppo_rollout_ray.make_rollout(ppo, actors) as rr:
        for b in range(batches):
            fixed = ppo._fixed_sigma(None)
            steps0 = ppo.budget.meter.count
            want = ppo_rollout.collect_episodes(ppo, fixed)
            got, steps = rr.collect(ppo_rollout_ray.flat_weights(ppo), fixed, b, int(ppo.cfg["traj_per_batch"]))
            _assert_same_rows(got, want)
            assert steps == ppo.budget.meter.count - steps0 == len(want[0])
            for v in ppo._np.values():   # other weights for the next batch
                v *= 1.1
        assert rr.lost == 0
    ppo.close()


@pytest.mark.parametrize("actors", [1, 3])
def test_a_spread_batch_is_the_local_batch(cluster, actors):
    _local_and_spread({}, actors)


def test_an_rnn_batch_spread_over_two_actors_is_the_local_batch(cluster):
    _local_and_spread({"policy": "rnn", "n_envs": 4}, 2)


PPO_EXPERIMENT = """
name: ppo-ray-layout
tasks: [thesis/walker2d]
methods:
  - method: ppo
    config: {traj_per_batch: 2}
seeds: [1]
profiles:
  smoke:
    budget: {env_steps: 7000, eval_every: 3500, eval_episodes: 1}
"""


def test_a_ppo_run_spread_over_the_cluster_gives_the_local_record(cluster, tmp_path):
    """`run --backend ray --run-cores 2`: the run's batches that its budget surely pays for on two rollout
    actors, the rest local; the record's numbers equal a local run's."""
    import json

    from bench.run import runner, store
    from bench.run.merge import fingerprint

    exp = tmp_path / "ppo-ray-layout.yaml"
    exp.write_text(PPO_EXPERIMENT)
    local = runner.run_matrix(exp, "smoke", results=tmp_path / "local", backend="local", jobs=1, progress=False)
    spread = runner.run_matrix(exp, "smoke", results=tmp_path / "ray", backend="ray", jobs=1, progress=False,
                               run_cores=2)
    assert set(local.states.values()) == set(spread.states.values()) == {"done"}
    (rid,) = spread.states
    rds = [store.run_dir(tmp_path / r, "ppo-ray-layout", "smoke", rid) for r in ("local", "ray")]
    assert fingerprint(rds[0]) == fingerprint(rds[1])
    rollout = json.loads((rds[1] / "provenance.json").read_text())["method"]["ppo_rollout"]
    assert rollout["actors"] == 2 and rollout["spread_batches"] > 0


def test_the_last_batches_the_budget_may_cut_are_collected_locally(cluster):
    """Batches spread while the budget pays for their worst case (traj_per_batch x horizon), then local
    (the actors ended): the same rows as a local learner's."""
    T, horizon = 6, get_task(TASK).horizon
    with torch_scope(threads=1, seed=0):
        steps = T * horizon + 1   # the first batch is spread, the next ones local
        spread, local = _ppo({}, Layout("ray", 2), steps=steps), _ppo({}, steps=steps)
    where = []
    for _ in range(3):
        got = ppo_rollout.collect_episodes(spread, spread._fixed_sigma(None))
        _assert_same_rows(got, ppo_rollout.collect_episodes(local, local._fixed_sigma(None)))
        where.append(spread.log.meta.get("ppo_rollout", {}).get("spread_batches", 0))
    assert where == [1, 1, 1] and not hasattr(spread, "_ray_rollout") and spread._pool is not None
    assert spread.budget.meter.count == local.budget.meter.count
    spread.close()
    local.close()


def test_measure_rollout_actors_reports_rates_and_communication(cluster):
    got = ppo_rollout_ray.measure_rollout_actors(TASK, 2, batches=1)
    assert got["actors"] == 2 and got["lost_actors"] == 0 and got["batch_steps"] > 0
    assert got["ratio"] == pytest.approx(got["spread_steps_per_s"] / got["local_steps_per_s"])
    assert got["broadcast_s"] > 0 and got["gather_s"] > 0 and got["weights_bytes"] > 0


@pytest.mark.slow
def test_a_node_removed_mid_run_changes_no_rows(cluster):
    """Batches on three actors (one per node); a worker node is removed during them. The lost actor's
    episodes are re-collected by the others: every batch is the local one."""
    c, workers, _ = cluster
    with torch_scope(threads=1, seed=0):
        ppo = _ppo({"traj_per_batch": 24})
    T = int(ppo.cfg["traj_per_batch"])
    flats = []
    with ppo_rollout_ray.make_rollout(ppo, 3) as rr:
        rr.collect(ppo_rollout_ray.flat_weights(ppo), ppo._fixed_sigma(None), 0, T)   # actors started
        timer = threading.Timer(0.3, lambda: c.remove_node(workers[-1]))
        timer.start()
        got = []
        for b in range(4):
            flats.append(ppo_rollout_ray.flat_weights(ppo).copy())
            got.append(rr.collect(flats[-1], ppo._fixed_sigma(None), b, T)[0])
            for v in ppo._np.values():
                v *= 1.05
        timer.join()
        assert rr.lost >= 1
    with torch_scope(threads=1, seed=0):
        ref = _ppo({"traj_per_batch": 24})
    for b, g in enumerate(got):
        ppo_rollout_ray._ActorPolicy.load(ref, flats[b])   # the batch's weights into the reference learner
        _assert_same_rows(g, ppo_rollout.collect_episodes(ref, ref._fixed_sigma(None)))
    ref.close()
    ppo.close()
