"""The EA method's config model: appendix B values (the same on all four thesis tasks) and our choices."""
from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field, model_validator

from algorithms.config import Bool, Float, Int, MethodConfig
from algorithms.policies import DTYPES

#: Bounds of a probability.
_Prob = {"ge": 0, "le": 1}


class EAConfig(MethodConfig):
    """The thesis EA (algorithm 1) with dynamic niches; every key the same default on every task."""

    method_name = "ea"

    population: Int = Field(128, ge=2, description="initial population (Xavier nets); at most extinction_size")
    max_niches: Int = Field(100, ge=1, description="niches at most (generation 0 clusters into this many)")
    r_merge: Float = Field(3.0, gt=0, description="initial merge radius of a niche")
    r_niche: Float = Field(4.0, gt=0, description="initial niche radius")
    merge_scale: Float = Field(1.0, gt=0, description="merge when d < merge_scale (r_merge_i + r_merge_j): 1 as in "
                               "figure 2.4, 0.5 as in step 3's text")
    split_size: Int = Field(64, ge=2, description="niches larger than this try a split (chosen)")
    split_merge_factor: Float = Field(0.5, gt=0, description="merge radius of the two halves of a split (chosen)")
    radius_growth: Float = Field(0.01, ge=0, description="r_niche and r_merge grow by this fraction per generation "
                                 "(chosen)")
    p_mutation: Float = Field(0.01, **_Prob, description="creep-mutation probability per gene")
    sigma: Float = Field(1.0, gt=0, description="initial creep-mutation std (eq 2.4, appendix B 'initial sigma_j')")
    sigma_decay: Float = Field(1.0, gt=0, le=1, description="sigma_g = max(sigma * sigma_decay^g, sigma_min) "
                               "(1: constant)")
    sigma_min: Float = Field(0.0, ge=0, description="floor of the decayed sigma")
    momentum_decay: Float = Field(0.9, ge=0, lt=1, description="gamma of eq 2.5 (chosen)")
    momentum_gain: Float = Field(0.1, gt=0, description="eta of eq 2.5 (chosen)")
    momentum_max_frac: Float = Field(0.1, gt=0, description="|m| < momentum_max_frac * sigma (appendix B: sigma/10)")
    p_crossover_niche: Float = Field(0.6, **_Prob, description="probability of a child per crossover trial inside "
                                     "a niche")
    p_crossover_between: Float = Field(0.6, **_Prob, description="crossover probability per (niche, random other "
                                       "niche) pair (chosen)")
    n_random_niches: Int = Field(1, ge=0, description="other niches each niche crosses with per generation (chosen)")
    p_crossover_global: Float = Field(0.01, **_Prob, description="multi-parent children per individual")
    tournament_niche: Int = Field(8, ge=1, description="tournament size inside a niche")
    tournament_global: Int = Field(200, ge=1, description="tournament size of the multi-parent crossover")
    p_tour: Float = Field(0.6, **_Prob, description="tournament selection: the best entrant wins with p_tour, "
                          "else the next with p_tour, ...")
    elitism: Int = Field(4, ge=0, description="a niche's best that are never mutated")
    n_parents: Int = Field(4, ge=1, description="parents of a multi-parent crossover")
    replacement_start: Int = Field(20, ge=1, description="rank from which rank-linear replacement kills")
    extinction_size: Int = Field(10000, ge=2, description="population cap (excess offspring are dropped at random)")
    safe_mutation: Bool = Field(False, description="SM-G-SUM safe mutation (eqs 2.6-2.9)")
    sm_samples: Int = Field(32, ge=1, description="observations kept per individual for the sensitivity")
    sm_stride: Int = Field(10, ge=1, description="FFNN: every sm_stride-th step; RNN: consecutive from the start")
    sm_floor: Float = Field(0.01, gt=0, description="sensitivity floor (eq 2.8 never divides by ~0)")
    policy: Literal["ffnn", "rnn"] = Field("ffnn", description="policy network: 'ffnn' or 'rnn' (an Elman layer "
                                           "of rnn_units)")
    rnn_units: Int = Field(16, ge=1, description="Elman recurrent units for policy 'rnn'")
    precision: Literal[DTYPES] = Field("float32", description="forward-pass dtype of the evaluation (genomes stay "
                                       "float64; chosen)")
    hidden: list[Annotated[Int, Field(ge=1)]] = Field([64, 64], description="hidden sizes for tasks without "
                                                      "appendix B layers")
    workers: Int | None = Field(None, ge=1, description="evaluation processes (null = all cores); the numbers do "
                                "not depend on it")
    lockstep_batch: Int = Field(48, ge=1, description="individuals stepped together per worker (refilled as "
                                "episodes end)")
    episodes_per_eval: Int = Field(1, ge=1, description="episodes per fitness evaluation")
    reevaluate: Bool = Field(True, description="re-evaluate unchanged survivors each generation (false: keep "
                             "their fitness)")
    max_generations: Int | None = Field(None, ge=1, description="generations at most (null = until the budget)")

    @model_validator(mode="after")
    def _population_fits(self) -> EAConfig:
        if self.population > self.extinction_size:
            raise ValueError(f"config 'population'={self.population} exceeds 'extinction_size'="
                             f"{self.extinction_size}")
        return self

    @classmethod
    def finish(cls, task: Any, cfg: dict) -> dict:
        """Refuse a task without a Body: the EA's lockstep evaluation steps thesis bodies."""
        from algorithms.base import TaskNotSupported

        if task is not None and task.body() is None:
            from tasks.registry import list_tasks
            raise TaskNotSupported(f"ea: task {task.name!r} has no Body; the EA's lockstep evaluation needs a "
                                   f"thesis task, one of {[t.name for t in list_tasks('thesis')]}")
        return cfg
