"""PPO's learners (algorithms/ppo_learner.py): the ``backward`` key, the start-up self-check, the checked
private torch ops (algorithms/torch_private.py), the scoped torch state, and where the choice is recorded."""
import json

import numpy as np
import pytest
import torch

from algorithms import hybrid, ppo_learner, torch_private
from algorithms.base import Budget, RunLog
from algorithms.ppo import PPO
from algorithms.registry import get_method
from algorithms.torch_private import torch_scope
from bench.run import runner
from bench.run.spec import parse_experiment
from tasks.registry import get_task

WALKER = get_task("thesis/walker2d")
PENDULUM = get_task("thesis/double_pendulum")


@pytest.fixture(autouse=True)
def _fresh_checks():
    """Each test sees uncached self-checks and private-op checks (some tests break a learner or an op)."""
    saved = dict(torch_private._STATE)
    ppo_learner.clear_self_checks()
    with torch_scope(threads=1):
        yield
    ppo_learner.clear_self_checks()
    torch_private._STATE.clear()
    torch_private._STATE.update(saved)


def _ppo(task=WALKER, cfg=None, **kw):
    b = Budget(env_steps=10**9).bind(lambda s: task.make_env(s))
    log = RunLog(b)
    return PPO(task, b, 0, {"minibatch": 64, **(cfg or {})}, log, **kw), log


def test_private_ops_are_checked_and_available_on_this_torch():
    ops = torch_private.ops()
    assert torch_private.available() and ops is not None
    assert ops.fused_adam_ is torch._fused_adam_ and ops.tanh_backward is torch.ops.aten.tanh_backward
    assert "private ops checked" in torch_private.reason() and torch.__version__ in torch_private.reason()


def test_a_private_op_that_gives_other_numbers_or_changed_its_signature_is_refused(monkeypatch):
    """``tanh_backward`` is compared with autograd's tanh gradient; a ``_fused_adam_`` that no longer takes
    the call is caught; so is a missing op. Each with the reason."""
    real = torch.ops.aten.tanh_backward
    monkeypatch.setattr(torch.ops.aten, "tanh_backward", lambda g, y: real(g, y) * 1.0000001)
    torch_private._STATE.clear()
    assert torch_private.ops() is None and not torch_private.available()
    assert "tanh_backward differs from autograd" in torch_private.reason()
    monkeypatch.setattr(torch.ops.aten, "tanh_backward", real)

    def changed(*a, **k):
        raise TypeError("_fused_adam_() got an unexpected keyword argument 'beta1'")

    monkeypatch.setattr(torch, "_fused_adam_", changed)
    torch_private._STATE.clear()
    assert not torch_private.available() and "unexpected keyword argument 'beta1'" in torch_private.reason()
    monkeypatch.delattr(torch, "_fused_adam_")
    torch_private._STATE.clear()
    assert not torch_private.available() and "lacks torch._fused_adam_" in torch_private.reason()


def test_auto_takes_the_manual_path_after_the_self_check_passes_and_records_it():
    ppo, log = _ppo()
    assert ppo.backward == "auto" and ppo._manual is not None
    assert ppo.backward_used == log.meta["ppo_backward"] == "manual (self-check passed)"
    assert ppo_learner.self_check(torch, tuple(ppo.net_spec.layers), torch.float32) == (True, "bit-identical to autograd")


def test_self_check_exercises_the_clip_and_a_short_minibatch():
    """The self-check's batch: the last minibatch is short and the clip is active in the policy update."""
    assert ppo_learner.CHECK_SAMPLES % ppo_learner.CHECK_MINIBATCH not in (0, ppo_learner.CHECK_MINIBATCH)
    layers = (21, 64, 32, 32, 6)
    nets = ppo_learner._CheckNets(torch, layers, torch.float32, seed=0)
    batch = ppo_learner._CheckBatch.make(layers, seed=0)
    _, rows = ppo_learner.AutogradLearner(nets, recurrent=False).update(
        batch, ppo_learner.BatchTensors.of(torch, batch, torch.float32), ppo_learner.CHECK_SIGMA, True)
    assert len(rows) == 3 and max(float(r[3]) for r in rows) > 0.05   # clip fraction of some minibatch


@pytest.mark.parametrize("target", ["_value_grads", "_policy_grads"])
def test_a_manual_gradient_one_ulp_off_makes_auto_take_autograd_and_record_why(monkeypatch, target):
    """A manual learner whose gradient differs from autograd's by one ulp in one element fails the
    self-check: ``auto`` runs autograd, and the run's meta says so."""
    original = getattr(ppo_learner.ManualFFNNLearner, target)

    def perturbed(self, layers, *args, **kw):
        original(self, layers, *args, **kw)
        g = layers[0][3]   # the first layer's W.grad, written in place
        g.view(-1)[0] = torch.nextafter(g.view(-1)[0], torch.tensor(np.inf, dtype=g.dtype))

    monkeypatch.setattr(ppo_learner.ManualFFNNLearner, target, perturbed)
    ppo, log = _ppo()
    assert ppo._manual is None
    assert log.meta["ppo_backward"].startswith("autograd (self-check failed: ")
    part = "value" if target == "_value_grads" else "policy"
    assert part in log.meta["ppo_backward"], log.meta


def test_auto_takes_autograd_when_the_private_ops_are_unavailable_and_manual_refuses(monkeypatch):
    monkeypatch.setitem(torch_private._STATE, "ops", None)
    monkeypatch.setitem(torch_private._STATE, "reason", "torch 0.0: lacks torch._fused_adam_")
    ppo, log = _ppo()
    assert ppo._manual is None
    assert log.meta["ppo_backward"] == ("autograd (self-check failed: private torch ops unavailable: "
                                        "torch 0.0: lacks torch._fused_adam_)")
    with pytest.raises(RuntimeError, match="backward='manual' needs torch's private ops"):
        _ppo(cfg={"backward": "manual"})


def test_backward_key_forces_either_learner_without_a_check(monkeypatch):
    def no_check(*a):
        raise AssertionError("forced learners must not run the self-check")

    monkeypatch.setattr(ppo_learner, "self_check", no_check)
    ppo, log = _ppo(cfg={"backward": "autograd"})
    assert ppo._manual is None and log.meta["ppo_backward"] == "autograd (config backward='autograd')"
    ppo, log = _ppo(cfg={"backward": "manual"})
    assert ppo._manual is not None and log.meta["ppo_backward"] == "manual (config backward='manual', no self-check)"
    ppo, log = _ppo(cfg={"backward": "manual"}, backward="autograd")   # the argument overrides the key
    assert ppo._manual is None
    ppo, log = _ppo(cfg={"policy": "rnn"})
    assert ppo._manual is None and log.meta["ppo_backward"].startswith("autograd (RNN policy")


def test_backward_key_names_the_allowed_values():
    with pytest.raises(ValueError, match=r"config 'backward'='fast' is not allowed; allowed values: "
                                         r"\['auto', 'autograd', 'manual'\]"):
        get_method("ppo").resolve_config(PENDULUM, {"backward": "fast"})
    with pytest.raises(ValueError, match=r"ppo: config 'backward'='fast' is not allowed; allowed values: "
                                         r"\['auto', 'autograd', 'manual'\]"):
        get_method("hybrid").resolve_config(PENDULUM, {"ppo": {"backward": "fast"}})
    assert get_method("ppo").resolve_config(PENDULUM, {})["backward"] == "auto"


def _ids(method: str, config: dict) -> set[str]:
    doc = {"name": "ids", "tasks": ["thesis/double_pendulum"], "seeds": 2,
           "methods": [{"method": method, "label": method, "config": config}],
           "profiles": {"smoke": {"budget": {"env_steps": 10_000_000, "eval_every": 100_000}}}}
    return {s.run_id for s in runner.expand(parse_experiment(doc), "smoke")}


@pytest.mark.parametrize("method,key", [("ppo", "backward"), ("hybrid", "ppo.backward")])
def test_backward_changes_the_run_id_only_when_forced_manual(method, key):
    """'auto' and 'autograd' give autograd's numbers by construction, so they keep the ids of before the
    key existed (the config without it); a forced 'manual' skips the check and gets ids of its own."""
    def cfg(v):
        return {"backward": v} if method == "ppo" else {"ppo": {"backward": v}}

    base = _ids(method, {})
    assert _ids(method, cfg("auto")) == _ids(method, cfg("autograd")) == base
    assert not _ids(method, cfg("manual")) & base
    resolved = get_method(method).resolve_config(PENDULUM, {})
    inner = resolved if method == "ppo" else resolved["ppo"]
    assert inner["backward"] == "auto"
    m = get_method(method)
    without = m.run_id_config(resolved)
    assert "backward" not in (without if method == "ppo" else without["ppo"]), key
    assert {k for k in resolved if resolved[k] != without.get(k)} <= {"backward", "ppo"}


def _tiny_train(method: str, config: dict, steps: int) -> None:
    b = Budget(env_steps=steps, eval_every=steps).bind(lambda s: PENDULUM.make_env(s))
    from algorithms.base import EvalResult
    log = RunLog(b, evaluator=lambda pol: EvalResult(np.zeros(1), np.ones(1)))
    get_method(method).train(PENDULUM, b, 3, get_method(method).resolve_config(PENDULUM, config), log)


def test_ppo_train_leaves_torch_threads_and_rng_as_they_were():
    with torch_scope(threads=2, seed=123):
        before = torch.get_rng_state()
        _tiny_train("ppo", {"traj_per_batch": 2, "n_envs": 1}, 3000)
        assert torch.get_num_threads() == 2 and torch.equal(torch.get_rng_state(), before)


def test_hybrid_train_leaves_torch_threads_and_rng_as_they_were():
    cfg = {"n_candidates": 1, "validation_episodes": 1, "ea_fraction": 0.8, "burn_in_iterations": 1,
           "ea": {"population": 2, "workers": 1}, "ppo": {"traj_per_batch": 2, "n_envs": 1}}
    with torch_scope(threads=2, seed=123):
        before = torch.get_rng_state()
        _tiny_train("hybrid", cfg, 120_000)
        assert torch.get_num_threads() == 2 and torch.equal(torch.get_rng_state(), before)


def test_torch_scope_sets_and_restores_also_when_the_block_raises():
    with torch_scope(threads=2, seed=5):
        before = torch.get_rng_state()
        with pytest.raises(KeyError):
            with torch_scope(threads=1, seed=7):
                assert torch.get_num_threads() == 1
                assert torch.equal(torch.get_rng_state(), torch.Generator().manual_seed(7).get_state())
                torch.rand(3)
                raise KeyError("x")
        assert torch.get_num_threads() == 2 and torch.equal(torch.get_rng_state(), before)


def test_the_learner_choice_reaches_the_runs_provenance(tmp_path):
    doc = {"name": "prov", "tasks": ["thesis/double_pendulum"], "seeds": 1,
           "methods": [{"method": "ppo", "label": "ppo", "config": {"traj_per_batch": 2, "n_envs": 1}}],
           "profiles": {"smoke": {"budget": {"env_steps": 3000, "eval_every": 3000, "eval_episodes": 1}}}}
    spec = runner.expand(parse_experiment(doc), "smoke")[0]
    rec = runner.compute_record(spec.to_dict())
    assert rec["status"]["state"] == "done", rec["status"]
    prov = json.loads(rec["files"]["provenance.json"])
    assert prov["method"]["ppo_backward"] == "manual (self-check passed)"


def test_hybrid_seeds_are_the_pinned_constants():
    assert hybrid.ENV_SEED_SALT == 0x4879 and hybrid.CANDIDATE_SEED_STRIDE == 1000
    assert [hybrid.candidate_seed(3, k) for k in range(3)] == [3001, 3002, 3003]


def test_hybrid_budget_swap_is_undone_when_the_block_raises():
    class Learner:
        budget = "own"

    learner = Learner()
    with pytest.raises(RuntimeError):
        with hybrid._budget_swapped(learner, "burn-in"):
            assert learner.budget == "burn-in"
            raise RuntimeError("burn-in failed")
    assert learner.budget == "own"
