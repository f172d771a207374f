"""The EA end to end on the double pendulum: Gym-identical fitness, determinism over
worker counts, step metering, population cap, elitism, budget stop; learning (slow)."""
import dataclasses
import time

import numpy as np
import pytest

from algorithms import ea
from algorithms.base import EVAL_SEED_BASE, Budget, RunLog, evaluate_policy
from algorithms.niches import NicheConfig, NicheSet
from algorithms.policies import PolicySpec
from algorithms.population_eval import PopulationEvaluator, additive_gaussian_noise_std, episode_seed
from algorithms.registry import get_method
from tasks.registry import get_task

PENDULUM = get_task("thesis/double_pendulum")
SHORT = dataclasses.replace(PENDULUM, horizon=150)


def _log(budget, task=SHORT):
    return RunLog(budget, evaluator=lambda pol: evaluate_policy(task.make_env, pol, [1_000_000_000]))


def test_registered_with_appendix_b_defaults():
    m = get_method("ea")
    cfg = m.resolve_config(PENDULUM, {"policy": "rnn"})
    assert cfg["population"] == 128 and cfg["max_niches"] == 100 and cfg["r_merge"] == 3 and cfg["r_niche"] == 4
    assert cfg["p_mutation"] == 0.01 and cfg["sigma"] == 1.0 and cfg["tournament_global"] == 200
    assert cfg["replacement_start"] == 20 and cfg["extinction_size"] == 10000 and cfg["rnn_units"] == 16
    with pytest.raises(KeyError, match="unknown config key"):
        m.resolve_config(PENDULUM, {"populaton": 3})
    with pytest.raises(ValueError, match="'policy'"):
        ea.resolve_config(PENDULUM, {"policy": "lstm"})
    assert cfg["precision"] == "float32" and ea.policy_spec(PENDULUM, cfg).dtype == "float32"
    with pytest.raises(ValueError, match=r"'precision'='float16'.*allowed values: \['float64', 'float32'\]"):
        ea.resolve_config(PENDULUM, {"precision": "float16"})


def test_pendulum_motor_noise_fast_path_is_detected():
    assert additive_gaussian_noise_std(PENDULUM.body()) == 0.001


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("kind", ["ffnn", "rnn"])
def test_fitness_equals_gym_env_return(kind, precision):
    spec = ea.policy_spec(PENDULUM, ea.resolve_config(PENDULUM, {"policy": kind, "precision": precision}))
    flats = spec.xavier(np.random.default_rng(0), 5)
    flats[1] *= 0.01  # a nearly passive controller lives longer
    seeds = np.array([episode_seed(3, 2, i) for i in range(5)])
    with PopulationEvaluator(PENDULUM.body(), spec, PENDULUM.horizon, workers=1) as ev:
        res = ev.evaluate(flats, seeds)
    from algorithms.policies import NetworkPolicy
    for i in range(5):
        gym = evaluate_policy(PENDULUM.make_env, NetworkPolicy(spec, flats[i]), [int(seeds[i])])
        assert res.returns[i] == gym.returns[0] and res.lengths[i] == gym.lengths[0]
    assert res.lengths.max() > res.lengths.min()  # individuals leave the batch at different steps


def test_same_seed_same_records_with_one_and_two_workers_and_meter_counts_steps():
    runs = []
    for workers in (1, 2):
        budget = Budget(env_steps=10**9, eval_every=10**9)
        log = _log(budget)
        res = ea.run_ea(SHORT, budget, 7, {"workers": workers, "max_generations": 4, "population": 24}, log)
        runs.append((budget, log, res))
        assert budget.meter.count == sum(int(r["eval_steps"]) for r in log.scalar_rows)
    (b1, l1, r1), (b2, l2, r2) = runs
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]
    assert strip(l1.scalar_rows) == strip(l2.scalar_rows)
    assert l1.extras["niches"] == l2.extras["niches"]
    assert np.array_equal(r1.state.X, r2.state.X) and b1.meter.count == b2.meter.count
    assert len(l1.scalar_rows) == 4 and l1.scalar_rows[-1]["population"] > 24  # dynamic population


def test_shared_memory_workers_match_one_process_as_the_population_grows_and_shrinks():
    """Two workers taking episodes from one shared queue give the one-process returns, lengths and
    recorded inputs exactly, for several episodes per individual, while the shared block is regrown."""
    task = get_task("thesis/walker2d")
    spec = ea.policy_spec(task, ea.resolve_config(task, {}))
    out = {}
    for workers in (1, 2):
        with PopulationEvaluator(task.body(), spec, task.horizon, workers=workers, batch=8) as ev:
            out[workers] = []
            for g, P in enumerate((10, 70, 25)):
                X = spec.xavier(np.random.default_rng(g), P)
                seeds = np.array([[episode_seed(0, g, i, e) for e in range(2)] for i in range(P)])
                out[workers].append(ev.evaluate(X, seeds, record=(5, 3)))
    for workers in (1, 2):  # the same again, handed out longest-first: the hand-out order changes nothing
        with PopulationEvaluator(task.body(), spec, task.horizon, workers=workers, batch=8) as ev:
            out[(workers, "lpt")] = []
            for g, P in enumerate((10, 70, 25)):
                X = spec.xavier(np.random.default_rng(g), P)
                seeds = np.array([[episode_seed(0, g, i, e) for e in range(2)] for i in range(P)])
                priority = out[1][g].lengths[::-1].astype(float)  # any priority; a reversed one here
                out[(workers, "lpt")].append(ev.evaluate(X, seeds, record=(5, 3), priority=priority))
    for other in (out[2], out[(1, "lpt")], out[(2, "lpt")]):
        for a, b in zip(out[1], other):
            assert np.array_equal(a.returns, b.returns) and np.array_equal(a.lengths, b.lengths)
            assert len(a.observations) == len(b.observations) == len(a.returns)
            assert all(x.shape[0] >= 1 and np.array_equal(x, y) for x, y in zip(a.observations, b.observations))
    assert out[2][1].lengths.min() < out[2][1].lengths.max()  # episodes end at different steps


def test_jobs_are_handed_out_by_priority(monkeypatch):
    from algorithms import population_eval as pe
    # jobs j = e * k + i (individual i, episode e): priorities 1, 5, 3 for k = 3 and 2 episodes
    assert pe.job_order(np.array([1.0, 5.0, 3.0]), 3, 2).tolist() == [1, 4, 2, 5, 0, 3]
    assert pe.job_order(None, 3, 2).tolist() == [0, 1, 2, 3, 4, 5]
    assert pe.job_order(np.array([2.0, 2.0]), 2, 1).tolist() == [0, 1]  # ties keep job order
    with pytest.raises(ValueError, match=r"priority has shape \(2,\); expected \(3,\)"):
        pe.job_order(np.array([1.0, 2.0]), 3, 1)
    # the runner resets episodes in that order (each reset draws from its episode's seed)
    started = []
    real = pe.make_rng
    monkeypatch.setattr(pe, "make_rng", lambda seed: started.append(seed) or real(seed))
    spec = ea.policy_spec(PENDULUM, ea.resolve_config(PENDULUM, {}))
    seeds = np.array([[10, 11], [20, 21], [30, 31]])
    with PopulationEvaluator(PENDULUM.body(), spec, 20, workers=1, batch=2) as ev:
        started.clear()  # the evaluator's own start-up checks draw from generators too
        ev.evaluate(spec.xavier(np.random.default_rng(0), 3), seeds, priority=np.array([1.0, 5.0, 3.0]))
    assert started == [20, 21, 30, 31, 10, 11]


def test_file_backed_block_when_dev_shm_is_full(monkeypatch):
    """A container's small /dev/shm: the block becomes a mapped temp file, with the same numbers; the
    file is removed on close; with no room anywhere the error names the size before any worker runs."""
    import glob
    import tempfile

    from tasks import ipc
    real = ipc._free_bytes
    monkeypatch.setattr(ipc, "_free_bytes", lambda path: 0 if path == "/dev/shm" else real(path))
    spec = ea.policy_spec(SHORT, ea.resolve_config(SHORT, {}))
    X = spec.xavier(np.random.default_rng(3), 12)
    seeds = np.array([episode_seed(0, 0, i) for i in range(12)])
    with PopulationEvaluator(SHORT.body(), spec, SHORT.horizon, workers=1) as ev:
        want = ev.evaluate(X, seeds)
    pattern = f"{tempfile.gettempdir()}/locobench-population-*"
    before = set(glob.glob(pattern))
    with PopulationEvaluator(SHORT.body(), spec, SHORT.horizon, workers=2) as ev:
        got = ev.evaluate(X, seeds)
        assert ev._shared.ref[0] == "file" and set(glob.glob(pattern)) - before
        got2 = ev.evaluate(np.concatenate([X, X]), np.concatenate([seeds, seeds]))  # regrown
    assert set(glob.glob(pattern)) == before
    assert np.array_equal(got.returns, want.returns) and np.array_equal(got.lengths, want.lengths)
    assert np.array_equal(got2.returns, np.concatenate([want.returns, want.returns]))
    monkeypatch.setattr(ipc, "_free_bytes", lambda path: 0)
    with PopulationEvaluator(SHORT.body(), spec, SHORT.horizon, workers=2) as ev:
        with pytest.raises(MemoryError, match="MB of shared memory"):
            ev.evaluate(X, seeds)


def test_fast_reset_only_where_it_is_exact():
    from algorithms.population_eval import fast_reset_is_exact
    from tasks.double_pendulum import DoublePendulum
    for name in ("thesis/double_pendulum", "thesis/walker2d", "thesis/quadruped", "thesis/humanoid"):
        body = get_task(name).body()
        assert fast_reset_is_exact(body, body.make_model())

    class ReadsDerived(DoublePendulum):  # a reset that reads a derived quantity (the tip's height)
        def reset(self, model, data, rng):
            import mujoco
            tip = data.site_xpos[-1, 2]  # current only after reset_episode's first mj_forward
            super().reset(model, data, rng)
            data.qvel[0] += 0.01 * tip
            mujoco.mj_forward(model, data)

    from tasks.walker2d import Walker2d

    class BiasedHip(Walker2d):  # a hip torque at zero control: actuation changes the feet's touch forces
        def mjcf(self):
            return super().mjcf().replace('<motor name="right_hip" joint="right_hip" gear="100.0"/>',
                                          '<general name="right_hip" joint="right_hip" gear="100" '
                                          'biastype="affine" biasprm="30 0 0" ctrllimited="true" ctrlrange="-1 1"/>')

    assert "biasprm" in BiasedHip().mjcf()
    for body in (ReadsDerived(), BiasedHip()):
        assert not fast_reset_is_exact(body, body.make_model())


def test_meter_equals_sum_of_episode_lengths():
    spec = ea.policy_spec(SHORT, ea.resolve_config(SHORT, {}))
    flats = spec.xavier(np.random.default_rng(1), 9)
    with PopulationEvaluator(SHORT.body(), spec, SHORT.horizon, workers=2) as ev:
        res = ev.evaluate(flats, np.arange(9))
    budget = Budget(env_steps=10**9)
    log = _log(budget)
    ea.run_ea(SHORT, budget, 0, {"workers": 1, "max_generations": 1, "population": 9}, log)
    assert log.scalar_rows[0]["eval_steps"] == budget.meter.count
    assert np.all((res.lengths >= 1) & (res.lengths <= SHORT.horizon))
    gym = evaluate_policy(PENDULUM.make_env, ea.NetworkPolicy(spec, flats[0]), [0])
    assert res.lengths[0] == min(gym.lengths[0], SHORT.horizon)


def test_population_never_exceeds_cap_and_the_budget_is_hard():
    budget = Budget(env_steps=40_000, eval_every=10**9)
    log = _log(budget)
    res = ea.run_ea(SHORT, budget, 1, {"workers": 1, "population": 40, "extinction_size": 60}, log)
    rows = log.scalar_rows
    pops = [r["population"] for r in rows]
    assert max(pops) <= 60 and 60 in pops
    assert any(r.get("n_dropped", 0) > 0 for r in rows)
    assert len(log.curve) >= 1 and log.curve[0]["generation"] == 0
    # hard budget: the meter ends within it, less than one worst case (horizon 150) short of it
    assert budget.meter.count == sum(int(r["eval_steps"]) for r in rows)
    assert 0 <= 40_000 - budget.meter.count < SHORT.horizon
    # every generation but the last evaluated everyone; the last one only what fit, and only those go on
    assert all(r["n_unevaluated"] == 0 for r in rows[:-1])
    last = rows[-1]
    assert last["n_unevaluated"] > 0 and last["evaluated"] == last["population"] == len(res.state.X)
    assert res.policy.meta["fitness"] == last["best"] == res.state.fitness.max()
    assert log.evaluate(res.policy)["env_steps"] <= 40_000  # the harness's final point (bench/runner.py)


def _budget_run(workers: int, env_steps: int, max_generations: int | None = None):
    budget = Budget(env_steps=env_steps, eval_every=10**9)
    log = _log(budget)
    res = ea.run_ea(SHORT, budget, 5, {"workers": workers, "population": 30, "max_generations": max_generations}, log)
    return budget, [{k: v for k, v in r.items() if k != "wall_s"} for r in log.scalar_rows], res


def test_last_generation_within_budget_is_a_prefix_of_the_unbounded_run_and_worker_independent():
    """The generations that fit are the unbounded run's, bit for bit; the cut generation evaluates the
    first individuals by parent fitness, with the fitness they have in the unbounded run; 1 and 2
    workers give identical records and policies."""
    free_budget, free, free_res = _budget_run(1, 10**9, max_generations=4)
    cut_at = int(free[2]["env_steps"]) + 2_000  # generation 3 does not fit (it takes ~4k steps here)
    assert free[3]["eval_steps"] > 2_000 + SHORT.horizon
    runs = [_budget_run(w, cut_at) for w in (1, 2)]
    for budget, rows, res in runs:
        assert budget.meter.count <= cut_at and len(rows) == 4
        assert rows[:3] == free[:3]
        assert rows[3]["n_unevaluated"] > 0 and rows[3]["evaluated"] == len(res.state.X)
        assert rows[3]["eval_steps"] == budget.meter.count - free[2]["env_steps"]
        # each evaluated individual has exactly the fitness it has in the unbounded generation 3
        for x, f in zip(res.state.X, res.state.fitness):
            i = np.flatnonzero((free_res.state.X == x).all(axis=1))
            assert i.size >= 1 and free_res.state.fitness[i[0]] == f
    assert runs[0][1] == runs[1][1]
    assert np.array_equal(runs[0][2].policy.flat, runs[1][2].policy.flat)


def test_budget_below_one_evaluation_is_refused_before_compute():
    with pytest.raises(ValueError, match="env_steps.*149.*horizon 150"):
        ea.run_ea(SHORT, Budget(env_steps=149), 0, {"workers": 1}, _log(Budget(env_steps=149)))


def _state(rng, spec, sizes):
    X = rng.normal(size=(sum(sizes), spec.n_params))
    labels = np.repeat(np.arange(len(sizes)), sizes)
    ns = NicheSet(NicheConfig())
    for k in range(len(sizes)):
        ns._open(X[labels == k].mean(0))
    return ea.EAState(spec, X, np.zeros_like(X), rng.normal(size=len(X)), labels, ns)


def test_elites_are_never_mutated():
    spec = PolicySpec.make((3, 4, 1))
    rng = np.random.default_rng(0)
    st = _state(rng, spec, [30, 6, 1])
    cfg = ea.resolve_config(PENDULUM, {"p_mutation": 1.0})  # every non-elite gene mutates
    for _ in range(5):
        off = ea.breed(st, cfg, rng)
        for nid in range(3):
            idx = np.flatnonzero(st.labels == nid)
            best = idx[np.argsort(-st.fitness[idx])][:4]
            for b in best:
                row = np.flatnonzero(off.origin == b)
                assert row.size == 1 and np.array_equal(off.X[row[0]], st.X[b])
        others = [r for r in range(len(off.X)) if off.origin[r] >= 0 and
                  off.origin[r] not in sum((list(np.flatnonzero(st.labels == n)[np.argsort(-st.fitness[st.labels == n])][:4])
                                            for n in range(3)), [])]
        assert others and all(not np.array_equal(off.X[r], st.X[off.origin[r]]) for r in others)
        assert np.all(off.labels[off.origin < 0] == -1) and np.all(np.abs(off.M) < 0.1)


def test_breed_counts_follow_the_rules():
    spec = PolicySpec.make((3, 4, 1))
    rng = np.random.default_rng(1)
    st = _state(rng, spec, [40, 10])
    cfg = ea.resolve_config(PENDULUM, {"p_crossover_niche": 1.0, "p_crossover_between": 1.0,
                                       "p_crossover_global": 0.0, "n_random_niches": 1})
    off = ea.breed(st, cfg, rng)
    # niche 0 (40) loses ranks >= 20 with prob (r-19)/20; survivors >= 20
    surv0 = int(np.sum(st.labels[off.origin[off.origin >= 0]] == 0))
    assert 20 <= surv0 < 40 and np.sum(st.labels[off.origin[off.origin >= 0]] == 1) == 10
    assert off.counts["cross_niche"] == surv0 // 2 + 5 and off.counts["cross_between"] == 2
    assert off.counts["killed"] == 40 - surv0 and len(off.X) == surv0 + 10 + off.counts["children"]


def test_niche_elites_for_the_hybrid():
    budget = Budget(env_steps=10**9, eval_every=10**9)
    # r_merge 1: the 20 initial nets (~8 apart) stay in several niches (at 3 they all merge by generation 2)
    res = ea.run_ea(SHORT, budget, 2, {"workers": 1, "max_generations": 3, "population": 20, "r_merge": 1.0},
                    _log(budget))
    summaries = ea.niche_elites(res.state, k=3)
    assert [s.rank for s in summaries] == [0, 1, 2]
    assert summaries[0].best_fitness == res.state.fitness.max() == res.policy.meta["fitness"]
    assert np.array_equal(summaries[0].elite_flats[0], res.policy.flat)
    assert all(s.elite_flats.shape[1] == res.state.spec.n_params and len(s.elite_flats) <= 4 for s in summaries)
    assert all(np.all(np.diff(s.elite_fitness) <= 0) for s in summaries)
    assert [s.niche_id for s in res.niches[:3]] == [s.niche_id for s in summaries]


def test_safe_mutation_runs_and_records_observations():
    budget = Budget(env_steps=10**9, eval_every=10**9)
    res = ea.run_ea(SHORT, budget, 3, {"workers": 1, "max_generations": 2, "population": 8, "safe_mutation": True,
                                       "policy": "rnn", "sm_samples": 5}, _log(budget))
    obs = res.state.observations
    assert len(obs) == len(res.state.X) and all(1 <= len(o) <= 5 and o.shape[1] == 6 for o in obs)


def test_learns_double_pendulum_within_1_5m_steps():
    """The fast suite's EA learning check (issue 14): appendix B defaults, seed 0, a hard 1.5M-step budget on
    the full double pendulum (horizon 6000, max return 7200). The returned policy is scored by the harness's
    protocol (5 deterministic episodes on evaluation seeds). Measured: generation 0's best net scores 574
    (the random population's mean training return is 206), the returned policy 1371 (min 1095) after 32
    generations (the last one cut by the budget), meter 1,494,071 <= 1.5M; 20 s at load average 5 on the
    2 cores, 129 s under heavier load (`pytest -q -s -k 1_5m tests/test_ea.py`)."""
    budget = Budget(env_steps=1_500_000, eval_every=10**12)
    seeds = [EVAL_SEED_BASE + i for i in range(5)]
    log = RunLog(budget, evaluator=lambda pol: evaluate_policy(PENDULUM.make_env, pol, seeds))
    t0 = time.time()
    res = ea.run_ea(PENDULUM, budget, 0, {}, log)
    final = log.evaluate(res.policy)
    first = log.curve[0]
    print(f"EA double pendulum 1.5M: gen-0 best {first['return_mean']:.0f}, gen-0 mean training return "
          f"{log.scalar_rows[0]['mean_fitness']:.0f}, final {final['return_mean']:.0f} (min {final['return_min']:.0f}), "
          f"{len(log.scalar_rows)} generations, {budget.meter.count} steps, {time.time() - t0:.0f} s")
    assert budget.meter.count <= 1_500_000 and final["env_steps"] <= 1_500_000
    assert first["return_mean"] < 700
    assert final["return_mean"] >= 1200 and final["return_mean"] >= 2 * first["return_mean"]


@pytest.mark.slow
def test_solves_double_pendulum_within_4m_steps():
    """Appendix B defaults, seed 0, a hard 4M-step budget: the best training return reaches 95 % of the maximum.
    Measured (EA VERSION 3): best 3446 at 3.08M steps (generation 48), 7148 / 7200 at 3.20M (generation 49);
    with the budget at 15M the returned policy scores 7199 on the evaluation seeds (611 s under load).
    Before VERSION 3 (128 frozen niches, population ~6k) it took 21 generations and 14.7M steps.
    This test: 7194 at the end, meter 3,996,290, 39 s at load average ~5 (`pytest -m slow -k 4m_steps`)."""
    budget = Budget(env_steps=4_000_000, eval_every=10**10)
    log = _log(budget, PENDULUM)
    t0 = time.time()
    res = ea.run_ea(PENDULUM, budget, 0, {}, log)
    best = [r["best"] for r in log.scalar_rows]
    print(f"EA double pendulum: best per generation {np.round(best)}; {time.time() - t0:.0f} s, "
          f"{budget.meter.count} steps")
    assert budget.meter.count <= 4_000_000
    assert max(best) >= 0.95 * PENDULUM.max_return
    assert res.policy.meta["fitness"] == best[-1]


@pytest.mark.slow
def test_walker_niches_live_over_20_generations():
    """Issue 13: a 20-generation EA run on thesis/walker2d (seed 0, appendix B defaults) merges and splits.
    Measured: generation 0 opens 128 niches and ends at 100 by 28 cap merges; generations 1-19 make 1 split
    and 1 cap merge each (6 cap merges rejoin that generation's split), 0 circle merges, 0 openings (the
    count is at the cap); 8 of generation 19's 100 niches were born of splits; 533,534 env steps, 25-41 s
    under load (`pytest -m slow -k niches_live`)."""
    task = get_task("thesis/walker2d")
    budget = Budget(env_steps=10**12, eval_every=10**12)
    log = RunLog(budget, evaluator=lambda pol: evaluate_policy(task.make_env, pol, [EVAL_SEED_BASE]))
    ea.run_ea(task, budget, 0, {"max_generations": 20}, log)
    rows = log.scalar_rows
    assert len(rows) == 20 and all(r["n_niches"] <= 100 for r in rows)
    assert rows[0]["n_opened"] == 128 and rows[0]["n_cap_merges"] == 28 and rows[0]["n_niches"] == 100
    assert sum(r["n_splits"] for r in rows) == 19 and sum(r["n_cap_merges"] for r in rows[1:]) == 19
    assert sum(r["n_splits_undone"] for r in rows) == 6 and sum(r["n_merges"] for r in rows) == 0
    ids = [{n["niche_id"] for n in log.extras["niches"] if n["generation"] == g} for g in (0, 19)]
    assert len(ids[1] - ids[0]) == len(ids[0] - ids[1]) == 8   # 8 niches born of splits live on, 8 merged away


def test_perf_ea_reports_rates_and_ratio():
    import argparse

    from bench.perf import perf
    parser = argparse.ArgumentParser()
    perf.add_arguments(parser)
    args = parser.parse_args(["ea", "--task", "thesis/double_pendulum", "--population", "16", "--seconds", "0.5",
                              "--workers", "2", "--breakdown", "--json"])
    out = perf.run_ea_perf(args)
    parts = out["us_per_step_one_process"]
    assert set(parts) == {"mujoco_step", "forward", "resets_and_refills", "body_functions", "loop_rest", "total"}
    assert all(parts[k] > 0 for k in parts if k != "loop_rest")
    assert sum(v for k, v in parts.items() if k != "total") == pytest.approx(parts["total"], abs=0.06)
    assert len(out["ratio_per_round"]) == out["rounds"] == 5 and 0 < out["worker_utilisation"] <= 1.0
    from algorithms import policies, population_eval as pe
    assert pe.forward_plan is policies.forward_plan and pe._Jobs.end.__qualname__ == "_Jobs.end"  # restored
    assert out["workers"] == 2 and out["population"] == 16 and out["env_steps"] > 0 and out["precision"] == "float32"
    assert out["limit_steps_per_s"] > 0 and out["steps_per_s"] > 0
    assert out["ratio"] == pytest.approx(out["steps_per_s"] / out["limit_steps_per_s"], rel=1e-2)
    assert 0 < out["cpu_ratio"] and out["steps_per_cpu_s"] > 0


def test_without_reevaluation_unchanged_survivors_keep_fitness():
    budget = Budget(env_steps=10**9, eval_every=10**9)
    log = _log(budget)
    ea.run_ea(SHORT, budget, 4, {"workers": 1, "max_generations": 5, "population": 30, "reevaluate": False}, log)
    rows = log.scalar_rows
    assert rows[0]["evaluated"] == 30
    assert all(r["evaluated"] < r["population"] for r in rows[1:])
    assert budget.meter.count == sum(int(r["eval_steps"]) for r in rows)
    best = [r["best"] for r in rows]
    assert all(b2 >= b1 for b1, b2 in zip(best, best[1:]))  # the elite is never mutated, killed or re-drawn


def test_walker_fitness_equals_gym_env_return_with_refill_and_compaction():
    """Batch 4 for 11 individuals x 2 episodes: slots are refilled and then compacted (moved) as episodes end."""
    from algorithms.policies import NetworkPolicy
    task = get_task("thesis/walker2d")
    spec = ea.policy_spec(task, ea.resolve_config(task, {"policy": "rnn"}))
    flats = spec.xavier(np.random.default_rng(5), 11)
    flats[::4] *= 0.02  # nearly passive controllers stand longer
    seeds = np.array([[episode_seed(1, 0, i, e) for e in range(2)] for i in range(11)])
    with PopulationEvaluator(task.body(), spec, task.horizon, workers=1, batch=4) as ev:
        res = ev.evaluate(flats, seeds)
    for i in range(11):
        gym = evaluate_policy(task.make_env, NetworkPolicy(spec, flats[i]), [int(s) for s in seeds[i]])
        assert res.returns[i] == sum(gym.returns) and res.lengths[i] == sum(gym.lengths)
    assert res.lengths.max() > res.lengths.min()


def test_perf_ea_single_worker_counts_cpu_once():
    import argparse

    from bench.perf import perf
    parser = argparse.ArgumentParser()
    perf.add_arguments(parser)
    out = perf.run_ea_perf(parser.parse_args(["ea", "--task", "thesis/double_pendulum", "--population", "8",
                                              "--seconds", "0.3", "--workers", "1", "--json"]))
    # one process: CPU seconds <= wall seconds (counting the evaluation twice would halve the rate)
    assert out["steps_per_cpu_s"] > 0.9 * out["steps_per_s"]
