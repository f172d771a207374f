"""What a matrix costs on a cluster of ``nodes`` x ``cores_per_node`` cores, runs spread over cores.

The single-slot time of a run is its budget over the committed rate table's rate (bench.run.plan).
How far a run can be spread comes from :data:`SPREADS` (what the harness parallelises inside a run
today) and from measured numbers in ``bench/experiments/layout.json`` (``locobench perf layout``):

* the serial part: the share of an EA run's wall time outside its population evaluation (breeding,
  niches, the harness's evaluations), the share of a PPO run's time in its learner;
* the cost of one synchronisation (one population evaluation of the EA, one rollout batch of PPO):
  the measured fixed cost of such a call on actors (episodes of one step: hand-out, round trips,
  gather) plus the bytes moved (genomes out, returns back; weights out, trajectories back) over the
  measured object-store bandwidth. An EA run synchronises once per generation and, in the budget's
  last generations, once per round of :func:`algorithms.ea.evaluate_within_budget` (:func:`tail_calls`);
* what stays serial besides: the batches at the end of a PPO run that the budget no longer surely pays
  for (the last ``traj_per_batch x horizon`` steps are collected locally), and the actors' start;
* the most cores a run can use: the EA's population / lockstep batch, PPO's trajectories per batch.

A run on ``c`` cores then takes ``serial + parallel / min(c, cap) + syncs x (sync_s + c x
sync_per_core_s) + start_s`` (``c`` = 1: the single-slot time, no synchronisation; what goes out, the
genomes or the weights, goes to every actor). ``locobench perf cluster`` checks this formula against
a spread run on simulated nodes, with its terms measured from the same run on one core
(:func:`model_from_run`). The hybrid's EA phase spreads like the EA; its candidates,
independent after the hand-off, run side by side as parallel tasks ('each' budgets), each as a PPO
run (:class:`HybridModel`). Methods whose runs are not
spread (SB3, plugins, and any part :data:`SPREADS` does not list) take their single-slot time
whatever the cores.

The matrix is then scheduled as malleable jobs: for a target finish time ``M`` each run gets the
fewest cores that finish it by ``M``; runs are started longest first as cores free up (list
scheduling), and the smallest ``M`` whose schedule finishes by ``M`` is the estimate. The floor is
the longest run at its most cores: no cluster finishes before it.
"""
from __future__ import annotations

import dataclasses
import heapq
import math
import json
from pathlib import Path
from typing import Any

from bench.run.plan import RateTable, RateTableError, fmt_duration

LAYOUT = Path(__file__).resolve().parents[1] / "experiments" / "layout.json"

#: the parts of a run the harness spreads over a run's cores today, per method
SPREADS: dict[str, tuple[str, ...]] = {"ea": ("population evaluation",),
                                       "hybrid": ("EA phase", "candidates as parallel tasks ('each' budgets)",
                                                  "each candidate's rollouts"),
                                       "ppo": ("whole-trajectory rollouts",)}
#: parts that would move the floor once spread (named in the plan when they are the critical path)
NOT_YET: dict[str, str] = {"ea": "more actors than population / lockstep_batch (each with fewer lockstep slots), "
                                 "or a larger population: the cap assumes every actor keeps a full lockstep batch",
                           "ppo": "nothing more: the learner is serial (a faster learner, or fewer iterations)",
                           "hybrid": "its EA phase's cap (population / lockstep_batch actors, as the EA's) and each "
                                     "candidate's serial learner; more EA actors with fewer slots each, or a faster "
                                     "learner",
                           "sb3_ppo": "nothing within its config: RL Zoo's n_envs 1 steps one env in one process; "
                                      "more envs (n_envs > 1 in SubprocVecEnv) would be another run (its batch "
                                      "changes) and leave SB3's learner serial; or a smaller sb3_ppo budget "
                                      "(method_scale, as sb3_sac has)",
                           "sb3_sac": "nothing: SAC updates after every step (serial by design)",
                           "sb3_td3": "nothing: TD3 updates after every step (serial by design)"}


@dataclasses.dataclass(frozen=True)
class LayoutTable:
    """Measured numbers of intra-run parallelism (module doc); ``source`` says how they were measured."""

    ea_serial_share: dict[str, float]
    ea_steps_per_generation: dict[str, float]
    ea_population: dict[str, float]
    ppo_learner_share: dict[str, float]
    rtt_s: float
    bandwidth_bytes_s: float
    actor_start_s: float
    ea_call_s: float     # one population evaluation's fixed cost on actors
    ppo_call_s: float    # one rollout batch's fixed cost on actors
    source: str = ""
    machine: dict = dataclasses.field(default_factory=dict)
    cluster_source: str = ""   # how the cluster's numbers were measured, when apart from the rest


def load_layout(path: str | Path = LAYOUT) -> LayoutTable:
    path = Path(path)
    try:
        d = json.loads(path.read_text())
        return LayoutTable(ea_serial_share=dict(d["ea_serial_share"]),
                           ea_steps_per_generation=dict(d["ea_steps_per_generation"]),
                           ea_population=dict(d["ea_population"]),
                           ppo_learner_share=dict(d["ppo_learner_share"]), rtt_s=float(d["rtt_s"]),
                           bandwidth_bytes_s=float(d["bandwidth_bytes_s"]), actor_start_s=float(d["actor_start_s"]),
                           ea_call_s=float(d["ea_call_s"]), ppo_call_s=float(d["ppo_call_s"]),
                           source=str(d.get("source", "")), machine=dict(d.get("machine", {})),
                           cluster_source=str(d.get("cluster_source", "")))
    except FileNotFoundError:
        raise RateTableError(f"no layout table at {path}: measure one with `locobench perf layout`") from None
    except (ValueError, KeyError, TypeError) as e:
        raise RateTableError(f"layout table {path} is unreadable ({type(e).__name__}: {e}); measure it again "
                             "with `locobench perf layout`") from None


@dataclasses.dataclass(frozen=True)
class RunModel:
    """One run's time on ``c`` cores (c > 1): ``serial + parallel / min(c, cap) + syncs * (sync_s + c *
    sync_per_core_s) + start_s``."""

    run_id: str
    task: str
    label: str
    method: str
    single_s: float     # on one slot of the measuring machine
    serial_s: float
    cap: int            # the most cores its spread part can use
    syncs: float        # synchronisations of a spread run (generations, iterations)
    sync_s: float       # seconds per synchronisation: its fixed cost and what comes back
    start_s: float = 0.0   # once per spread run: its actors' start
    sync_per_core_s: float = 0.0   # and per actor: what goes out to each (genomes, weights)

    def seconds(self, cores: int) -> float:
        c = max(1, min(int(cores), self.cap))
        if c == 1 or self.cap == 1:
            return self.single_s
        return (self.serial_s + (self.single_s - self.serial_s) / c + self.syncs * self.sync_at(c)
                + self.start_s)

    def sync_at(self, c: int) -> float:
        """One synchronisation's seconds with ``c`` actors."""
        return self.sync_s + c * self.sync_per_core_s

    @property
    def floor_s(self) -> float:
        return min(self.seconds(self.cap), self.single_s)

    def cores_for(self, target_s: float) -> int | None:
        """The fewest cores that finish this run by ``target_s`` (None: not even at its cap)."""
        if self.single_s <= target_s:
            return 1
        lo, hi = 2, self.cap
        if hi < 2 or self.seconds(hi) > target_s:
            return None
        while lo < hi:
            mid = (lo + hi) // 2
            if self.seconds(mid) <= target_s:
                hi = mid
            else:
                lo = mid + 1
        return lo


def _ppo_sync(task: Any, per_iter: float, lay: LayoutTable) -> tuple[float, float]:
    """One PPO iteration on actors: (the call's fixed cost and the batch's ``per_iter`` rows back, the
    weights out to each actor)."""
    # rows back: obs, action, reward, flags as float64 (the next obs only at episode ends:
    # algorithms.ppo_rollout_ray.pack_rows)
    row = (int(task.obs_dim) + int(task.act_dim) + 3) * 8
    return lay.ppo_call_s + per_iter * row / lay.bandwidth_bytes_s, 8.0 * _n_params(task.name) / lay.bandwidth_bytes_s


def _ppo_model(base: dict, task: Any, cfg: dict, steps: int, seconds: float, lay: LayoutTable) -> RunModel:
    """A thesis PPO run: its rollouts over up to ``traj_per_batch`` actors (:data:`SPREADS`), the learner
    serial (its measured share) and so are the last ``traj_per_batch x horizon`` steps (collected locally);
    one synchronisation per spread iteration: ``max_iterations`` or, if fewer, the iterations the budget
    pays for with episodes of the mean length the EA measured on the task (early, near-random policies),
    or at the horizon where that is not measured. At appendix-B budgets (``max_iterations x traj_per_batch
    x horizon``) that is ``max_iterations``. Reference tasks and unmeasured ones stay serial."""
    share = lay.ppo_learner_share.get(base["task"])
    if share is None or getattr(task, "kind", None) != "thesis":
        return RunModel(**base, serial_s=seconds, cap=1, syncs=0, sync_s=0.0)
    cap = max(1, int(cfg.get("traj_per_batch", 32)))
    # episodes of the EA's measured mean length (near-random policies: a short budget) or at the horizon
    per_gen, pop = lay.ea_steps_per_generation.get(base["task"]), lay.ea_population.get(base["task"])
    length = per_gen / pop if per_gen and pop else max(1, int(task.horizon))
    iterations = min(float(cfg.get("max_iterations") or math.inf), steps / (cap * length))
    local = min(1.0, cap * max(1, int(task.horizon)) / max(1, steps))   # share of the steps collected locally
    serial = seconds * (share + (1.0 - share) * local)
    back, out = _ppo_sync(task, steps / max(1.0, iterations), lay)
    return RunModel(**base, serial_s=serial, cap=cap, syncs=iterations * (1.0 - local), sync_s=back,
                    sync_per_core_s=out, start_s=lay.actor_start_s)


def model_run(spec: Any, rates: RateTable, lay: LayoutTable) -> RunModel | None:
    """The :class:`RunModel` of one ``bench.run.runner.RunSpec`` (None when the rate table has no rate)."""
    from tasks.registry import get_task

    rate = rates.rate(spec.task, spec.label, spec.method)
    if not rate:
        return None
    steps = int(spec.budget["env_steps"])
    single = steps / rate
    base = dict(run_id=spec.run_id, task=spec.task, label=spec.label, method=spec.method, single_s=single)
    cfg = spec.config
    if spec.method == "ea":
        return _ea_model(base, spec.task, cfg, steps, single, lay)
    if spec.method == "hybrid":
        return _hybrid_model(base, spec, get_task(spec.task), cfg, steps, single, rates, lay)
    if spec.method == "ppo":
        return _ppo_model(base, get_task(spec.task), cfg, steps, single, lay)
    return RunModel(**base, serial_s=single, cap=1, syncs=0, sync_s=0.0)


def _ea_model(base: dict, task: str, cfg: dict, steps: int, seconds: float, lay: LayoutTable) -> RunModel:
    share = lay.ea_serial_share.get(task)
    per_gen, pop = lay.ea_steps_per_generation.get(task), lay.ea_population.get(task)
    if share is None or per_gen is None or pop is None:
        return RunModel(**base, serial_s=seconds, cap=1, syncs=0, sync_s=0.0)
    gens = steps / per_gen
    cap = max(1, int(pop // max(1, int(cfg.get("lockstep_batch", 48)))))
    worst = _horizon(task) * int(cfg.get("episodes_per_eval", 1))
    syncs = gens + tail_calls(int(pop), worst, per_gen / pop)
    # results back once; the genomes go to every actor's node
    return RunModel(**base, serial_s=share * seconds, cap=cap, syncs=syncs,
                    sync_s=lay.ea_call_s + pop * 16 / lay.bandwidth_bytes_s,
                    sync_per_core_s=pop * 8.0 * _n_params(task) / lay.bandwidth_bytes_s, start_s=lay.actor_start_s)


def tail_calls(population: int, worst: int, mean_steps: float) -> int:
    """Extra population evaluations at the end of an EA budget: once the budget left is below
    ``population x worst`` (the worst case of a whole generation), :func:`algorithms.ea.evaluate_within_budget`
    evaluates as many individuals as surely fit, again and again, each round one call; an individual
    takes ``mean_steps`` on average. The rounds until not one more fits."""
    left, calls = float(population) * worst, 0
    mean = max(1.0, float(mean_steps))
    while left >= worst and calls < 100_000:
        left -= (left // worst) * mean
        calls += 1
    return calls


def _horizon(task: str) -> int:
    from tasks.registry import get_task

    return int(get_task(task).horizon)


def _n_params(task: str) -> int:
    from tasks.registry import get_task

    layers = getattr(get_task(task), "layers", None) or (1, 1)
    return sum(a * b + b for a, b in zip(layers[:-1], layers[1:]))


@dataclasses.dataclass(frozen=True)
class HybridModel(RunModel):
    """A hybrid run on ``c`` cores: the EA phase as an EA run (``ea_serial_s + ea_parallel_s / min(c,
    ea_cap) + syncs x sync_at(...) + start_s``), then its ``k`` candidate tasks, ``min(c, k)`` at a time, so
    ``ceil(k / min(c, k))`` waves, each task a PPO run (``candidate``) with its rollouts over its share of
    the cores besides the tasks' own (:func:`algorithms.hybrid_ray.rollout_share`); ``k`` = 1 when the
    candidates run one after another in one task (the 'shared' budget). ``cap`` is the most cores either
    phase uses."""

    ea_serial_s: float = 0.0
    ea_parallel_s: float = 0.0
    ea_cap: int = 1
    k: int = 1
    candidate: RunModel | None = None

    def seconds(self, cores: int) -> float:
        c = max(1, min(int(cores), self.cap))
        if c == 1:
            return self.single_s
        from algorithms.hybrid_ray import rollout_share

        e = min(c, self.ea_cap)
        ea = self.ea_serial_s + self.ea_parallel_s / e + self.syncs * self.sync_at(e) + self.start_s
        in_flight = min(c, self.k)
        waves = -(-self.k // in_flight)
        return ea + waves * self.candidate.seconds(rollout_share(c, in_flight))


def _hybrid_model(base: dict, spec: Any, task: Any, cfg: dict, steps: int, seconds: float, rates: RateTable,
                  lay: LayoutTable) -> RunModel:
    """The EA phase spreads like the EA; with ``candidate_budget`` 'each' the candidates (each a PPO run of
    P steps) run side by side as parallel tasks, else one after another; either way each candidate's
    rollouts spread as a PPO run's (:data:`SPREADS`)."""
    f = float(cfg.get("ea_fraction", 0.6))
    r_ea, r_ppo = rates.rate(spec.task, "ea", "ea"), rates.rate(spec.task, "ppo", "ppo")
    if not (r_ea and r_ppo):
        return RunModel(**base, serial_s=seconds, cap=1, syncs=0, sync_s=0.0)
    t_ea, t_ppo = f * steps / r_ea, (1 - f) * steps / r_ppo
    scale = seconds / (t_ea + t_ppo)            # the hybrid's own measured rate, split by the phases' rates
    ea = _ea_model(dict(base, single_s=t_ea * scale), spec.task, cfg.get("ea", {}), int(f * steps), t_ea * scale, lay)
    n = max(1, int(cfg.get("n_candidates", 5)))
    k = n if cfg.get("candidate_budget", "each") == "each" else 1
    # one task: one candidate ('each'), all of them ('shared'), as a PPO run of that many steps
    cand = _ppo_model(dict(base, single_s=t_ppo * scale / k), task, cfg.get("ppo", {}), int((1 - f) * steps / k),
                      t_ppo * scale / k, lay)
    return HybridModel(**base, serial_s=ea.serial_s + t_ppo * scale, cap=max(ea.cap, k * (cand.cap + 1)),
                       syncs=ea.syncs, sync_s=ea.sync_s, sync_per_core_s=ea.sync_per_core_s, start_s=ea.start_s,
                       ea_serial_s=ea.serial_s,
                       ea_parallel_s=ea.single_s - ea.serial_s, ea_cap=ea.cap, k=k, candidate=cand)


@dataclasses.dataclass
class ClusterPlan:
    nodes: int
    cores_per_node: int
    wall_s: float
    floor_s: float
    critical: RunModel
    cores: dict[str, int]        # run id -> cores it gets
    runs: list[RunModel]
    missing: list[str]

    @property
    def total_cores(self) -> int:
        return self.nodes * self.cores_per_node


def list_schedule(runs: list[RunModel], cores: dict[str, int], total: int) -> float:
    """Finish time when runs start longest first, each as soon as its cores are free."""
    free, t, busy = total, 0.0, []   # busy: heap of (end time, cores)
    for r in sorted(runs, key=lambda r: -r.seconds(cores[r.run_id])):
        need = min(cores[r.run_id], total)
        while free < need:
            end, c = heapq.heappop(busy)
            t, free = max(t, end), free + c
        heapq.heappush(busy, (t + r.seconds(need), need))
        free -= need
    return max((end for end, _ in busy), default=0.0)


def plan_cluster(specs: list, rates: RateTable, lay: LayoutTable, nodes: int, cores_per_node: int) -> ClusterPlan:
    """The malleable schedule of ``specs`` on the cluster (module doc)."""
    if nodes < 1 or cores_per_node < 1:
        raise ValueError(f"--nodes {nodes} and --cores-per-node {cores_per_node} must be >= 1")
    total = nodes * cores_per_node
    models, missing = [], []
    for s in specs:
        m = model_run(s, rates, lay)
        (models.append(m) if m is not None else missing.append(f"{s.task}/{s.label}"))
    if not models:
        raise RateTableError("no run of this selection has a rate: nothing to plan")
    floor = max(m.floor_s for m in models)
    best: tuple[float, dict[str, int]] | None = None
    target = floor
    for _ in range(60):   # targets from the floor upwards, about 12% apart
        cores = {m.run_id: min(total, m.cores_for(target) or m.cap) for m in models}
        wall = list_schedule(models, cores, total)
        if best is None or wall < best[0]:
            best = (wall, cores)
        if wall <= target:
            break
        target *= 1.12
    wall, cores = best
    critical = max(models, key=lambda m: m.seconds(cores[m.run_id]))
    return ClusterPlan(nodes, cores_per_node, wall, floor, critical, cores, models, sorted(set(missing)))


def cluster_lines(cp: ClusterPlan, lay: LayoutTable) -> list[str]:
    """What ``locobench plan --nodes K --cores-per-node C`` prints."""
    crit = cp.critical
    used = sum(cp.cores.values())
    lines = [f"cluster: {cp.nodes} nodes x {cp.cores_per_node} cores = {cp.total_cores} cores; "
             f"expected wall time {fmt_duration(cp.wall_s)} (all runs; {len(cp.runs)} runs, "
             f"{sum(m.single_s for m in cp.runs) / 86400:.1f} days of single-slot run time)",
             f"critical path: {crit.task} {crit.label} ({crit.run_id}): {fmt_duration(crit.seconds(cp.cores[crit.run_id]))}"
             f" on {cp.cores[crit.run_id]} core(s); single slot {fmt_duration(crit.single_s)}",
             f"floor: {fmt_duration(cp.floor_s)} -- no cluster finishes earlier: the longest run at the most cores "
             f"it can use ({crit.method}: spread today: {', '.join(SPREADS.get(crit.method, ())) or 'nothing'})"]
    if crit.method in NOT_YET:
        lines.append(f"what would move it: {NOT_YET[crit.method]}")
    per = sorted(cp.cores.values())
    lines.append(f"cores per run: {per[0]}-{per[-1]} ({used} in all for {len(per)} runs on {cp.total_cores} cores: "
                 "runs start longest first as cores free up)")
    lines += ["", "slowest run of each method (on its cores here; floor = at the most cores it can use):"]
    for m in slowest_by_method(cp):
        lines.append(f"  {m.method:<8} {m.task:<24} {fmt_duration(m.seconds(cp.cores[m.run_id])):>10} "
                     f"on {cp.cores[m.run_id]:>3} core(s), floor {fmt_duration(m.floor_s):>10} "
                     f"(at {m.cap} core(s))")
    if cp.missing:
        lines.append(f"no rate (left out): {cp.missing}")
    lines.append(f"model: serial + parallel / cores + syncs x (call: EA {lay.ea_call_s * 1e3:.0f} ms, PPO "
                 f"{lay.ppo_call_s * 1e3:.0f} ms; + bytes / {lay.bandwidth_bytes_s / 1e6:.0f} MB/s) + actor start "
                 f"{lay.actor_start_s:.1f} s; parameters: {lay.source or 'bench/experiments/layout.json'}"
                 + (f"; {lay.cluster_source}" if lay.cluster_source else ""))
    lines.append("the formula is checked by `locobench perf cluster` (a spread run on simulated nodes against the "
                 "formula with terms counted from the same run on one core); the shares, caps and rates above come "
                 "from short runs and are not checked at thesis budgets (docs/PERFORMANCE.md)")
    return lines


def slowest_by_method(cp: ClusterPlan) -> list[RunModel]:
    """The slowest run of each method at the cores the schedule gives it, slowest first."""
    out: dict[str, RunModel] = {}
    for m in cp.runs:
        if m.method not in out or m.seconds(cp.cores[m.run_id]) > out[m.method].seconds(cp.cores[out[m.method].run_id]):
            out[m.method] = m
    return sorted(out.values(), key=lambda m: -m.seconds(cp.cores[m.run_id]))


def model_from_run(spec: Any, prov: dict, cores: int, lay: LayoutTable) -> RunModel:
    """The model of ``spec``'s run spread over ``cores`` actors, its terms taken from the same run measured
    on one core (``prov``: its provenance): the wall time, the part a spread run hands to actors (the EA's
    population evaluations; PPO's batches the budget surely pays for) and its synchronisations, counted
    by the run; the per-call cost, the bandwidth and the actors' start from ``lay``; and its checkpoints'
    bytes once more over the bandwidth (a spread run sends them to the head node), in ``start_s``.
    ``locobench perf cluster`` compares it with the spread run it measures."""
    from tasks.registry import get_task

    meta, wall = prov.get("method", {}), float(prov["wall_s"])
    base = dict(run_id=spec.run_id, task=spec.task, label=spec.label, method=spec.method, single_s=wall)
    # a spread run sends its checkpoints to the head node (bench.run.runner): each save's bytes once more
    ck = prov.get("checkpoint") or {}
    saved = int(ck.get("checkpoints_saved") or 0) * int(ck.get("checkpoint_bytes") or 0)
    start = lay.actor_start_s + saved / lay.bandwidth_bytes_s
    if spec.method == "ea":
        calls = int(meta["population_eval_calls"])
        rows = float(meta["population_eval_rows"]) / max(1, calls)   # per call
        return RunModel(**base, serial_s=wall - float(meta["population_eval_s"]), cap=int(cores), syncs=calls,
                        sync_s=lay.ea_call_s + rows * 16 / lay.bandwidth_bytes_s,
                        sync_per_core_s=rows * 8.0 * _n_params(spec.task) / lay.bandwidth_bytes_s, start_s=start)
    if spec.method == "ppo":
        loc = meta["ppo_rollout_local"]
        n = int(loc["spreadable_batches"])
        per_iter = float(prov["env_steps"]) / max(1, int(loc["batches"]))
        back, out = _ppo_sync(get_task(spec.task), per_iter, lay)
        return RunModel(**base, serial_s=wall - float(loc["spreadable_s"]), cap=int(cores), syncs=n, sync_s=back,
                        sync_per_core_s=out, start_s=start)
    raise ValueError(f"model_from_run: method {spec.method!r} is not spread; allowed: ['ea', 'ppo']")
