"""The hybrid EA -> PPO method's config model; its ``ea`` and ``ppo`` keys embed the phases' resolved configs."""
from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, model_validator

from algorithms.base import VALIDATION_EPISODES_MAX
from algorithms.config import Float, Int, MethodConfig
from algorithms.ea_config import EAConfig
from algorithms.ppo_config import PPOConfig

SELECTIONS = ("best_niches", "spread")
CANDIDATE_BUDGETS = ("each", "shared")
#: The phases' dtype unless overridden: float64 in both, so the elites' measured fitness is exactly
#: what PPO's float64 net starts from (the ea method alone evaluates in float32).
EA_FIXED = {"precision": "float64"}
PPO_FIXED = {"dtype": "float64"}


class HybridConfig(MethodConfig):
    """The hybrid (algorithm 3): EA phase, candidates from distinct niches, PPO on each."""

    method_name = "hybrid"

    candidate_budget: Literal[CANDIDATE_BUDGETS] = Field(
        "each", description="'each': every candidate the same PPO budget (1 - ea_fraction) x budget / n_candidates "
                            "(the thesis protocol); 'shared': candidates split what the EA phase leaves, one after "
                            "another")
    ea_fraction: Float = Field(0.6, gt=0, lt=1, description="share of the step budget for the EA phase and the "
                               "validation episodes")
    n_candidates: Int = Field(5, ge=1, description="candidates handed to PPO, each from a distinct niche (thesis: 5)")
    selection: Literal[SELECTIONS] = Field(
        "best_niches", description="candidate rule: 'best_niches' (best individual of each of the K best niches) "
                                   "or 'spread' (K niches evenly spaced over the niche ranking)")
    validation_episodes: Int = Field(3, ge=1, le=VALIDATION_EPISODES_MAX,
                                     description="deterministic episodes on validation seeds per candidate at "
                                                 "hand-off and at the end (metered); the returned candidate is the "
                                                 "best final validation return")
    burn_in_iterations: Int = Field(1000, ge=0, description="value-only PPO batches before the policy is trained "
                                    "(appendix B: 1000)")
    burn_in_max_fraction: Float = Field(0.25, ge=0, lt=1, description="cap on burn-in as a fraction of each "
                                        "candidate's PPO budget")
    burn_in_sigma: Float = Field(0.8, gt=0, description="exploration sigma during burn-in (raised, section 4.3)")
    ea: dict[str, Any] = Field({}, description="EA config overrides (see the ea method; evaluation in float64 "
                               "unless ea.precision says otherwise); resolved in full into the hybrid's config")
    ppo: dict[str, Any] = Field({}, description="PPO config overrides (see the ppo method; float64 nets unless "
                                "ppo.dtype says otherwise; sigma_mode must keep sigma outside the network); "
                                "resolved in full into the hybrid's config")
    policy: Literal["ffnn", "rnn"] = Field("ffnn", description="policy network: 'ffnn' or 'rnn' (applies to both "
                                           "phases)")

    @model_validator(mode="after")
    def _sigma_outside_the_network(self) -> HybridConfig:
        if self.ppo.get("sigma_mode", "decay") == "network":
            raise ValueError("config 'ppo.sigma_mode'='network' is not allowed for the hybrid: the EA's networks "
                             "output only means, sigma is handled outside (figure 2.8); allowed: ['decay', 'param']")
        return self

    @model_validator(mode="after")
    def _one_policy(self) -> HybridConfig:
        for key, sub in (("ea", self.ea), ("ppo", self.ppo)):
            if "policy" in sub and sub["policy"] != self.policy:
                raise ValueError(f"config '{key}.policy'={sub['policy']!r} differs from the hybrid's 'policy'="
                                 f"{self.policy!r}; set 'policy' once, it applies to both phases")
        return self

    @classmethod
    def finish(cls, task: Any, cfg: dict) -> dict:
        """``ea`` and ``ppo`` become the phases' fully resolved configs (their own checks: unknown keys, ranges,
        a task the EA cannot run), before any compute. Idempotent: resolving a resolved config gives it back."""
        cfg = dict(cfg)
        cfg["ea"] = EAConfig.resolve(task, {**EA_FIXED, **cfg["ea"], "policy": cfg["policy"]})
        cfg["ppo"] = PPOConfig.resolve(task, {**PPO_FIXED, **cfg["ppo"], "policy": cfg["policy"]})
        return cfg
