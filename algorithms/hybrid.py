"""The hybrid EA -> PPO method (thesis section 4.3, algorithm 3; section 6.4).

1. Run the EA (algorithm 1) for whole generations that fit its share of the step
   budget, evaluating in float64 unless ``ea.precision`` says otherwise (the ea
   method's default is float32), so that PPO's float64 network starts from exactly
   the policy whose fitness was measured.
2. Select ``n_candidates`` candidates from distinct niches (``selection``), by the
   EA's fitness (its own training episodes).
3. For each candidate in turn: validate it (``validation_episodes`` deterministic
   episodes on validation seeds, metered), load it as PPO's mean network with sigma
   outside the network (figure 2.8); burn in for ``burn_in_iterations`` batches
   updating only the value network, with the raised ``burn_in_sigma``; then PPO on
   the candidate's PPO budget; validate again.
4. Return the candidate with the best final **validation** return. The validation
   seeds (:func:`algorithms.base.validation_seeds`) are disjoint from the training
   seeds and from the harness's evaluation seeds, so the leaderboard's score of the
   returned policy is measured on episodes that took no part in choosing it.

Budget protocols (config ``candidate_budget``; B = the run's env-step budget, the
one the meter honours and the leaderboard reports; f = ``ea_fraction``, K =
``n_candidates``, H = the task's horizon):

* ``each`` (the thesis, figure 5.5: every candidate a PPO-length run). Every
  candidate gets exactly the same PPO budget P = floor((1 - f) B / K) (burn-in
  included); the EA phase and all validation episodes come out of the rest,
  B - K P. So B = EA share + K P: an experiment that wants PPO-length candidates
  gives the hybrid row K / (1 - f) times plain PPO's budget (thesis.yaml:
  ``method_scale`` 12.5 with f = 0.6, K = 5, so P is exactly PPO's budget). Steps
  the EA phase does not use are not spent.
* ``shared`` (one total budget, the behaviour before issue 13): the EA phase as
  above, then the candidates one after another, each on an equal split of what is
  left (the EA phase's unused steps included), the last taking the rest.

In both, the validation reserve R = 2 K ``validation_episodes`` H (a hand-off and a
final validation per candidate, each episode at most H steps) comes out of the EA's
share S = B - K P; the EA runs G = floor((S - R) / (population x H x
episodes_per_eval)) whole generations (capped by ``ea.max_generations``), each
costing at most population x H x episodes_per_eval steps in its first generation
(the EA's own hard budget cuts a grown population at the share). A config whose
share cannot fit one generation (G = 0) is refused before any compute
(:func:`check_budget`, naming the numbers). The hybrid thus always reaches PPO.

Every phase's steps are metered on the run's one budget. Each candidate logs its
own curve (``candidate-<k>``), clocked from its hand-off: its points carry
``ppo_steps`` (PPO env steps since the hand-off, burn-in included; 0 at the
hand-off) and come every ``eval_every x P / B`` PPO steps (as many points per
candidate as the run has), so a candidate's curve lies on the same "PPO env
steps" axis as plain PPO's ``env_steps``. Each candidate has a row in the
``candidates`` extra table (niche id and rank, EA fitness, hand-off and final
return on the harness's evaluation *and* on validation, its PPO budget and steps,
whether it was returned) and its validation episodes are rows of the
``validation`` extra table (seed, return, length). The ``main`` curve is the run's
choice so far: the EA's best (by EA fitness) during the EA phase, then the best
candidate by final validation return after each candidate.

On a spread layout (``budget.layout.spread``: ``--backend ray --run-cores N``, N > 1) the EA phase's
population evaluation goes to Ray actors (as the ea method's), and in ``each`` mode, when the EA phase
stayed within its cap (then every candidate's budget is exactly P whatever the others cost), the
candidates run as parallel Ray tasks, up to N at once, replayed in candidate order into the run's log
and meter (:mod:`algorithms.hybrid_ray`): the record is the serial run's bit for bit.
:func:`candidates_in_parallel` lists the conditions; otherwise they run one after another.

Checkpoints (``Method(checkpoints=True)``): the run's state is saved at the EA phase's generation
boundaries (``run_ea`` offers its own state through the scope ``ea`` of the run's checkpoint,
:meth:`algorithms.checkpoint.Checkpoint.scoped`) and after each candidate (the selection, the rows
and policies so far, the choice so far: :class:`_Progress`), so a killed run resumes mid-EA-phase or
mid-candidates to the same numbers. A candidate's PPO offers nothing: a candidate interrupted midway
starts again from its hand-off.

The method's run-id version composes the versions of the methods it runs
(``hybrid-<v>+ea-<v>+ppo-<v>``), and its resolved config embeds the fully
resolved ``ea`` and ``ppo`` configs, so a change in either moves the hybrid's run
ids.
"""
from __future__ import annotations

import contextlib
import dataclasses
from fractions import Fraction
from typing import Any, Iterator, Mapping

import numpy as np

from algorithms import ea as ea_mod
from algorithms import ppo as ppo_mod
from algorithms.base import (Budget, BudgetError, EvalResult, Method, RunLog, evaluate_policy, training_seed,
                             validation_seeds)
from algorithms.hybrid_config import CANDIDATE_BUDGETS, SELECTIONS, HybridConfig  # noqa: F401 (re-exported)
from algorithms.policies import NetworkPolicy
from algorithms.registry import register
from algorithms.torch_private import torch_scope


VERSION = "2"
#: The run-id version: the hybrid's own and those of the methods it composes.
COMPOSED_VERSION = f"hybrid-{VERSION}+ea-{ea_mod.VERSION}+ppo-{ppo_mod.VERSION}"

#: One line per config key (from the config model, :class:`algorithms.hybrid_config.HybridConfig`).
CONFIG_DOC: dict[str, str] = {name: f.description or "" for name, f in HybridConfig.model_fields.items()}


def default_config(task: Any) -> dict:
    """The hybrid's own defaults; ``ea`` and ``ppo`` hold overrides until :func:`resolve_config` fills them in."""
    return HybridConfig.defaults_for(task)


def resolve_config(task: Any, config: dict | None) -> dict:
    """Defaults with ``config`` on top, checked; ``ea`` and ``ppo`` become the phases' fully resolved configs.

    Idempotent: resolving a resolved config gives it back (the runner re-resolves in the worker).
    """
    return HybridConfig.resolve(task, config)


@dataclasses.dataclass(frozen=True)
class Plan:
    """How a budget B splits (module doc): the EA's share, its whole generations, the candidates' PPO budget."""

    env_steps: int            # B
    candidate_budget: str
    n_candidates: int         # K
    ppo_budget: int           # P = floor((1 - f) B / K): each candidate's PPO steps ('each'; nominal for 'shared')
    ea_share: int             # S = B - K P: the EA phase plus every validation episode
    validation_reserve: int   # R = 2 K validation_episodes H
    validation_one: int       # one validation's worst case, validation_episodes x H
    generation_steps: int     # a generation's worst case, population x H x episodes_per_eval
    generations: int          # G = floor((S - R) / generation_steps), capped by ea.max_generations
    ea_steps: int             # S - R: the EA phase's hard cap
    candidate_every: int      # evaluation interval of a candidate curve, in PPO steps


def plan(task: Any, cfg: dict, env_steps: int, eval_every: int) -> Plan:
    """The budget layout of a resolved config (module doc); ``BudgetError`` naming the numbers if one
    EA generation, or any PPO step, does not fit."""
    B, K, H = int(env_steps), int(cfg["n_candidates"]), int(task.horizon)
    f = float(cfg["ea_fraction"])
    P = int((1 - Fraction(repr(f))) * B // K)  # exact: 0.6 is 3/5, not 0.59999...
    S = B - K * P
    one = int(cfg["validation_episodes"]) * H
    R = 2 * K * one
    gen = int(cfg["ea"]["population"]) * H * int(cfg["ea"]["episodes_per_eval"])
    G = max(0, (S - R) // gen)
    where = (f"budget env_steps={B}, ea_fraction={f}, n_candidates={K}, candidate_budget="
             f"{cfg['candidate_budget']!r} on {getattr(task, 'name', task)!r} (horizon {H})")
    if G < 1:
        raise BudgetError(
            f"hybrid: the EA phase cannot fit one generation: its share B - K*P = {B} - {K}*{P} = {S} steps, minus "
            f"the validation reserve 2 x n_candidates x validation_episodes x horizon = {R}, leaves {S - R}, "
            f"fewer than one generation's worst case ea.population x horizon x ea.episodes_per_eval = "
            f"{cfg['ea']['population']} x {H} x {cfg['ea']['episodes_per_eval']} = {gen} ({where}); raise the "
            f"budget or ea_fraction, or lower ea.population, n_candidates or validation_episodes")
    if P < 1:
        raise BudgetError(f"hybrid: no PPO steps per candidate: (1 - ea_fraction) x B / K = {P} ({where})")
    if cfg["ea"].get("max_generations") is not None:
        G = min(G, int(cfg["ea"]["max_generations"]))
    every = max(1, int(eval_every) * P // B)
    return Plan(B, cfg["candidate_budget"], K, P, S, R, one, gen, G, S - R, every)


def check_budget(task: Any, config: dict, budget: Mapping[str, Any]) -> None:
    """``Method.check_budget``: refuse a config whose EA phase cannot fit one generation in this cell's budget."""
    plan(task, config, int(budget["env_steps"]), int(budget.get("eval_every", 10_000)))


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
    """The EA phase's resolved config (float64 evaluation unless overridden)."""
    return dict(cfg["ea"])


def _ppo_config(cfg: dict, task: Any = None) -> dict:
    """The candidates' resolved PPO config (float64 nets unless overridden: the EA's genomes load bit for bit)."""
    return dict(cfg["ppo"])


def validate(policy: NetworkPolicy, budget: Budget, seeds: list[int]) -> EvalResult:
    """Deterministic episodes of ``policy`` on metered envs reset with ``seeds`` (the hybrid's own selection)."""
    return evaluate_policy(lambda s: budget.make_env(s), policy, seeds)


#: Salt of the candidates' rollout-episode seeds, ``training_seed(seed, ENV_SEED_SALT, k)``: "Hy" in ASCII,
#: a seed stream of its own, apart from the EA's and the harness's evaluation and validation seeds. Pinned:
#: the golden numbers and the shipped runs depend on it.
ENV_SEED_SALT = 0x4879
#: Candidate k's PPO learner seed is ``seed * CANDIDATE_SEED_STRIDE + k + 1``: distinct for every (run
#: seed, candidate) pair with fewer than 1000 candidates, and never a run's own seed (k + 1 >= 1). Pinned
#: like :data:`ENV_SEED_SALT`.
CANDIDATE_SEED_STRIDE = 1000


def candidate_seed(seed: int, index: int) -> int:
    """The seed of candidate ``index``'s PPO learner (its nets' init and shuffles)."""
    return int(seed) * CANDIDATE_SEED_STRIDE + int(index) + 1


@contextlib.contextmanager
def _budget_swapped(learner: Any, budget: Budget) -> Iterator[None]:
    """Run the block with ``learner.budget`` set to ``budget``; the learner's own is restored after, also
    when the block raises."""
    own = learner.budget
    learner.budget = budget
    try:
        yield
    finally:
        learner.budget = own


@dataclasses.dataclass
class _Candidates:
    """Step 3 of :func:`run_hybrid`: each candidate's validation, burn-in and PPO on one run's budget,
    and the rows they log (module doc)."""

    task: Any
    budget: Budget
    seed: int
    cfg: dict
    plan: Plan
    log: RunLog
    spec: Any        # the EA's PolicySpec (the candidates' genome layout)
    ea_used: int     # the meter count at the end of the EA phase
    n: int           # K, the number of candidates selected
    val_seeds: list[int] = dataclasses.field(default_factory=list)
    rows: list[dict] = dataclasses.field(default_factory=list)
    val_rows: list[dict] = dataclasses.field(default_factory=list)
    finals: dict[str, NetworkPolicy] = dataclasses.field(default_factory=dict)

    def validation(self, policy: NetworkPolicy, c: Candidate, phase: str) -> float:
        """Mean return of ``policy`` on the validation seeds (metered); each episode a ``validation`` row."""
        start = int(self.budget.meter.count)
        res = validate(policy, self.budget, self.val_seeds)
        for s, r, n in zip(self.val_seeds, res.returns, res.lengths):
            self.val_rows.append({"candidate": c.index, "niche_id": c.niche_id, "phase": phase, "seed": int(s),
                                  "return": float(r), "length": int(n), "env_steps": start})
        return float(np.mean(res.returns))

    def allocation(self, c: Candidate) -> int:
        """Candidate ``c``'s PPO budget; what is left must still cover its final validation and the later
        candidates' validations."""
        p = self.plan
        reserve = p.validation_one * (1 + 2 * (self.n - c.index - 1))
        avail = int(self.budget.env_steps) - int(self.budget.meter.count) - reserve
        alloc = min(p.ppo_budget, avail) if p.candidate_budget == "each" else avail // (self.n - c.index)
        return max(0, alloc)

    def train(self, c: Candidate, start: int, alloc: int) -> tuple[NetworkPolicy, dict]:
        """Load ``c`` into a PPO learner, burn in the value net, then PPO until ``start + alloc``; the trained
        policy and the hand-off evaluation."""
        cfg, budget, log = self.cfg, self.budget, self.log
        curve, tags, until = f"candidate-{c.index}", {"niche_id": c.niche_id}, start + alloc
        log.start_curve(curve, every=self.plan.candidate_every, origin_column="ppo_steps")
        learner = ppo_mod.PPO(self.task, _sub_budget(budget, until), candidate_seed(self.seed, c.index),
                              _ppo_config(cfg), log, init_flat=c.flat, curve=curve,
                              env_seed=training_seed(self.seed, ENV_SEED_SALT, c.index), eval_tags=tags)
        try:
            handoff = log.evaluate(learner.deterministic_policy(), curve=curve, phase="handoff", **tags)
            # 3a. burn-in: value net only, raised sigma, capped to a fraction of the candidate's PPO budget
            burn_until = start + int(float(cfg["burn_in_max_fraction"]) * alloc)
            if burn_until > budget.meter.count and int(cfg["burn_in_iterations"]) > 0:
                with _budget_swapped(learner, _sub_budget(budget, burn_until)):
                    learner.burn_in(int(cfg["burn_in_iterations"]), float(cfg["burn_in_sigma"]))
            # 3b. PPO on the rest of the candidate's budget
            policy = learner.learn(until=until) if alloc > 0 else learner.deterministic_policy()
        finally:
            learner.close()
        return policy, handoff

    def run(self, c: Candidate, alloc: int | None = None) -> tuple[NetworkPolicy, float]:
        """Candidate ``c`` from hand-off to final validation; its row logged; (policy, final validation).
        ``alloc``: its PPO budget when the caller knows it (a parallel task, :mod:`algorithms.hybrid_ray`);
        None: :meth:`allocation` at the hand-off."""
        handoff_val = self.validation(NetworkPolicy(self.spec, c.flat), c, "handoff")
        alloc = self.allocation(c) if alloc is None else int(alloc)
        start = int(self.budget.meter.count)
        policy, handoff = self.train(c, start, alloc)
        curve, tags = f"candidate-{c.index}", {"niche_id": c.niche_id}
        final = self.log.evaluate(policy, curve=curve, phase="final", **tags)
        ppo_steps = int(self.budget.meter.count) - start
        final_val = self.validation(policy, c, "final")
        self.rows.append({"candidate": c.index, "niche_id": c.niche_id, "niche_rank": c.niche_rank,
                          "ea_fitness": c.ea_fitness, "handoff_return": handoff["return_mean"],
                          "handoff_validation": handoff_val, "final_return": final["return_mean"],
                          "final_validation": final_val, "curve": curve, "env_steps_start": start,
                          "env_steps_end": start + ppo_steps, "ppo_budget": int(alloc), "ppo_steps": ppo_steps,
                          "ea_steps": self.ea_used, "selected": False})
        self.finals[f"candidate-{c.index}-niche-{c.niche_id}"] = policy
        return policy, final_val


def _ea_phase(task: Any, budget: Budget, seed: int, cfg: dict, p: Plan, log: RunLog, start: int) -> Any:
    """Step 1: at most G whole generations of the EA within S - R steps from meter count ``start``."""
    ea_cfg = {**_ea_config(cfg), "max_generations": p.generations}
    return ea_mod.run_ea(task, _sub_budget(budget, int(start) + p.ea_steps), seed, ea_cfg, log)


@contextlib.contextmanager
def _checkpoint_scope(log: RunLog, name: str, saved: Mapping[str, Any], also: Mapping[str, Any]) -> Iterator[None]:
    """Run the block with ``log.checkpoint`` the run checkpoint's view for scope ``name``
    (:meth:`algorithms.checkpoint.Checkpoint.scoped`): the EA phase's ``run_ea`` restores and offers its own
    state through it, stored as ``{**also, name: state}``; the run's own checkpoint is put back after."""
    root = log.checkpoint
    log.checkpoint = root.scoped(name, saved, also)
    try:
        yield
    finally:
        log.checkpoint = root


@dataclasses.dataclass
class _Progress:
    """The hybrid's state after the EA phase (what a checkpoint after a candidate holds, with the run's log
    and meter): the selection, the candidates done and their rows, the choice so far."""

    ea_start: int                 # meter count at the EA phase's start
    ea_used: int                  # meter count at its end
    spec: Any                     # the EA's PolicySpec
    cands: list[Candidate]
    best_policy: NetworkPolicy    # the EA's best until a candidate is validated
    best_val: float = -np.inf
    best_k: int | None = None
    done: int = 0                 # candidates finished (a prefix of ``cands``)
    rows: list[dict] = dataclasses.field(default_factory=list)
    val_rows: list[dict] = dataclasses.field(default_factory=list)
    finals: dict[str, NetworkPolicy] = dataclasses.field(default_factory=dict)


def _progress(task: Any, budget: Budget, seed: int, cfg: dict, p: Plan, log: RunLog) -> _Progress:
    """Steps 1 and 2, or the progress a checkpoint holds. The run's one ``restore`` happens here: its method
    state is ``{"candidates": _Progress}`` after a candidate, ``{"ea_start": n, "ea": state}`` during the EA
    phase (the EA resumes from its own state through the scoped view), or None (from scratch)."""
    saved = log.checkpoint.restore() or {}
    log.checkpoint.due()   # the save schedule starts here: the first save at the first boundary after `every` steps
    if "candidates" in saved:
        return saved["candidates"]
    ea_start = int(saved.get("ea_start", budget.meter.count))
    with _checkpoint_scope(log, "ea", saved, {"ea_start": ea_start}):
        ea_res = _ea_phase(task, budget, seed, cfg, p, log, ea_start)
    # 2. candidates from distinct niches (by EA fitness: the EA's own training episodes)
    cands = select_candidates(ea_res.niches, int(cfg["n_candidates"]), cfg["selection"])
    return _Progress(ea_start, int(budget.meter.count), ea_res.state.spec, cands, ea_res.policy)


def candidates_in_parallel(run: _Candidates, ea_start: int) -> bool:
    """True when the candidates may run as parallel tasks (:mod:`algorithms.hybrid_ray`) to the serial
    path's numbers: the run spreads (``budget.layout.spread``); ``candidate_budget`` 'each' with an EA phase
    that used at most its cap S - R, so every candidate's :meth:`_Candidates.allocation` is exactly P
    whatever the others' validation episodes cost (each candidate's steps are at most 2 x
    ``validation_one`` + P, and the run's rest covers that for all of them); no wall-clock limit (it
    would cut a task where the serial run is not cut); and a validation's worst case of at least PPO's
    ``n_envs`` steps, so the run's limit never closes the meter of a candidate's vector env (the
    rest of the budget is never below that during a candidate's PPO)."""
    b, p = run.budget, run.plan
    return bool(b.layout.spread and p.candidate_budget == "each" and b.wall_s is None
                and run.ea_used - ea_start <= p.ea_steps
                and p.validation_one >= int(run.cfg["ppo"]["n_envs"] or run.cfg["ppo"]["traj_per_batch"]))


def _candidate_results(run: _Candidates, cands: list[Candidate], ea_start: int) -> Iterator[tuple[NetworkPolicy, float]]:
    """Each candidate's (policy, final validation), in candidate order, each one's rows already in the run's
    log and meter when it is yielded: as Ray tasks replayed in order when :func:`candidates_in_parallel`,
    else one after another on the run's budget."""
    if candidates_in_parallel(run, ea_start):
        from algorithms import hybrid_ray

        yield from hybrid_ray.run_candidates(run, cands, int(run.budget.layout.cores))
        return
    for c in cands:
        yield run.run(c)


def run_hybrid(task: Any, budget: Budget, seed: int, config: dict | None, log: RunLog) -> tuple[NetworkPolicy, list[dict]]:
    """Algorithm 3 on ``budget`` (module doc); returns the chosen policy and the candidates' rows. With
    checkpoints on (``log.checkpoint``), the state is offered at the EA phase's generation boundaries (by
    ``run_ea``, scoped) and after each candidate, and a restarted run resumes from the last one saved."""
    cfg = resolve_config(task, config)
    p = plan(task, cfg, int(budget.env_steps), int(budget.eval_every))  # before any compute
    pr = _progress(task, budget, seed, cfg, p, log)
    run = _Candidates(task, budget, int(seed), cfg, p, log, pr.spec, pr.ea_used, len(pr.cands),
                      validation_seeds(int(seed), int(cfg["validation_episodes"])), pr.rows, pr.val_rows, pr.finals)
    todo = pr.cands[pr.done:]
    for c, (policy, final_val) in zip(todo, _candidate_results(run, todo, pr.ea_start)):
        if final_val > pr.best_val:  # the choice sees validation returns only, never the harness's evaluation
            pr.best_val, pr.best_policy, pr.best_k = final_val, policy, c.index
        log.evaluate(pr.best_policy, curve="main", phase=f"after-candidate-{c.index}")
        pr.done += 1
        log.checkpoint.offer(lambda: {"candidates": pr})
    for r in run.rows:
        r["selected"] = r["candidate"] == pr.best_k
    log.extra("candidates", run.rows)
    log.extra("validation", run.val_rows)
    best_policy = pr.best_policy
    best_policy.meta.update({"method": "hybrid", "candidate": pr.best_k, "validation_return": pr.best_val})
    best_policy.extra_policies = run.finals  # saved as policy-candidate-<k>-niche-<id>.npz (filmstrips)
    return best_policy, run.rows


def train(task: Any, budget: Budget, seed: int, config: dict, log: RunLog) -> NetworkPolicy:
    """Hybrid EA -> PPO (algorithm 3) through the method contract: the candidate best on validation. With
    one torch thread and torch seeded by ``seed``, both restored afterwards (:func:`torch_scope`)."""
    with torch_scope(threads=1, seed=seed):
        return run_hybrid(task, budget, seed, config, log)[0]


def run_id_config(cfg: dict) -> dict:
    """``Method.run_id_config``: the resolved config with the embedded PPO config's ``backward`` dropped as
    :func:`algorithms.ppo.run_id_config` drops it (unless 'manual')."""
    return {**cfg, "ppo": ppo_mod.run_id_config(cfg["ppo"])}


METHOD = register(Method(name="hybrid", train=train, config_model=HybridConfig, run_id_config=run_id_config,
                         check_budget=check_budget,
                         description="thesis hybrid: EA, then PPO seeded from the best individuals of distinct "
                                     "niches after a value-only burn-in (algorithm 3); returns the candidate "
                                     "best on validation episodes",
                         version=COMPOSED_VERSION, checkpoints=True))
