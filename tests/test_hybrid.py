"""The hybrid EA -> PPO method (algorithm 3): burn-in, exact hand-off, step accounting, distinct niches,
budget protocols, whole EA generations, validation-based choice, composed run ids."""
import dataclasses

import numpy as np
import pandas as pd
import pytest

from algorithms import ea as ea_mod
from algorithms import hybrid
from algorithms import ppo as ppo_mod
from algorithms.base import (EVAL_SEED_BASE, TRAIN_SEED_LIMIT, Budget, BudgetError, EvalResult, RunLog,
                             eval_seeds, evaluate_policy, validation_seeds)
from algorithms.ppo import PPO
from algorithms.torch_private import torch_scope
from tasks.registry import TaskSpec, get_task

TASK = get_task("thesis/double_pendulum")
SMALL_EA = {"population": 24, "workers": 1}
SMALL_PPO = {"n_envs": 1, "traj_per_batch": 2}


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """One torch thread, as ``train`` and the runner give a run: tests that build learners directly get the
    numbers a run gets (a second thread changes float rounding); restored after each test."""
    with torch_scope(threads=1):
        yield


def _setup(steps, eval_every=10_000, episodes=1):
    b = Budget(env_steps=steps, eval_every=eval_every, eval_episodes=episodes).bind(lambda s: TASK.make_env(s))
    seeds = [EVAL_SEED_BASE + i for i in range(episodes)]
    log = RunLog(b, evaluator=lambda p: evaluate_policy(lambda s: TASK.make_env(s), p, seeds))
    return b, log


def _ea_elite(seed=0, steps=8000):
    """The EA phase as the hybrid configures it (float64 evaluation, module doc)."""
    b, log = _setup(steps)
    cfg = hybrid._ea_config(hybrid.resolve_config(TASK, {"ea": SMALL_EA}))
    assert cfg["precision"] == "float64"
    return ea_mod.run_ea(TASK, b, seed, cfg, log)


def test_burn_in_changes_only_the_value_network():
    res = _ea_elite()
    flat = res.niches[0].elite_flats[0]
    b, log = _setup(50_000)
    learner = PPO(TASK, b, 0, {**SMALL_PPO, "dtype": "float64"}, log, init_flat=flat, curve="c")
    pol_before = [p.detach().clone() for p in learner.policy.parameters()]
    sig_before = learner.log_sigma.detach().clone()
    val_before = [p.detach().clone() for p in learner.value.parameters()]
    learner.burn_in(3, sigma=0.8)
    learner.close()
    for a, p in zip(pol_before, learner.policy.parameters()):
        assert bool((a == p.detach()).all()), "a policy parameter changed during burn-in"
    assert bool((sig_before == learner.log_sigma.detach()).all())
    assert any(not bool((a == p.detach()).all()) for a, p in zip(val_before, learner.value.parameters()))
    assert b.used > 0


def test_policy_at_ppo_start_acts_exactly_like_the_ea_elite():
    res = _ea_elite()
    elite = res.niches[0]
    from algorithms.policies import NetworkPolicy
    ea_policy = NetworkPolicy(res.state.spec, elite.elite_flats[0])
    b, log = _setup(50_000)
    learner = PPO(TASK, b, 0, {**SMALL_PPO, "dtype": "float64"}, log, init_flat=elite.elite_flats[0])
    start = learner.deterministic_policy()
    obs = np.random.default_rng(3).normal(size=(50, TASK.obs_dim))
    a_ea = np.stack([ea_policy.act(o, None)[0] for o in obs])
    a_ppo = np.stack([start.act(o, None)[0] for o in obs])
    np.testing.assert_array_equal(a_ea, a_ppo)
    # and the rollout path (numpy mirror of the torch module) uses the same means
    mu, _ = learner._np_forward(obs, None)
    np.testing.assert_array_equal(mu, a_ea)
    learner.close()


def test_steps_are_the_exact_sum_of_the_phases_and_candidates_are_distinct():
    b, log = _setup(30_000, eval_every=10_000)
    b.bind(lambda s: SHORT.make_env(s))
    # merge_scale 0.5 (step 3's "closer than r_merge"): figure 2.4's intersecting circles merge a population
    # of 8 on the pendulum into one niche within a generation, and this test needs 3 distinct niches
    cfg = hybrid.resolve_config(SHORT, {**TINY, "n_candidates": 3, "burn_in_iterations": 2, "validation_episodes": 1,
                                        "ea": {**TINY["ea"], "merge_scale": 0.5}})
    policy, rows = hybrid.run_hybrid(SHORT, b, 0, cfg, log)
    sc = pd.DataFrame(log.scalar_rows)
    ea_steps = sc["eval_steps"].dropna().sum()
    ppo_steps = sc["batch_steps"].dropna().sum()
    val_steps = pd.DataFrame(log.extras["validation"])["length"].sum()
    burn = sc[sc.get("burn_in", pd.Series(0, index=sc.index)) == 1.0]["batch_steps"].sum()
    assert burn > 0, "no burn-in batches were run"
    assert b.used == ea_steps + ppo_steps + val_steps
    cand = pd.DataFrame(rows)
    assert len(cand) == 3
    assert cand["niche_id"].is_unique
    assert list(cand["niche_rank"]) == [0, 1, 2]
    assert (cand["ppo_steps"] == cand["env_steps_end"] - cand["env_steps_start"]).all()
    curves = pd.DataFrame(log.curve)
    for k in range(3):
        c = curves[curves["curve"] == f"candidate-{k}"]
        assert c["phase"].iloc[0] == "handoff" and c["phase"].iloc[-1] == "final"
        assert (c["niche_id"] == cand["niche_id"][k]).all()


def test_selection_rules_pick_distinct_niches():
    res = _ea_elite()
    for rule in hybrid.SELECTIONS:
        cands = hybrid.select_candidates(res.niches, 4, rule)
        ids = [c.niche_id for c in cands]
        assert len(set(ids)) == len(ids) == min(4, len(res.niches))
    best = hybrid.select_candidates(res.niches, 2, "best_niches")
    assert [c.ea_fitness for c in best] == sorted([c.ea_fitness for c in best], reverse=True)
    assert best[0].ea_fitness == max(n.best_fitness for n in res.niches)


@pytest.mark.parametrize("bad, field", [({"ea_fraction": 1.5}, "ea_fraction"), ({"selection": "x"}, "selection"),
                                        ({"n_candidates": 0}, "n_candidates"), ({"nope": 1}, "nope"),
                                        ({"ppo": {"sigma_mode": "network"}}, "sigma_mode"),
                                        ({"candidate_budget": "all"}, "candidate_budget.*'each', 'shared'"),
                                        ({"validation_episodes": 0}, "validation_episodes"),
                                        ({"validation_episodes": 101}, "validation_episodes.*<= 100"),
                                        ({"ppo": {"clipp": 0.1}}, "clipp"),
                                        ({"ea": {"policy": "rnn"}}, "ea.policy")])
def test_bad_config_names_the_field(bad, field):
    with pytest.raises((KeyError, ValueError), match=field):
        hybrid.resolve_config(TASK, bad)


# -- issue 13: budget protocols, whole EA generations, validation-based choice, composed ids ----------------

@dataclasses.dataclass(frozen=True)
class _ShortTask(TaskSpec):
    """The double pendulum with a 400-step horizon (EA and envs alike), so worst-case sizing stays small."""

    def make_env(self, seed=None, **kwargs):
        return super().make_env(seed, max_episode_steps=self.horizon, **kwargs)


SHORT = _ShortTask(**{**{f.name: getattr(TASK, f.name) for f in dataclasses.fields(TASK)}, "horizon": 400})
#: 20k steps, K=2, f=0.6: P = 8000 // 2 = 4000, S = 12000, R = 2*2*2*400 = 3200, gen = 8*400 = 3200, G = 2
TINY = {"n_candidates": 2, "validation_episodes": 2, "burn_in_iterations": 1, "ea_fraction": 0.6,
        "ea": {"population": 8, "workers": 1}, "ppo": SMALL_PPO}
#: PPO before issue 13 (VERSION 1) may pass ``until`` by one batch; its hard budget (VERSION >= 2) does not
PPO_SLACK = 0 if ppo_mod.VERSION != "1" else SMALL_PPO["traj_per_batch"] * SHORT.horizon


def _recording_setup(task, steps, eval_every, episodes, evaluator_returns=None):
    """A budget whose env factory records every seed it is given, and an evaluator recording its seeds.

    ``evaluator_returns(policy)`` replaces the harness's evaluation numbers (to show they steer nothing)."""
    made, scored = [], []

    def factory(s):
        made.append(s)
        return task.make_env(s)

    b = Budget(env_steps=steps, eval_every=eval_every, eval_episodes=episodes).bind(factory)
    seeds = eval_seeds(0, episodes)

    def evaluator(p):
        scored.extend(seeds)
        res = evaluate_policy(lambda s: task.make_env(s), p, seeds)
        if evaluator_returns is not None:
            res = EvalResult(np.full(len(seeds), evaluator_returns(p)), res.lengths)
        return res

    return b, RunLog(b, evaluator=evaluator), made, scored


def test_plan_arithmetic_by_hand():
    walker = get_task("thesis/walker2d")
    cfg = hybrid.resolve_config(walker, {"candidate_budget": "each", "ea_fraction": 0.6})
    p = hybrid.plan(walker, cfg, 1_875_000, 375_000)  # quick: 150k x 12.5, eval_every 30k x 12.5
    # P = 0.4 * 1.875M / 5 = 150k (plain PPO's quick budget); S = 1.875M - 5 * 150k; R = 2*5*3*2000
    assert (p.ppo_budget, p.ea_share, p.validation_reserve, p.validation_one) == (150_000, 1_125_000, 60_000, 6_000)
    # gen = 128 * 2000; G = (1.125M - 60k) // 256k = 4; candidates evaluated every 375k * 150k / 1.875M = 30k
    assert (p.generation_steps, p.generations, p.ea_steps, p.candidate_every) == (256_000, 4, 1_065_000, 30_000)
    capped = hybrid.resolve_config(walker, {"ea": {"max_generations": 2}})
    assert hybrid.plan(walker, capped, 1_875_000, 375_000).generations == 2
    small = hybrid.plan(SHORT, hybrid.resolve_config(SHORT, TINY), 20_000, 5_000)
    assert (small.ppo_budget, small.ea_share, small.validation_reserve, small.generation_steps,
            small.generations, small.candidate_every) == (4000, 12_000, 3200, 3200, 2, 1000)


def test_a_share_without_one_generation_is_refused_with_the_numbers():
    quad = get_task("thesis/quadruped")
    cfg = hybrid.resolve_config(quad, {})
    with pytest.raises(BudgetError) as e:  # the quick quadruped before issue 13: 120k for everything
        hybrid.plan(quad, cfg, 120_000, 24_000)
    msg = str(e.value)
    for needle in ("cannot fit one generation", "120000 - 5*9600 = 72000", "= 75000", "128 x 2500 x 1 = 320000",
                   "ea_fraction"):
        assert needle in msg, (needle, msg)
    # ... and an experiment with that cell is refused at validation, before any run
    from bench.run.spec import ExperimentError, parse_experiment
    doc = {"name": "h", "tasks": ["thesis/quadruped"], "methods": [{"method": "hybrid"}], "seeds": 1,
           "profiles": {"quick": {"budget": {"env_steps": 120_000}}}}
    with pytest.raises(ExperimentError, match=r"profiles\.quick.*thesis/quadruped.*cannot fit one generation"):
        parse_experiment(doc)
    # a profile that does not run the hybrid there is not refused
    doc["methods"].append({"method": "ppo"})
    doc["profiles"]["quick"]["methods"] = ["ppo"]
    parse_experiment(doc)
    doc["profiles"]["quick"] = {"budget": {"env_steps": 120_000}, "method_scale": {"hybrid": 12.5}}
    parse_experiment(doc)  # 1.5M: G = (900k - 75k) // 320k = 2


def test_resolved_config_embeds_the_phases_and_the_version_composes_theirs():
    cfg = hybrid.resolve_config(TASK, {"ea": {"population": 16}, "ppo": {"lr": 1e-3}})
    assert cfg["ea"] == ea_mod.resolve_config(TASK, {"population": 16, "precision": "float64", "policy": "ffnn"})
    assert cfg["ppo"] == ppo_mod.resolve_config(TASK, {"lr": 1e-3, "dtype": "float64", "policy": "ffnn"})
    assert hybrid.resolve_config(TASK, cfg) == cfg  # idempotent: the runner re-resolves in the worker
    assert hybrid.METHOD.resolve_config(TASK, {"ea": {"population": 16}})["ea"]["population"] == 16
    assert hybrid.METHOD.version == f"hybrid-{hybrid.VERSION}+ea-{ea_mod.VERSION}+ppo-{ppo_mod.VERSION}"
    from bench.run import runner
    assert runner.versions_for(TASK, hybrid.METHOD)["method"] == hybrid.METHOD.version
    # a changed EA or PPO default moves the hybrid's run id even with identical overrides
    base = runner.run_id("t", "hybrid", "hybrid", hybrid.METHOD.resolve_config(TASK, {}), 0, {}, {})
    for key, sub in (("ea", {"population": 127}), ("ppo", {"clip": 0.3})):
        moved = hybrid.METHOD.resolve_config(TASK, {})
        moved[key] = {**moved[key], **sub}
        assert runner.run_id("t", "hybrid", "hybrid", moved, 0, {}, {}) != base, key
    with pytest.raises(ValueError, match=r"'ea\.policy'='rnn' differs"):
        hybrid.resolve_config(TASK, {"ea": {"policy": "rnn"}})


def test_returned_policy_is_chosen_on_validation_seeds_the_score_never_sees():
    """The harness's evaluation steers nothing: replacing its numbers by arbitrary ones returns the same policy,
    and the seeds the hybrid chose on (validation) are disjoint from the seeds the harness scores on."""
    out = {}
    for name, fake in (("real", None), ("reversed", lambda p: -float(np.sum(p.flat))), ("constant", lambda p: 7.0)):
        b, log, made, scored = _recording_setup(SHORT, 20_000, 5_000, 2, fake)
        pol, rows = hybrid.run_hybrid(SHORT, b, 0, TINY, log)
        out[name] = (pol, pd.DataFrame(rows), pd.DataFrame(log.extras["validation"]), made, scored, log)
    ref_pol, ref_rows, val, made, scored, log = out["real"]
    for name in ("reversed", "constant"):
        np.testing.assert_array_equal(out[name][0].flat, ref_pol.flat)
        pd.testing.assert_series_equal(out[name][1]["final_validation"], ref_rows["final_validation"])
    # the choice is the best final validation return, and is flagged
    best = ref_rows.loc[ref_rows["final_validation"].idxmax()]
    assert ref_pol.meta["candidate"] == best["candidate"] and ref_rows["selected"].sum() == 1
    assert bool(ref_rows.loc[ref_rows["candidate"] == best["candidate"], "selected"].iloc[0])
    np.testing.assert_array_equal(ref_pol.flat, pol_of(ref_pol, best))
    # seeds: validation episodes are the validation range, reset through the metered budget; the score's are not
    val_seeds = set(val["seed"])
    assert val_seeds == set(validation_seeds(0, 2)) and val_seeds <= set(made)
    assert set(scored) == set(eval_seeds(0, 2)) and not (set(made) & set(scored))
    assert all(s < TRAIN_SEED_LIMIT for s in set(made) - val_seeds)
    # both numbers are reported: validation and the harness's evaluation, at hand-off and at the end
    for col in ("handoff_return", "handoff_validation", "final_return", "final_validation"):
        assert ref_rows[col].notna().all(), col
    per = val.groupby(["candidate", "phase"])["return"].mean()
    for _, r in ref_rows.iterrows():
        assert per[(r["candidate"], "final")] == pytest.approx(r["final_validation"])
        assert per[(r["candidate"], "handoff")] == pytest.approx(r["handoff_validation"])
    # the main curve's last point is the chosen policy; the harness's final evaluation scores it on eval seeds
    main = pd.DataFrame(log.curve).query("curve == 'main'")
    assert main["phase"].iloc[-1] == "after-candidate-1"


def pol_of(policy, row):
    return policy.extra_policies[f"candidate-{int(row['candidate'])}-niche-{int(row['niche_id'])}"].flat


def test_the_best_final_validation_is_returned_even_below_every_hand_off(monkeypatch):
    """What algorithm 3 guarantees about hand-off and end: each candidate is PPO-refined and the one best on
    its *final* validation return is returned; no hand-off is kept as a fallback, so a run can end below its
    hand-off (thesis 6.4: the hybrid "can also perform worse"). This replaces a slow check that a 1.2M-step
    run ends at least as high as its hand-off on 3 evaluation episodes, which the method does not promise:
    at seed 2 its one candidate's curve went 828 (hand-off, and unchanged after burn-in) -> 657 after the
    first updates, then wandered between 613 and 1094 and ended at 612 (at seed 1: 795.0 -> 751.3).

    Validation returns scripted (the episodes still run and are metered): candidate 0 hand-off 100, final 40;
    candidate 1 hand-off 90, final 60. Both ended below their hand-off, and candidate 0 had the better
    hand-off, yet candidate 1's PPO-trained policy is returned, with validation return 60."""
    script = iter([100.0, 40.0, 90.0, 60.0])   # call order: c0 hand-off, c0 final, c1 hand-off, c1 final
    validated = []
    real = hybrid.validate

    def scripted(policy, budget, seeds):
        res = real(policy, budget, seeds)
        validated.append(policy.flat.copy())
        return EvalResult(np.full(len(seeds), next(script)), res.lengths)
    monkeypatch.setattr(hybrid, "validate", scripted)
    b, log, _, _ = _recording_setup(SHORT, 20_000, 5_000, 1)
    pol, rows = hybrid.run_hybrid(SHORT, b, 0, TINY, log)
    rows = pd.DataFrame(rows)
    assert len(validated) == 4 and next(script, None) is None
    assert list(rows["handoff_validation"]) == [100.0, 90.0] and list(rows["final_validation"]) == [40.0, 60.0]
    assert (pol.meta["candidate"], pol.meta["validation_return"]) == (1, 60.0)
    assert list(rows["selected"]) == [False, True]
    np.testing.assert_array_equal(pol.flat, validated[3])           # candidate 1's final policy ...
    np.testing.assert_array_equal(pol.flat, pol_of(pol, rows.iloc[1]))
    assert not np.array_equal(pol.flat, validated[2])               # ... which PPO moved off its hand-off
    assert not np.array_equal(pol.flat, validated[0])
    # the main curve: the choice so far, scored by the harness on its own seeds (the same policy, the same
    # episodes as the candidate's final point): candidate 0 after it, candidate 1 after both
    main = pd.DataFrame(log.curve).query("curve == 'main'").set_index("phase")["return_mean"]
    assert main["after-candidate-0"] == rows["final_return"][0]
    assert main["after-candidate-1"] == rows["final_return"][1]


@pytest.mark.parametrize("mode", hybrid.CANDIDATE_BUDGETS)
def test_candidate_budgets_and_ppo_steps(mode):
    B = 20_000
    b, log, _, _ = _recording_setup(SHORT, B, 5_000, 1)
    cfg = {**TINY, "candidate_budget": mode}
    p = hybrid.plan(SHORT, hybrid.resolve_config(SHORT, cfg), B, 5_000)
    _, rows = hybrid.run_hybrid(SHORT, b, 1, cfg, log)
    rows = pd.DataFrame(rows)
    sc = pd.DataFrame(log.scalar_rows)
    ea_steps = int(sc["eval_steps"].dropna().sum())
    val = pd.DataFrame(log.extras["validation"])
    assert ea_steps <= p.ea_steps and sc["generation"].max() + 1 <= p.generations   # whole generations in S - R
    assert (rows["ea_steps"] == ea_steps).all() and len(rows) == 2 and (rows["ppo_steps"] > 0).all()
    # every step is accounted for: EA + validation + each candidate's PPO steps
    assert b.used == ea_steps + int(val["length"].sum()) + int(rows["ppo_steps"].sum())
    if mode == "each":   # every candidate exactly P, whatever the EA left
        assert (rows["ppo_budget"] == p.ppo_budget).all()
    else:                # shared: the first gets half of what is left after the reserve, the last the rest
        left0 = B - int(rows["env_steps_start"].iloc[0]) - p.validation_one * 3
        assert rows["ppo_budget"].iloc[0] == left0 // 2
        assert rows["ppo_budget"].iloc[1] == B - int(rows["env_steps_start"].iloc[1]) - p.validation_one
        assert rows["ppo_budget"].sum() > 2 * p.ppo_budget  # the EA phase's unused steps flowed on
    assert (rows["ppo_steps"] <= rows["ppo_budget"] + PPO_SLACK).all()
    # candidate curves are clocked from the hand-off: ppo_steps 0 there, env_steps - start after, spaced by P-scaled
    curves = pd.DataFrame(log.curve)
    for _, r in rows.iterrows():
        c = curves[curves["curve"] == r["curve"]]
        assert c["phase"].iloc[0] == "handoff" and c["ppo_steps"].iloc[0] == 0
        assert (c["ppo_steps"] == c["env_steps"] - r["env_steps_start"]).all()
        assert c["ppo_steps"].iloc[-1] == r["ppo_steps"] and c["phase"].iloc[-1] == "final"
        mid = c["ppo_steps"].iloc[1:-1].to_numpy()
        assert len(mid) >= 2 and (np.diff(mid // p.candidate_every) >= 1).all()
    assert curves.loc[curves["curve"] == "main", "ppo_steps"].isna().all()


@pytest.mark.skipif(ppo_mod.VERSION == "1", reason="needs PPO's hard budget (issue 13 item 4, the PPO change)")
def test_hybrid_meter_and_final_evaluation_stay_within_the_budget():
    for mode in hybrid.CANDIDATE_BUDGETS:
        b, log, _, _ = _recording_setup(SHORT, 20_000, 5_000, 1)
        pol, _ = hybrid.run_hybrid(SHORT, b, 2, {**TINY, "candidate_budget": mode}, log)
        final = log.evaluate(pol)
        assert b.used <= 20_000 and final["env_steps"] <= 20_000, mode


def test_figure_5_5_draws_candidates_from_their_hand_off_on_the_ppo_axis():
    """Candidates start at 0 PPO steps (their ``ppo_steps``), plain PPO at its env steps, on one axis."""
    import types

    from bench.report import figures
    w = figures.WALKER
    runs = pd.DataFrame({"run_id": ["p0", "h0"], "task": [w, w], "label": ["ppo", "hybrid"],
                         "method": ["ppo", "hybrid"], "variant": ["ffnn", "ffnn"], "seed": [0, 0],
                         "budget_env_steps": [1000, 12_500], "final_return_mean": [1.0, 2.0]})
    ppo = pd.DataFrame({"run_id": "p0", "seed": 0, "curve": "main", "env_steps": [0, 500, 1000],
                        "return_mean": [0.0, 1.0, 2.0]})
    cand = pd.DataFrame({"run_id": "h0", "seed": 0, "curve": ["candidate-0"] * 3 + ["candidate-1"] * 2,
                         "env_steps": [7000, 7600, 8010, 9000, 10_000], "ppo_steps": [0, 600, 1010, 0, 1000],
                         "return_mean": [5.0, 6.0, 7.0, 3.0, 4.0]})
    curves = pd.concat([ppo.assign(ppo_steps=np.nan), cand], ignore_index=True)
    cands = pd.DataFrame({"run_id": "h0", "candidate": [0, 1], "niche_id": [4, 9],
                          "curve": ["candidate-0", "candidate-1"], "ea_steps": [6500, 6500]})
    tables = types.SimpleNamespace(runs=runs, curves=curves, candidates=cands)
    fig = figures.draw_5_5(tables, smooth=1)
    ax = fig.axes[0]
    xs = {ln.get_label(): list(ln.get_xdata()) for ln in ax.lines}
    assert xs["hybrid 0, niche 4"] == [0, 600, 1010] and xs["hybrid 1, niche 9"] == [0, 1000]
    ppo_x = next(v for k, v in xs.items() if k.startswith("PPO"))
    assert ppo_x[0] == 0 and ppo_x[-1] == 1000
    assert "PPO env steps" in ax.get_xlabel() and "6,500 env steps" in ax.get_title()
    # records without the column: env steps since the curve's first point
    tables.curves = curves.drop(columns=["ppo_steps"])
    ax = figures.draw_5_5(tables, smooth=1).axes[0]
    assert [list(ln.get_xdata()) for ln in ax.lines if ln.get_label() == "hybrid 0, niche 4"] == [[0, 600, 1010]]


def test_thesis_matrix_gives_every_hybrid_candidate_a_ppo_length_run_after_whole_ea_generations():
    """thesis.yaml: quick and thesis profiles, every task: G >= 1 EA generation, and P = the ppo row's budget
    (before the profile's ``cells``: quick gives the double pendulum's ppo row its own learning-curve budget,
    which the hybrid row, not part of those claims, does not get)."""
    from bench.run import runner
    from bench.run.spec import budget_for, load_experiment

    exp = load_experiment("thesis")
    specs = [s for p in ("quick", "thesis") for s in runner.expand("thesis", p) if s.seed == 0]
    ppo_row = {}
    for p in ("quick", "thesis"):
        plain = exp.profile(p).model_copy(update={"cells": []})
        for t in exp.tasks:
            ppo_row[(p, t)] = budget_for(plain, t, "ppo")
    ppo_budget = {k: b["env_steps"] for k, b in ppo_row.items()}
    hyb = [s for s in specs if s.label == "hybrid"]
    assert len(hyb) == 8
    for s in hyb:
        assert s.config["candidate_budget"] == "each"
        p = hybrid.plan(get_task(s.task), s.config, s.budget["env_steps"], s.budget["eval_every"])
        assert p.generations >= 1, s.short()
        assert p.ppo_budget == ppo_budget[(s.profile, s.task)], s.short()
        # and the candidates are evaluated as often as plain PPO is
        assert p.candidate_every == ppo_row[(s.profile, s.task)]["eval_every"], s.short()
