"""The thesis evolutionary algorithm (algorithm 1, section 4.1) with dynamic niches.

Each generation: evaluate every individual (lockstep, :mod:`algorithms.population_eval`);
update the niches (:mod:`algorithms.niches`: assign new members, eq 2.10, merge,
split, grow); sort per niche; rank-linear replacement per niche; directional
crossover inside each niche and with random other niches (tournament selection);
weighted multi-parent crossover over the whole population (global tournament);
creep mutation with momentum (optionally SM-G-SUM safe) of everyone except each
niche's ``elitism`` best; offspring join the population (and a niche at the next
update). Every individual, survivors included, is re-evaluated each generation
on fresh episode seeds (``episode_seed(seed, generation, index)``), handed to the
workers longest expected episode first (the parent's last length; the order changes
no result, only how well the workers' batches stay full at the end of a generation).

Hard budget: the meter never passes ``budget.env_steps``. An individual's evaluation costs at
most ``horizon * episodes_per_eval`` steps; a generation is evaluated in rounds of as many
individuals as that worst case lets fit in what remains (:func:`evaluate_within_budget`, one
round when the whole generation fits), in order of the parent's last fitness, best first (so
the elites are re-evaluated first). When not every individual fits, that generation is the
last one: only its evaluated individuals are niched and recorded (``n_unevaluated`` counts the
rest), and the best of them is returned. No generation is bred once less than one worst case
remains; a budget below one worst case is refused before any compute.

Precision: the genomes and every operator are float64; the population's forward
pass runs in ``precision`` (float32 by default: half the weight bytes read per
individual and control step, the dominant cost beside the physics). The returned
policies carry it, so the harness's evaluation and saved policies act exactly as
the fitness evaluation did.

Choices where the thesis gives no number (config fields): momentum decay 0.9
and gain 0.1 (eq 2.5), |m| clipped just below sigma/10; each niche crosses with
``n_random_niches`` = 1 random other niche per generation (prob 0.6); a child's
momentum is the same convex combination of its parents' momenta; multi-parent
weights ``u_i / sum u``, ``u ~ U(0, 1)``; sigma constant by default
(``sigma_decay`` = 1); niche rules in :mod:`algorithms.niches`.

Dynamic population. Offspring do not replace parents: in a niche of n members
there are floor(n/2) crossover trials, each giving one child with
``p_crossover_niche``, while replacement kills rank r >= s (s =
``replacement_start``) with probability (r - s + 1)/(n - s), about (n - s + 1)/2
deaths. A niche therefore tends to n* = (s - 1)/(1 - p) (47.5 for s = 20, p = 0.6)
plus its share of between-niche and multi-parent children; the population is
about n* times the number of niches (so it grows from 128 while niches fill up
and shrinks as they merge) and never exceeds ``extinction_size`` (excess
offspring are dropped at random).
"""
from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from algorithms import operators as ops
from algorithms.base import Budget, BudgetError, Method, RunLog
from algorithms.ea_config import EAConfig
from algorithms.niches import NicheConfig, NicheSet, pairwise_distances
from algorithms.policies import NetworkPolicy, PolicySpec
from algorithms.population_eval import ChunkResult, PopulationEvaluator, episode_seed
from algorithms.population_ray import population_evaluator
from algorithms.registry import register

#: Bumped whenever the EA's numbers change for a given config (it is part of every run id); what each
#: version changed is in docs/HISTORY.md.
VERSION = "3"
#: Second word of the EA's seed sequence (``default_rng([seed, EA_STREAM])``): keeps its random stream
#: apart from any other consumer of the same run seed. Pinned: changing it changes every EA number.
EA_STREAM = 0xEA


def default_config(task: Any = None) -> dict:
    """Appendix B values (identical for all four thesis tasks) plus our documented choices
    (:class:`algorithms.ea_config.EAConfig`)."""
    return EAConfig.defaults_for(task)


# --- state and results ---------------------------------------------------------------

@dataclasses.dataclass
class EAState:
    """The population after a generation's evaluation and niche update."""

    spec: PolicySpec
    X: np.ndarray                  # (P, n_params) genomes
    M: np.ndarray                  # (P, n_params) mutation momenta
    fitness: np.ndarray            # (P,) mean episode return
    labels: np.ndarray             # (P,) niche id
    niches: NicheSet
    generation: int = 0
    observations: list[np.ndarray | None] | None = None  # last evaluation's inputs (safe mutation)
    parent: np.ndarray | None = None   # (P,) individual of the previous generation it came from (-1: none)
    lengths: np.ndarray | None = None  # (P,) env steps of each individual's last evaluation


@dataclasses.dataclass
class NicheSummary:
    """One niche for the hybrid: its rank by best fitness, and its best individuals."""

    niche_id: int
    rank: int
    size: int
    best_fitness: float
    mean_fitness: float
    elite_flats: np.ndarray      # (<= elitism, n_params), best first
    elite_fitness: np.ndarray


@dataclasses.dataclass
class EAResult:
    policy: NetworkPolicy
    niches: list[NicheSummary]
    state: EAState
    generations: int


def niche_elites(state: EAState, k: int | None = None, elitism: int = 4) -> list[NicheSummary]:
    """The ``k`` best niches (all if None) by best fitness, each with its ``elitism`` best genomes."""
    out = []
    for nid in np.unique(state.labels):
        idx = np.flatnonzero(state.labels == nid)
        idx = idx[np.argsort(-state.fitness[idx], kind="stable")]
        out.append(NicheSummary(int(nid), -1, int(idx.size), float(state.fitness[idx[0]]),
                                float(state.fitness[idx].mean()), state.X[idx[:elitism]].copy(),
                                state.fitness[idx[:elitism]].copy()))
    out.sort(key=lambda s: (-s.best_fitness, s.niche_id))
    for r, s in enumerate(out):
        s.rank = r
    return out if k is None else out[:k]


def best_policy(state: EAState) -> NetworkPolicy:
    i = int(np.argmax(state.fitness))
    return NetworkPolicy(state.spec, state.X[i], meta={"fitness": float(state.fitness[i]),
                                                       "niche_id": int(state.labels[i]),
                                                       "generation": state.generation})


# --- config ----------------------------------------------------------------------------

def resolve_config(task: Any, config: dict | None) -> dict:
    """Defaults with ``config`` on top; unknown keys, bad values and a task without a Body are refused."""
    return EAConfig.resolve(task, config)


def policy_spec(task: Any, cfg: dict) -> PolicySpec:
    layers = task.layers or (task.obs_dim, *cfg["hidden"], task.act_dim)
    return PolicySpec.make(layers, cfg["policy"], int(cfg["rnn_units"]), cfg["precision"])


def niche_config(cfg: dict) -> NicheConfig:
    return NicheConfig(max_niches=int(cfg["max_niches"]), r_merge=float(cfg["r_merge"]),
                       r_niche=float(cfg["r_niche"]), split_size=int(cfg["split_size"]),
                       split_merge_factor=float(cfg["split_merge_factor"]),
                       radius_growth=float(cfg["radius_growth"]), merge_scale=float(cfg["merge_scale"]))


def current_sigma(cfg: dict, generation: int) -> float:
    """Creep-mutation std used when breeding from ``generation``: ``max(sigma decay^g, sigma_min)``."""
    return max(float(cfg["sigma"]) * float(cfg["sigma_decay"]) ** generation, float(cfg["sigma_min"]))


# --- breeding --------------------------------------------------------------------------

@dataclasses.dataclass
class Offspring:
    """The next population before evaluation; ``origin[i]`` = old index for survivors, -1 for children."""

    X: np.ndarray
    M: np.ndarray
    labels: np.ndarray
    origin: np.ndarray
    parent: np.ndarray          # first parent (children) or self (survivors), old indices
    changed: np.ndarray         # genome differs from last generation's (children, mutated survivors)
    counts: dict[str, int]


@dataclasses.dataclass
class _Children:
    """Children bred in one generation, in the order they were made (genome, momentum, first parent)."""

    x: list[np.ndarray] = dataclasses.field(default_factory=list)
    m: list[np.ndarray] = dataclasses.field(default_factory=list)
    parent: list[int] = dataclasses.field(default_factory=list)

    def add(self, x: np.ndarray, m: np.ndarray, first_parent: int) -> None:
        self.x.append(x)
        self.m.append(m)
        self.parent.append(first_parent)


def _replace_in_niches(f: np.ndarray, labels: np.ndarray, cfg: dict,
                       rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, dict[int, np.ndarray]]:
    """Rank-linear replacement per niche: (killed mask, survivors, niche id -> survivors best first)."""
    killed = np.zeros(len(f), dtype=bool)
    for nid in np.unique(labels):
        idx = np.flatnonzero(labels == nid)
        killed[idx] = ops.replacement_kills(f[idx], int(cfg["replacement_start"]), rng)
    alive = np.flatnonzero(~killed)
    groups: dict[int, np.ndarray] = {}
    for nid in np.unique(labels[alive]):
        idx = alive[labels[alive] == nid]
        groups[int(nid)] = idx[np.argsort(-f[idx], kind="stable")]
    return killed, alive, groups


def _cross_within_niches(state: EAState, groups: dict[int, np.ndarray], cfg: dict, rng: np.random.Generator,
                         kids: _Children) -> int:
    """Directional crossover inside each niche (eq 2.2): floor(n/2) trials with ``p_crossover_niche``."""
    X, M, f = state.X, state.M, state.fitness
    p_tour = float(cfg["p_tour"])
    made = 0
    for idx in groups.values():
        if idx.size < 2:
            continue
        for _ in range(idx.size // 2):
            if rng.uniform() >= cfg["p_crossover_niche"]:
                continue
            i = ops.tournament_select(f[idx], cfg["tournament_niche"], p_tour, rng)
            j = ops.tournament_select(f[idx], cfg["tournament_niche"], p_tour, rng, exclude=[i])
            a, b = int(idx[i]), int(idx[j])
            kids.add(*ops.directional_crossover(X[a], X[b], rng, M[a], M[b])[:2], a)
            made += 1
    return made


def _cross_between_niches(state: EAState, groups: dict[int, np.ndarray], cfg: dict, rng: np.random.Generator,
                          kids: _Children) -> int:
    """Directional crossover of each niche with ``n_random_niches`` random other niches (tournament in each)."""
    X, M, f = state.X, state.M, state.fitness
    p_tour = float(cfg["p_tour"])

    def pick(idx: np.ndarray) -> int:
        return int(idx[ops.tournament_select(f[idx], cfg["tournament_niche"], p_tour, rng)])

    ids = list(groups)
    if len(ids) <= 1 or cfg["n_random_niches"] <= 0:
        return 0
    made = 0
    for nid in ids:
        others = [o for o in ids if o != nid]
        chosen = rng.choice(len(others), size=min(int(cfg["n_random_niches"]), len(others)), replace=False)
        for c in chosen:
            if rng.uniform() >= cfg["p_crossover_between"]:
                continue
            a = pick(groups[nid])
            b = pick(groups[others[int(c)]])
            kids.add(*ops.directional_crossover(X[a], X[b], rng, M[a], M[b])[:2], a)
            made += 1
    return made


def _cross_global(state: EAState, alive: np.ndarray, cfg: dict, rng: np.random.Generator, kids: _Children) -> int:
    """Weighted multi-parent crossover over the whole population (eq 2.3), parents by global tournament."""
    X, M, f = state.X, state.M, state.fitness
    p_tour = float(cfg["p_tour"])
    n_global = int(rng.binomial(alive.size, cfg["p_crossover_global"]))
    k_par = min(int(cfg["n_parents"]), alive.size)
    for _ in range(n_global):
        chosen: list[int] = []
        for _ in range(k_par):
            chosen.append(ops.tournament_select(f[alive], cfg["tournament_global"], p_tour, rng, exclude=chosen))
        par = alive[chosen]
        alpha = ops.simplex_weights(k_par, rng)
        kids.add(ops.multi_parent_crossover(X[par], alpha), alpha @ M[par], int(par[0]))
    return n_global


def _kids_kept(n_kids: int, n_alive: int, cfg: dict, rng: np.random.Generator) -> np.ndarray:
    """Population cap: indices of the children kept, random ones dropped beyond ``extinction_size``."""
    room = int(cfg["extinction_size"]) - n_alive
    if n_kids > room:
        return np.sort(rng.choice(n_kids, size=max(room, 0), replace=False))
    return np.arange(n_kids)


def _next_population(state: EAState, alive: np.ndarray, kids: _Children, keep_kids: np.ndarray) -> Offspring:
    """Survivors then kept children (not yet mutated): genomes, momenta, niche labels (-1: none yet), origins."""
    X, M, labels = state.X, state.M, state.labels
    n_par = state.spec.n_params
    newX = np.concatenate([X[alive], np.asarray(kids.x).reshape(-1, n_par)[keep_kids]])
    newM = np.concatenate([M[alive], np.asarray(kids.m).reshape(-1, n_par)[keep_kids]])
    origin = np.concatenate([alive, -np.ones(keep_kids.size, dtype=np.int64)])
    parent = np.concatenate([alive, np.asarray(kids.parent, dtype=np.int64).reshape(-1)[keep_kids]])
    new_labels = np.concatenate([labels[alive], -np.ones(keep_kids.size, dtype=np.int64)])
    return Offspring(newX, newM, new_labels, origin, parent, origin < 0, {})


def _mutate(state: EAState, groups: dict[int, np.ndarray], off: Offspring, cfg: dict,
            rng: np.random.Generator) -> int:
    """Creep mutation with momentum (eqs 2.4, 2.5) in place, never on a niche's ``elitism`` best; returns
    how many rows changed (and marks them in ``off.changed``)."""
    elite = np.zeros(len(state.X), dtype=bool)
    for idx in groups.values():
        elite[idx[:int(cfg["elitism"])]] = True
    sigma = current_sigma(cfg, state.generation)
    m_max = ops.momentum_bound(sigma, float(cfg["momentum_max_frac"]))
    n_mut = 0
    for row in range(len(off.X)):
        if off.origin[row] >= 0 and elite[off.origin[row]]:
            continue
        s = None
        if cfg["safe_mutation"] and state.observations is not None:
            obs = state.observations[off.parent[row]]
            if obs is not None and len(obs):
                s = ops.sm_g_sum_sensitivity(state.spec, off.X[row], obs, float(cfg["sm_floor"]))
        off.X[row], off.M[row], mask = ops.creep_mutation(
            off.X[row], off.M[row], rng, p_mutation=float(cfg["p_mutation"]), sigma=sigma,
            decay=float(cfg["momentum_decay"]), gain=float(cfg["momentum_gain"]), m_max=m_max, sensitivity=s)
        n_mut += bool(mask.any())
        off.changed[row] |= bool(mask.any())
    return n_mut


def breed(state: EAState, cfg: dict, rng: np.random.Generator) -> Offspring:
    """Replacement, crossovers and mutation of algorithm 1 on an evaluated, niched population.

    The steps draw from ``rng`` in this order (it fixes the numbers): replacement, crossover inside
    niches, between niches, multi-parent, the population cap, mutation.
    """
    killed, alive, groups = _replace_in_niches(state.fitness, state.labels, cfg, rng)
    kids = _Children()
    counts = {"killed": int(killed.sum()),
              "cross_niche": _cross_within_niches(state, groups, cfg, rng, kids),
              "cross_between": _cross_between_niches(state, groups, cfg, rng, kids),
              "cross_global": _cross_global(state, alive, cfg, rng, kids)}
    keep_kids = _kids_kept(len(kids.x), alive.size, cfg, rng)
    counts["dropped"] = int(len(kids.x) - keep_kids.size)
    off = _next_population(state, alive, kids, keep_kids)
    counts["mutated"] = _mutate(state, groups, off, cfg, rng)
    counts["children"] = int(keep_kids.size)
    off.counts.update(counts)
    return off


# --- records ---------------------------------------------------------------------------

def niche_rows(state: EAState, env_steps: int) -> list[dict]:
    ids = state.niches.ids()
    cents = state.niches.centres(ids)
    d = pairwise_distances(cents, cents)
    np.fill_diagonal(d, np.nan)
    rows = []
    for k, nid in enumerate(ids):
        f = state.fitness[state.labels == nid]
        others = d[k][~np.isnan(d[k])]
        rows.append({"generation": state.generation, "env_steps": int(env_steps), "niche_id": int(nid),
                     "size": int(f.size), "best": float(f.max()), "mean": float(f.mean()), "std": float(f.std()),
                     "mean_dist_to_others": float(others.mean()) if others.size else float("nan"),
                     "min_dist_to_others": float(others.min()) if others.size else float("nan")})
    return rows


# --- the loop --------------------------------------------------------------------------

def _fitness_from(returns: np.ndarray, episodes: int) -> np.ndarray:
    f = np.asarray(returns, dtype=np.float64) / episodes
    bad = ~np.isfinite(f)
    if bad.any():  # a diverged simulation ranks last
        f[bad] = (f[~bad].min() - 1.0) if (~bad).any() else -1.0
    return f


def evaluate_within_budget(evaluator: PopulationEvaluator, flats: np.ndarray, seeds: np.ndarray,
                           order: np.ndarray, worst: int, budget: Budget, record: tuple[int, int] | None = None,
                           priority: np.ndarray | None = None) -> tuple[np.ndarray, Any]:
    """Evaluate rows of ``flats`` in ``order`` while their worst case (``worst`` steps each) fits the budget.

    Rounds: take the next ``budget.remaining // worst`` rows of ``order`` and evaluate them (one call,
    metered); repeat until every row is done or not one more fits. Returns the evaluated rows (a
    prefix of ``order``) and their :class:`~algorithms.population_eval.ChunkResult` in that order.
    The meter never passes ``budget.env_steps``, and which rows run depends only on the (deterministic)
    episode lengths, never on the worker count. When the whole population fits, it is a single call.
    """
    done: list[np.ndarray] = []
    parts = []
    pos = 0
    while pos < len(order):
        n_fit = budget.remaining // worst
        if n_fit == 0:
            break
        rows = order[pos:pos + n_fit]
        res = evaluator.evaluate(flats[rows], seeds[rows], record, None if priority is None else priority[rows])
        budget.meter.add(int(res.lengths.sum()))
        done.append(rows)
        parts.append(res)
        pos += len(rows)
    rows = np.concatenate(done) if done else np.zeros(0, dtype=np.int64)
    if len(parts) == 1:
        return rows, parts[0]
    obs = None if record is None else [o for r in parts for o in r.observations]
    return rows, ChunkResult(np.concatenate([r.returns for r in parts]) if parts else np.zeros(0),
                             np.concatenate([r.lengths for r in parts]) if parts else np.zeros(0, dtype=np.int64),
                             obs, float(sum(r.cpu_s for r in parts)))


def _evaluation_totals(saved: dict | None) -> tuple[float, int, int]:
    """The population evaluation's seconds, calls and individuals before a resumed run's restart (0 for a
    new run, or a checkpoint from before calls and individuals were counted)."""
    if saved is None:
        return 0.0, 0, 0
    return float(saved["eval_s"]), int(saved.get("eval_calls", 0)), int(saved.get("eval_rows", 0))


def _refuse_below_one_evaluation(task: Any, env_steps: int, remaining: int, worst: int, episodes: int) -> None:
    """``BudgetError`` if ``remaining`` steps cannot pay for one individual's worst-case evaluation."""
    if remaining < worst:
        raise BudgetError(f"ea: budget 'env_steps'={env_steps} leaves {remaining} steps, fewer than one "
                          f"individual's evaluation can take (horizon {task.horizon} x episodes_per_eval "
                          f"{episodes} = {worst})")


def check_budget(task: Any, config: dict, budget: Any) -> None:
    """``Method.check_budget``: refuse, before any compute, a budget below one individual's worst-case
    evaluation (the same test ``run_ea`` makes)."""
    episodes = int(resolve_config(task, config)["episodes_per_eval"])
    n = int(budget["env_steps"])
    _refuse_below_one_evaluation(task, n, n, int(task.horizon) * episodes, episodes)


@dataclasses.dataclass
class _Evaluation:
    """One generation's evaluation, per individual of the population it was made for."""

    fitness: np.ndarray                      # (P,) mean episode return (kept or measured)
    lengths: np.ndarray                      # (P,) env steps of each individual's last evaluation
    observations: list | None                # recorded inputs for safe mutation, or None
    result: ChunkResult                      # what the evaluator returned, in evaluation order
    evaluated: np.ndarray                    # individuals evaluated now
    kept: np.ndarray                         # unchanged survivors that kept their fitness (reevaluate off)
    skipped: int                             # individuals the budget had no room for

    def live(self) -> np.ndarray:
        """Individuals that go on when some were skipped: the evaluated and the kept, in population order."""
        return np.sort(np.concatenate([self.kept, self.evaluated]))


def _episode_seeds(seed: int, generation: int, todo: np.ndarray, episodes: int) -> np.ndarray:
    """(len(todo), episodes) fresh episode seeds of ``todo`` in ``generation``."""
    seeds = np.array([[episode_seed(seed, generation, i, e) for e in range(episodes)] for i in todo], dtype=np.int64)
    return seeds.reshape(len(todo), episodes)


def _evaluate_generation(evaluator: PopulationEvaluator, X: np.ndarray, prev: EAState | None, off: Offspring | None,
                         g: int, seed: int, cfg: dict, worst: int, budget: Budget,
                         record: tuple[int, int] | None) -> _Evaluation:
    """Evaluate population ``X`` (bred from ``prev`` as ``off``; both None in generation 0) within the budget,
    in order of the parent's fitness, best first; unchanged survivors keep their fitness without
    ``reevaluate``."""
    episodes = int(cfg["episodes_per_eval"])
    todo = np.arange(len(X)) if off is None or cfg["reevaluate"] else np.flatnonzero(off.changed)
    seeds = _episode_seeds(seed, g, todo, episodes)
    first = np.arange(len(todo)) if off is None else np.argsort(-prev.fitness[off.parent[todo]], kind="stable")
    # longest expected episodes first (the parent's last length; the hand-out order, not the results)
    priority = None if off is None else prev.lengths[off.parent[todo]]
    rows, res = evaluate_within_budget(evaluator, X[todo], seeds, first, worst, budget, record, priority)
    fitness = np.empty(len(X))
    observations = [None] * len(X) if record is not None else None
    lengths = np.zeros(len(X), dtype=np.int64)
    keep = np.zeros(0, dtype=np.int64)
    if off is not None and not cfg["reevaluate"]:  # unchanged survivors keep their fitness
        keep = np.flatnonzero(~off.changed)
        fitness[keep] = prev.fitness[off.origin[keep]]
        if observations is not None:
            for i in keep:
                observations[i] = prev.observations[off.origin[i]]
    evaluated = todo[rows]
    fitness[evaluated] = _fitness_from(res.returns, episodes)
    lengths[evaluated] = res.lengths
    if len(keep):
        lengths[keep] = prev.lengths[off.origin[keep]]
    if observations is not None:
        for j, i in enumerate(evaluated):
            observations[i] = res.observations[j]
    return _Evaluation(fitness, lengths, observations, res, evaluated, keep, len(todo) - len(rows))


def _log_generation(log: RunLog, state: EAState, ev: _Evaluation, counts: dict[str, int],
                    niche_counts: dict[str, int], cfg: dict, budget: Budget) -> None:
    """The generation's scalars, its niche table rows, and the harness evaluation of its best."""
    episodes = int(cfg["episodes_per_eval"])
    fitness, res, n_eval = state.fitness, ev.result, len(ev.evaluated)
    log.scalars(generation=state.generation, population=len(state.X), n_niches=len(state.niches.niches),
                best=float(fitness.max()), mean_fitness=float(fitness.mean()), median_fitness=float(np.median(fitness)),
                evaluated=n_eval, n_unevaluated=ev.skipped,
                mean_length=float(res.lengths.mean() / episodes) if n_eval else 0.0,
                sigma=current_sigma(cfg, state.generation), eval_steps=int(res.lengths.sum()),
                **{f"n_{k}": v for k, v in {**counts, **niche_counts}.items()})
    log.extra("niches", niche_rows(state, budget.meter.count))
    log.maybe_evaluate(best_policy(state), generation=state.generation)


def _is_last_generation(ev: _Evaluation, budget: Budget, worst: int, cfg: dict, g: int) -> bool:
    """The budget's last generation (some skipped, spent, or no room for one more worst case) or
    ``max_generations`` reached."""
    return bool(ev.skipped or budget.spent() or budget.remaining < worst
                or (cfg["max_generations"] is not None and g + 1 >= int(cfg["max_generations"])))


#: what a checkpoint of :func:`run_ea` holds between generations: the next generation's genomes, momenta,
#: niche labels and breeding counts, the offspring record, the last evaluated state, the niche set, the
#: generator and the generation counter (pickled together, so ``state.niches is niches`` survives)
_LOOP_STATE = ("X", "M", "labels", "counts", "off", "state", "niches", "rng", "g")


def run_ea(task: Any, budget: Budget, seed: int, config: dict | None, log: RunLog) -> EAResult:
    """Algorithm 1 until the budget is spent (or ``max_generations``); see the module doc."""
    cfg = resolve_config(task, config)  # refuses a task without a Body
    body = task.body()
    spec = policy_spec(task, cfg)
    rng = np.random.default_rng([int(seed), EA_STREAM])
    episodes = int(cfg["episodes_per_eval"])
    worst = int(task.horizon) * episodes  # an individual's most expensive evaluation
    _refuse_below_one_evaluation(task, budget.env_steps, budget.remaining, worst, episodes)
    record = None
    if cfg["safe_mutation"]:
        record = (int(cfg["sm_samples"]), 1 if spec.recurrent else int(cfg["sm_stride"]))
    niches = NicheSet(niche_config(cfg))
    X = spec.xavier(rng, int(cfg["population"]))
    M = np.zeros_like(X)
    labels = np.full(len(X), -1, dtype=np.int64)
    counts: dict[str, int] = {}
    off: Offspring | None = None
    state: EAState | None = None
    g = 0
    saved = log.checkpoint.restore()   # a resumed run continues at the generation its checkpoint saved
    if saved is not None:
        X, M, labels, counts, off, state, niches, rng, g = (saved[k] for k in _LOOP_STATE)
    eval_s, eval_calls, eval_rows = _evaluation_totals(saved)
    with population_evaluator(budget.layout, body, spec, task.horizon, cfg["workers"],
                              int(cfg["lockstep_batch"])) as evaluator:
        while True:
            ev = _evaluate_generation(evaluator, X, state, off, g, seed, cfg, worst, budget, record)
            fitness, lengths, observations = ev.fitness, ev.lengths, ev.observations
            if ev.skipped:  # the budget's last generation: only the evaluated individuals go on
                live = ev.live()
                if live.size == 0:
                    g -= 1
                    break  # not one more evaluation fits: the last full generation stands
                X, M, labels, fitness, lengths = X[live], M[live], labels[live], fitness[live], lengths[live]
                if observations is not None:
                    observations = [observations[i] for i in live]
            if g == 0:
                labels, niche_counts = niches.initial(X, fitness)
            else:
                labels, niche_counts = niches.update(X, fitness, labels, rng)
            state = EAState(spec, X, M, fitness, labels, niches, g, observations, lengths=lengths)
            _log_generation(log, state, ev, counts, niche_counts, cfg, budget)
            if _is_last_generation(ev, budget, worst, cfg, g):
                break
            off = breed(state, cfg, rng)
            X, M, labels, counts = off.X, off.M, off.labels, off.counts
            g += 1
            log.checkpoint.offer(lambda: {"X": X, "M": M, "labels": labels, "counts": counts, "off": off,
                                          "state": state, "niches": niches, "rng": rng, "g": g,
                                          "eval_s": eval_s + evaluator.seconds,
                                          "eval_calls": eval_calls + evaluator.calls,
                                          "eval_rows": eval_rows + evaluator.rows})
        # the run's parallel part, for the cluster planner (bench.run.cluster): provenance.json "method"
        # (its seconds, and its calls: each is one round trip to the actors of a spread run)
        log.meta.update(population_eval_s=round(eval_s + evaluator.seconds, 3),
                        population_eval_calls=eval_calls + evaluator.calls,
                        population_eval_rows=eval_rows + evaluator.rows, generations=g + 1)
    return EAResult(best_policy(state), niche_elites(state, elitism=int(cfg["elitism"])), state, g + 1)


def train(task: Any, budget: Budget, seed: int, config: dict, log: RunLog) -> NetworkPolicy:
    """The registry's train contract: the best individual of the last generation.

    The best individual of each of the 5 best niches rides along as
    ``policy.extra_policies`` (saved as ``policy-niche-<id>.npz``, for per-niche gait filmstrips).
    """
    res = run_ea(task, budget, seed, config, log)
    res.policy.extra_policies = {f"niche-{n.niche_id}": NetworkPolicy(res.state.spec, n.elite_flats[0])
                                 for n in res.niches[:5]}
    return res.policy


METHOD = register(Method(name="ea", checkpoints=True, train=train, config_model=EAConfig,
                         check_budget=check_budget,
                         description="thesis EA: dynamic niches, directional/multi-parent crossover, "
                                     "creep mutation with momentum (algorithm 1)",
                         version=VERSION))
