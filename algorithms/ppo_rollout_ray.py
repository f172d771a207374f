"""PPO's whole-trajectory rollouts spread over Ray rollout actors, the learner staying on the run's process.

A thesis batch is ``traj_per_batch`` whole episodes with the policy fixed during the batch; episode ``j``
of batch ``b`` is a pure function of the weights, sigma and its seed
(:func:`~algorithms.population_eval.episode_seed` ``(env_seed, b, j)``, its own noise generator
``default_rng([env_seed, b, j])``, a zero hidden state at its start): which env slot, process or node
runs it does not matter, and the numpy inference (:func:`algorithms.ppo_rollout.np_forward`) computes
each row independently of the others. So :class:`RayRollout` sends the flat weights and the batch's
sigma once per iteration (``ray.put``), hands contiguous ranges of the episodes to ``cores`` actors
(each running :class:`algorithms.ppo_rollout._EpisodeCollector` on its own vector env), and
concatenates their rows in episode order: the local collector's rows bit for bit (tests).

Only batches the budget surely pays for are spread: the batch at which the budget (or ``learn``'s
``until``, or ``max_steps_per_batch``) leaves less than the worst case ``traj_per_batch x horizon`` is
cut by global lockstep, so it (and anything after it) is collected locally as before; so is a batch
that finds no actor running yet (the first, while they start, or on a cluster without a free CPU).
The actors' env steps go to the run's meter (``budget.meter.add``) when their rows are back.

An actor lost mid-batch (its node removed: ``RayActorError``) has its episodes re-collected by the
others, and a replacement actor joins once it has started, as in
:class:`~algorithms.population_ray.RayPopulationEvaluator`.
"""
from __future__ import annotations

import math
import time
import types
import weakref
from typing import Any

import numpy as np

from algorithms.policies import PolicySpec
from algorithms.ray_pool import ActorPool

#: episode ranges per actor and batch: more balance the end of a batch (episodes differ in length),
#: fewer keep more episodes in each actor's lockstep slots
CHUNKS_PER_ACTOR = 2
#: seconds the first batch waits for an actor to start before it is collected locally
FIRST_ACTOR_WAIT_S = 30.0


class _CountingMeter:
    """A meter that only counts (no budget to enforce: the driver spreads only batches the budget pays for)."""

    def __init__(self) -> None:
        self.count = 0

    def add(self, n: int) -> None:
        self.count += int(n)


class _ActorPolicy:
    """What the episode collector reads of the learner, on an actor: the rollout net's numpy weights
    (loaded per batch), the sigma split of network mode, the seeds' root and the dimensions."""

    def __init__(self, net_spec: PolicySpec, act_dim: int, obs_dim: int, env_seed: int, sigma_mode: str,
                 log_sigma_bounds: tuple[float, float]) -> None:
        self.net_spec = self.spec = net_spec
        self.act_dim, self.env_seed, self.sigma_mode = int(act_dim), int(env_seed), sigma_mode
        self.task = types.SimpleNamespace(obs_dim=int(obs_dim))
        self.lo, self.hi = log_sigma_bounds
        dt = net_spec.np_dtype
        self._np = {n: np.zeros(shape, dtype=dt) for n, shape in net_spec.shapes()}
        self._plans: dict[int, Any] = {}   # forward plans by row count, reading self._np in place

    def __setstate__(self, state: dict) -> None:
        """Unpickled on an actor: own, writable weight arrays (Ray's zero-copy arrays are read-only)."""
        self.__dict__.update(state)
        self._np = {n: np.array(v) for n, v in self._np.items()}
        self._plans = {}

    def load(self, flat: np.ndarray) -> None:
        """The learner's weights (:func:`flat_weights`), copied into the arrays the plans read."""
        at = 0
        for n, shape in self.net_spec.shapes():
            size = int(np.prod(shape))
            self._np[n][...] = flat[at:at + size].reshape(shape)
            at += size

    def _np_forward(self, obs: np.ndarray, h: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        from algorithms.ppo_rollout import np_forward
        return np_forward(self, obs, h)

    def _split_out(self, out: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """As :meth:`algorithms.ppo.PPO._split_out` (the same expression, so the same numbers)."""
        if self.sigma_mode != "network":
            return out, None
        lo, hi = self.lo, self.hi
        mu, u = out[..., : self.act_dim], out[..., self.act_dim:]
        return mu, lo + (u + 1.0) * 0.5 * (hi - lo)


class _RolloutActor:
    """One Ray rollout actor: vector envs of its body (one per slot count, made once) and a policy copy."""

    def __init__(self, body: Any, horizon: int, policy: _ActorPolicy, slots: int) -> None:
        self.body, self.horizon, self.policy, self.slots = body, int(horizon), policy, int(slots)
        self.pools: dict[int, Any] = {}
        self.meter = _CountingMeter()

    def _pool(self, n: int) -> Any:
        from algorithms.ppo_rollout import _VectorPool
        from tasks.vector import make_vector_env

        if n not in self.pools:
            self.pools[n] = _VectorPool(make_vector_env(self.body, n, self.policy.env_seed, workers=1,
                                                        meter=self.meter, autoreset_mode="Disabled",
                                                        horizon=self.horizon, info_terms=False))
        return self.pools[n]

    def collect(self, weights: tuple, b: int, episodes: list[int]) -> tuple[tuple, int, float]:
        """Episodes ``episodes`` of batch ``b`` with ``weights`` = (flat weights, fixed sigma or None): their
        rows (as :meth:`_EpisodeCollector.rows_out`), the env steps taken and the CPU seconds spent."""
        from algorithms.ppo_rollout import _EpisodeCollector

        cpu0, steps0 = time.process_time(), self.meter.count
        flat, fixed = weights
        self.policy.load(flat)
        pool = self._pool(min(self.slots, len(episodes)))
        worst = len(episodes) * self.horizon   # the cap never binds: every episode runs to its end
        c = _EpisodeCollector(self.policy, pool, fixed, int(b), worst, episodes)
        c.run()
        return pack_rows(c.rows_out()), self.meter.count - steps0, time.process_time() - cpu0

    def pid(self) -> int:
        import os
        return os.getpid()

    def receive(self, weights: tuple) -> int:
        """The weights' bytes (a probe: the broadcast's cost is this call's round trip)."""
        return int(weights[0].nbytes)

    def close(self) -> None:
        for p in self.pools.values():
            p.close()
        self.pools = {}


def flat_weights(ppo: Any) -> np.ndarray:
    """The rollout net's numpy weights as one flat vector (``net_spec.shapes()`` order, rollout dtype)."""
    return np.concatenate([ppo._np[n].reshape(-1) for n, _ in ppo.net_spec.shapes()])


def pack_rows(rows: tuple) -> tuple:
    """The rows to send back, without the next observations that the next row repeats: within an
    episode ``next_obs[t]`` is ``obs[t + 1]`` (the same array in the collector), so only the rows that
    end a segment keep theirs (about half the bytes back)."""
    obs, act, rew, nobs, term, ends, *rest = rows
    return (obs, act, rew, nobs[ends], term, ends, *rest)


def unpack_rows(packed: tuple) -> tuple:
    """:func:`pack_rows` undone: the collector's rows."""
    obs, act, rew, end_nobs, term, ends, *rest = packed
    nobs = np.empty(obs.shape, dtype=end_nobs.dtype)
    nobs[:-1] = obs[1:]
    nobs[ends] = end_nobs
    return (obs, act, rew, nobs, term, ends, *rest)


def concat_rows(parts: list[tuple]) -> tuple:
    """Packed rows (:func:`pack_rows`) of consecutive episode ranges, in episode order, as one batch's
    rows (episode-major)."""
    cols = list(zip(*[unpack_rows(p) for p in parts]))
    arrays = [np.concatenate(c) for c in cols[:6]]
    hidden = None if cols[6][0] is None else np.concatenate(cols[6])
    return (*arrays, hidden, [x for c in cols[7] for x in c], [x for c in cols[8] for x in c])


def episode_ranges(T: int, n: int) -> list[list[int]]:
    """Episodes 0..T-1 cut into at most ``n`` contiguous ranges of near-equal size."""
    n = max(1, min(int(n), int(T)))
    cuts = [T * k // n for k in range(n + 1)]
    return [list(range(a, z)) for a, z in zip(cuts[:-1], cuts[1:])]


class RayRollout:
    """PPO's rollout actors (module doc); :meth:`collect` gives one batch's rows. Use as a context manager
    or call :meth:`close`. Needs a running Ray instance (``ray.init``, as the harness's Ray backend)."""

    def __init__(self, body: Any, horizon: int, policy: _ActorPolicy, actors: int, slots: int,
                 cpus_per_actor: float = 1.0) -> None:
        import ray

        self._ray, self.horizon, self.n_actors = ray, int(horizon), int(actors)
        self.pool = ActorPool(_RolloutActor, (body, int(horizon), policy, int(slots)), self.n_actors,
                              "PPO rollouts", cpus_per_actor)
        self.broadcast_s = self.cpu_s = 0.0   # sums over the batches (measurements)
        self.batches = 0
        self._waited = False   # ready() has waited for the first actor

    @property
    def lost(self) -> int:
        """Actors lost so far (their episodes were re-collected elsewhere)."""
        return self.pool.lost

    @property
    def gather_s(self) -> float:
        """Seconds spent fetching the actors' rows, over the batches."""
        return self.pool.get_s

    def ready(self) -> bool:
        """Whether an actor is running. The first time, waits up to :data:`FIRST_ACTOR_WAIT_S` for one to
        start; later, a cluster without room for any (all lost, none replaced yet) makes the caller
        collect the batch itself rather than wait (the numbers are the same)."""
        pool = self.pool
        if not pool.actors and pool.pending and not self._waited:
            self._waited = True
            self._ray.wait(list(pool.pending), num_returns=1, timeout=FIRST_ACTOR_WAIT_S)
        return bool(pool.actors or pool.arrived())

    def collect(self, flat: np.ndarray, fixed: np.ndarray | None, b: int, T: int) -> tuple[tuple, int]:
        """Batch ``b``'s ``T`` episodes with these weights and sigma: (rows in episode order, env steps)."""
        t0 = time.perf_counter()
        ref = self._ray.put((np.asarray(flat), fixed))
        self.broadcast_s += time.perf_counter() - t0
        parts: dict[int, tuple] = {}
        steps = [0]

        def take(eps: list[int], result: tuple) -> None:
            rows, n, cpu = result
            parts[eps[0]] = rows
            steps[0] += int(n)
            self.cpu_s += cpu

        self.pool.drain(episode_ranges(T, CHUNKS_PER_ACTOR * self.n_actors),
                        lambda actor, eps: actor.collect.remote(ref, int(b), eps), take)
        self.batches += 1
        return concat_rows([parts[k] for k in sorted(parts)]), steps[0]

    def close(self) -> None:
        self.pool.close()

    def __enter__(self) -> "RayRollout":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def actor_policy(ppo: Any) -> _ActorPolicy:
    """The learner's rollout side as an actor holds it (weights zero until the first batch loads them)."""
    bounds = (math.log(ppo.cfg["sigma_min"]), math.log(ppo.cfg["sigma_max"]))
    return _ActorPolicy(ppo.net_spec, ppo.act_dim, int(ppo.task.obs_dim), ppo.env_seed, ppo.sigma_mode, bounds)


def make_rollout(ppo: Any, actors: int) -> RayRollout | None:
    """Rollout actors for this learner's thesis task (its env factory's body and horizon, as the local
    vector env), or None where the task has no Body (then its batches stay local)."""
    from tasks.vector import body_of_env

    factory = ppo.budget._env_factory
    if factory is None:
        return None
    probe = factory(ppo.env_seed)
    found = body_of_env(probe)
    probe.close()
    if found is None:
        return None
    body, horizon = found
    return RayRollout(body, horizon, actor_policy(ppo), actors, slots=ppo.n_envs)


def close(ppo: Any) -> None:
    """End this learner's rollout actors, if any (a later spread batch would start new ones). Also run
    when the learner is garbage-collected; :meth:`algorithms.ppo.PPO.close` may call it to end them at once."""
    rr = getattr(ppo, "_ray_rollout", None)
    if rr is not None:
        rr.close()
    if hasattr(ppo, "_ray_rollout"):
        del ppo._ray_rollout


def pays_for_batch(ppo: Any, cap: int, horizon: int) -> bool:
    """Whether a step cap of ``cap`` surely pays for a whole batch: its worst case, ``traj_per_batch`` episodes
    at ``horizon``. Only such batches go to rollout actors (:func:`spread_rows`)."""
    return int(cap) >= int(ppo.cfg["traj_per_batch"]) * int(horizon)


def spread_rows(ppo: Any, fixed: np.ndarray | None) -> tuple | None:
    """A thesis batch's rows from the rollout actors when the run is spread over Ray and the step cap
    pays for the batch's worst case (module doc); None: collect it locally. The actors' env steps are
    added to the run's meter."""
    if not (ppo.budget.layout.spread and ppo.episodic and ppo.rollout_envs == "vector"):
        return None
    T = int(ppo.cfg["traj_per_batch"])
    if not hasattr(ppo, "_ray_rollout"):
        if not pays_for_batch(ppo, ppo._step_cap(), int(getattr(ppo.task, "horizon", 0) or 0)):
            return None   # the task's horizon (>= the env's) already says this batch is local: no actors yet
        # at most one actor per episode of a batch: more would idle
        ppo._ray_rollout = make_rollout(ppo, min(int(ppo.budget.layout.cores), T))
        if ppo._ray_rollout is not None:
            weakref.finalize(ppo, ppo._ray_rollout.close)   # the actors end with the learner
    rr = ppo._ray_rollout
    if rr is not None and not pays_for_batch(ppo, ppo._step_cap(), rr.horizon):
        close(ppo)   # the budget's last batches are local: the actors' CPUs go back to the cluster now
        return None
    if rr is None or not rr.ready():
        return None
    b = ppo.n_batches
    ppo.n_batches += 1
    rows, steps = rr.collect(flat_weights(ppo), fixed, b, T)
    ppo.budget.meter.add(steps)
    done = ppo.log.meta.get("ppo_rollout", {}).get("spread_batches", 0) + 1
    ppo.log.meta["ppo_rollout"] = {"actors": rr.n_actors, "spread_batches": done, "lost_actors": rr.lost}
    return rows


#: batches each side of :func:`measure_rollout_actors` times (after one warm-up batch)
MEASURE_BATCHES = 3


def _time_batches(collect: Any, n: int) -> tuple[float, int]:
    """Seconds and env steps of ``n`` calls of ``collect()`` (each returning its env steps)."""
    t0, steps = time.perf_counter(), 0
    for _ in range(n):
        steps += collect()
    return time.perf_counter() - t0, steps


def measure_rollout_actors(task: str, actors: int, batches: int = MEASURE_BATCHES) -> dict:
    """Whole-trajectory batches of ``task``'s PPO (default config, initial weights) collected locally
    and on ``actors`` rollout actors of the running Ray instance: the rates (env steps/s), their ratio,
    and per iteration the broadcast's cost (weights out to every actor, a round trip) and the gather's
    (the rows' transfer back, summed over the batch's episode ranges). For ``locobench perf``."""
    from algorithms.base import Budget, RunLog
    from algorithms.ppo import PPO
    from algorithms import ppo_rollout
    from algorithms.torch_private import torch_scope
    from tasks.registry import get_task

    spec = get_task(task)
    b = Budget(env_steps=10**12).bind(lambda s: spec.make_env(s))
    with torch_scope(threads=1, seed=0):
        ppo = PPO(spec, b, 0, None, RunLog(b))
    T, fixed = int(ppo.cfg["traj_per_batch"]), ppo._fixed_sigma(None)

    def local() -> int:
        return len(ppo_rollout.collect_episodes(ppo, fixed)[0])

    local()   # the envs made, the plans built
    local_s, local_steps = _time_batches(local, batches)
    with make_rollout(ppo, actors) as rr:
        flat = flat_weights(ppo)
        spread = lambda: rr.collect(flat, fixed, 0, T)[1]   # noqa: E731
        spread()   # the actors started, their envs made
        gather0, n0 = rr.gather_s, rr.batches
        spread_s, spread_steps = _time_batches(spread, batches)
        gather = (rr.gather_s - gather0) / (rr.batches - n0)
        t0 = time.perf_counter()
        for _ in range(batches):
            ref = rr._ray.put((flat, fixed))
            rr._ray.get([a.receive.remote(ref) for a in rr.pool.actors])
        broadcast = (time.perf_counter() - t0) / batches
        lost = rr.lost
    ppo.close()
    local_rate, spread_rate = local_steps / local_s, spread_steps / spread_s
    return {"task": task, "actors": int(actors), "traj_per_batch": T, "batch_steps": spread_steps / batches,
            "local_steps_per_s": local_rate, "spread_steps_per_s": spread_rate, "ratio": spread_rate / local_rate,
            "broadcast_s": broadcast, "gather_s": gather, "weights_bytes": int(flat.nbytes), "lost_actors": lost}
