"""The hybrid EA -> PPO method (thesis section 4.3, algorithm 3; section 6.4).

1. Run the EA (algorithm 1) for ``ea_fraction`` of the step budget, evaluating in
   float64 unless ``ea.precision`` says otherwise (the ea method's default is float32),
   so that PPO's float64 network starts from exactly the policy whose fitness was measured.
2. Select ``n_candidates`` candidates from distinct niches (``selection``).
3. For each candidate in turn, on its equal share of the remaining budget:
   load it as PPO's mean network with sigma outside the network (figure 2.8);
   burn in for ``burn_in_iterations`` batches updating only the value network,
   with the raised ``burn_in_sigma``; then PPO until the share is spent.

Every phase's steps are metered on the run's one budget. Each candidate logs its
own curve (``candidate-<k>``) and a row in the ``candidates`` extra table (niche
id, niche rank, EA fitness at hand-off, hand-off and final return), so figure 5.5
(PPO mean +/- std against each niche's hybrid curve) can be drawn. The ``main``
curve is the run's best policy so far: the EA's best during the EA phase, then
the best candidate after each candidate's PPO phase. The best candidate (by its
final evaluation) is returned.
"""
from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from algorithms import ea as ea_mod
from algorithms import ppo as ppo_mod
from algorithms.base import Budget, Method, RunLog, merge_config
from algorithms.policies import NetworkPolicy
from algorithms.registry import register

VERSION = "1"

SELECTIONS = ("best_niches", "spread")

CONFIG_DOC: dict[str, str] = {
    "ea_fraction": "share of the step budget spent in the EA phase (0 < f < 1)",
    "n_candidates": "candidates handed to PPO, each from a distinct niche (thesis: 5)",
    "selection": "candidate rule: 'best_niches' (best individual of each of the K best niches) "
                 "or 'spread' (K niches evenly spaced over the niche ranking)",
    "burn_in_iterations": "value-only PPO batches before the policy is trained (appendix B: 1000)",
    "burn_in_max_fraction": "cap on burn-in as a fraction of each candidate's step share",
    "burn_in_sigma": "exploration sigma during burn-in (raised, section 4.3)",
    "ea": "EA config overrides (see the ea method)",
    "ppo": "PPO config overrides (see the ppo method); sigma_mode must keep sigma outside the network",
    "policy": "policy network: 'ffnn' or 'rnn' (applies to both phases)",
}


def default_config(task: Any) -> dict:
    return {"ea_fraction": 0.3, "n_candidates": 5, "selection": "best_niches",
            "burn_in_iterations": 1000, "burn_in_max_fraction": 0.25, "burn_in_sigma": 0.8,
            "ea": {}, "ppo": {}, "policy": "ffnn"}


def resolve_config(task: Any, config: dict | None) -> dict:
    cfg = merge_config("hybrid", default_config(task), config)
    if not 0.0 < float(cfg["ea_fraction"]) < 1.0:
        raise ValueError(f"config 'ea_fraction'={cfg['ea_fraction']!r} must lie in (0, 1)")
    if int(cfg["n_candidates"]) < 1:
        raise ValueError(f"config 'n_candidates'={cfg['n_candidates']!r} must be an integer >= 1")
    if cfg["selection"] not in SELECTIONS:
        raise ValueError(f"config 'selection'={cfg['selection']!r} is not allowed; allowed values: {list(SELECTIONS)}")
    if int(cfg["burn_in_iterations"]) < 0:
        raise ValueError(f"config 'burn_in_iterations'={cfg['burn_in_iterations']!r} must be >= 0")
    if not 0.0 <= float(cfg["burn_in_max_fraction"]) < 1.0:
        raise ValueError(f"config 'burn_in_max_fraction'={cfg['burn_in_max_fraction']!r} must lie in [0, 1)")
    if not float(cfg["burn_in_sigma"]) > 0:
        raise ValueError(f"config 'burn_in_sigma'={cfg['burn_in_sigma']!r} must be > 0")
    for k in ("ea", "ppo"):
        if not isinstance(cfg[k], dict):
            raise ValueError(f"config {k!r}={cfg[k]!r} must be a mapping of {k} config overrides")
    if cfg["ppo"].get("sigma_mode", "decay") == "network":
        raise ValueError("config 'ppo.sigma_mode'='network' is not allowed for the hybrid: the EA's networks "
                         "output only means, sigma is handled outside (figure 2.8); allowed: ['decay', 'param']")
    # the two phases' own checks (unknown keys, ranges, a task the EA cannot run), before any compute
    ea_mod.resolve_config(task, _ea_config(cfg))
    ppo_mod.resolve_config(task, {"policy": cfg["policy"], **cfg["ppo"]})
    return cfg


@dataclasses.dataclass
class Candidate:
    index: int
    niche_id: int
    niche_rank: int
    ea_fitness: float
    flat: np.ndarray


def select_candidates(niches: list[ea_mod.NicheSummary], k: int, rule: str) -> list[Candidate]:
    """K candidates from K distinct niches (``niches`` ranked best first)."""
    if rule not in SELECTIONS:
        raise ValueError(f"selection {rule!r} is not allowed; allowed values: {list(SELECTIONS)}")
    ranked = sorted(niches, key=lambda s: s.rank)
    k = min(int(k), len(ranked))
    if rule == "best_niches":
        chosen = ranked[:k]
    else:
        idx = np.unique(np.round(np.linspace(0, len(ranked) - 1, k)).astype(int))
        chosen = [ranked[i] for i in idx]
    return [Candidate(i, s.niche_id, s.rank, float(s.elite_fitness[0]), np.array(s.elite_flats[0]))
            for i, s in enumerate(chosen)]


def _sub_budget(budget: Budget, until: int) -> Budget:
    """A view of ``budget`` that is spent at meter count ``until`` (same meter, clock and envs)."""
    return dataclasses.replace(budget, env_steps=max(1, int(until)))


def _ea_config(cfg: dict) -> dict:
    ecfg = {"policy": cfg["policy"], **cfg["ea"]}
    ecfg.setdefault("precision", "float64")  # the elites' fitness is what PPO's float64 net starts from
    return ecfg


def _ppo_config(cfg: dict, task: Any) -> dict:
    pcfg = {"policy": cfg["policy"], **cfg["ppo"]}
    pcfg.setdefault("dtype", "float64")  # exact hand-off: the EA's float64 genomes load bit for bit
    return pcfg


def run_hybrid(task: Any, budget: Budget, seed: int, config: dict | None, log: RunLog) -> tuple[NetworkPolicy, list[dict]]:
    cfg = resolve_config(task, config)
    total = int(budget.env_steps)
    # 1. EA phase
    ea_until = int(round(float(cfg["ea_fraction"]) * total))
    ea_res = ea_mod.run_ea(task, _sub_budget(budget, ea_until), seed, _ea_config(cfg), log)
    best_policy, best_return = ea_res.policy, -np.inf
    # 2. candidates from distinct niches
    cands = select_candidates(ea_res.niches, int(cfg["n_candidates"]), cfg["selection"])
    rows: list[dict] = []
    finals: dict[str, NetworkPolicy] = {}
    start = int(budget.meter.count)
    share = max(1, (total - start) // max(1, len(cands)))
    pcfg = _ppo_config(cfg, task)
    for c in cands:
        if budget.spent():
            break
        until = total if c.index == len(cands) - 1 else min(total, start + share * (c.index + 1))
        curve = f"candidate-{c.index}"
        sub = _sub_budget(budget, until)
        tags = {"niche_id": c.niche_id}
        learner = ppo_mod.PPO(task, sub, int(seed) * 1000 + c.index + 1, pcfg, log, init_flat=c.flat,
                              curve=curve, env_seed=1_000_000 + 1000 * int(seed) + 100 * c.index, eval_tags=tags)
        try:
            handoff = log.evaluate(learner.deterministic_policy(), curve=curve, phase="handoff", **tags)
            # 3a. burn-in: value net only, raised sigma, capped to a fraction of the share
            burn_until = int(budget.meter.count) + int(float(cfg["burn_in_max_fraction"])
                                                        * (until - int(budget.meter.count)))
            if burn_until > budget.meter.count and int(cfg["burn_in_iterations"]) > 0:
                learner.budget = _sub_budget(budget, burn_until)
                learner.burn_in(int(cfg["burn_in_iterations"]), float(cfg["burn_in_sigma"]))
                learner.budget = sub
            # 3b. PPO on the rest of the share
            policy = learner.learn(until=until)
        finally:
            learner.close()
        final = log.evaluate(policy, curve=curve, phase="final", **tags)
        rows.append({"candidate": c.index, "niche_id": c.niche_id, "niche_rank": c.niche_rank,
                     "ea_fitness": c.ea_fitness, "handoff_return": handoff["return_mean"],
                     "final_return": final["return_mean"], "curve": curve,
                     "env_steps_start": handoff["env_steps"], "env_steps_end": final["env_steps"]})
        finals[f"candidate-{c.index}-niche-{c.niche_id}"] = policy
        if final["return_mean"] > best_return:
            best_return, best_policy = final["return_mean"], policy
        log.evaluate(best_policy, curve="main", phase=f"after-candidate-{c.index}")
    log.extra("candidates", rows)
    best_policy.meta.update({"method": "hybrid"})
    best_policy.extra_policies = finals  # saved as policy-candidate-<k>-niche-<id>.npz (filmstrips)
    return best_policy, rows


def train(task: Any, budget: Budget, seed: int, config: dict, log: RunLog) -> NetworkPolicy:
    """Hybrid EA -> PPO (algorithm 3) through the method contract: the best candidate."""
    return run_hybrid(task, budget, seed, config, log)[0]


METHOD = register(Method(name="hybrid", train=train, default_config=default_config, check=resolve_config,
                         description="thesis hybrid: EA, then PPO seeded from the best individuals of distinct "
                                     "niches after a value-only burn-in (algorithm 3)",
                         version=VERSION))
