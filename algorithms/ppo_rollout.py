"""PPO's rollouts: the typed batch, the rollout envs and the collectors (see :mod:`algorithms.ppo`'s doc).

Thesis tasks collect ``traj_per_batch`` whole episodes on per-slot envs (:class:`_VectorPool`, the
batched vector env, or :class:`_EnvPool`, single Gym envs, its reference) with the lockstep engine of
:mod:`tasks.lockstep`: slot -> episode, step count and return, the waiting episodes refilling the slots
whose episode ended, and per episode its own exploration-noise generator drawn in blocks
(``standard_normal``). Reference tasks step an SB3 ``VecEnv`` continuously. Rollout inference runs in
numpy on the learner's weights (:func:`np_forward`).

The functions take the :class:`algorithms.ppo.PPO` learner; its rollout methods delegate here.
"""
from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from algorithms.advantages import estimate
from algorithms.base import BUDGET_TRUNCATED, Budget
from algorithms.metering import own_ends
from algorithms.policies import forward_plan
from algorithms.population_eval import episode_seed
from tasks.lockstep import NOISE_BLOCK, EpisodeQueue, NoiseBlocks, Slots, standard_normal

_NOISE_BLOCK = NOISE_BLOCK  # exploration-noise draws per block (any block size gives the same numbers)


@dataclasses.dataclass
class Batch:
    """One iteration's samples, flat: episode-major on thesis tasks, env-major on reference tasks (each
    episode's or env's steps contiguous, in time order)."""

    obs: np.ndarray          # (N, obs_dim)
    actions: np.ndarray      # (N, act_dim) unclipped samples
    hidden: np.ndarray | None  # (N, R) policy state before each step (RNN)
    advantages: np.ndarray   # (N,)
    targets: np.ndarray      # (N,) value targets
    ends: np.ndarray         # (N,) segment ends (episode end or batch cut)
    episode_returns: list[float]
    episode_lengths: list[int]
    sigma: float | None      # the one sigma of the batch (decay mode or an override), else None

    @property
    def n(self) -> int:
        return len(self.targets)


class _EnvPool:
    """Rollout slots on single metered Gym envs (``budget.make_env``), stepping only the slots asked for:
    the per-env reference of :class:`_VectorPool` (the same numbers, tests/test_ppo.py)."""

    def __init__(self, budget: Budget, n: int) -> None:
        self.n = int(n)
        self.envs = [budget.make_env(None) for _ in range(self.n)]

    def reset(self, slots: list[int], seeds: list[int]) -> np.ndarray:
        """Reset env ``slots[k]`` with seed ``seeds[k]``; their first observations."""
        return np.asarray([self.envs[s].reset(seed=int(sd))[0] for s, sd in zip(slots, seeds)],
                          dtype=np.float64).reshape(len(slots), -1)

    def step(self, live: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Step the envs where ``live`` with their rows of ``actions`` (n, act_dim): (obs, reward, terminated,
        truncated), each (n, ...); the other rows are zero / False."""
        obs = np.zeros((self.n,) + self.envs[0].observation_space.shape)
        r, term, trunc = np.zeros(self.n), np.zeros(self.n, dtype=bool), np.zeros(self.n, dtype=bool)
        for s in np.flatnonzero(live).tolist():
            obs[s], r[s], term[s], trunc[s], info = self.envs[s].step(actions[s])
            trunc[s] &= not info.get(BUDGET_TRUNCATED, False)   # the budget's end is this batch's own cut
        return obs, r, term, trunc

    def close(self) -> None:
        for env in self.envs:
            env.close()


class _VectorPool:
    """Rollout slots on the harness's batched vector env (``Budget.make_vec_env``, a
    :class:`tasks.vector.ThesisVectorEnv`) in ``AutoresetMode.DISABLED``: an env whose episode ended is not
    stepped (nor metered) until it is reset, so the live slots are exactly the envs that step."""

    def __init__(self, venv: Any) -> None:
        self.venv, self.n = venv, int(venv.num_envs)

    def reset(self, slots: list[int], seeds: list[int]) -> np.ndarray:
        all_seeds: list[int | None] = [None] * self.n
        for s, sd in zip(slots, seeds):
            all_seeds[s] = int(sd)
        if len(slots) == self.n:
            obs, _ = self.venv.reset(seed=all_seeds)
        else:
            mask = np.zeros(self.n, dtype=bool)
            mask[slots] = True
            obs, _ = self.venv.reset(seed=all_seeds, options={"reset_mask": mask})
        return obs[slots]

    def step(self, live: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The envs that did not end step (``live`` is exactly them); the others' rows are their final
        observation, reward 0 and False flags (DISABLED autoreset), their actions ignored."""
        obs, r, term, trunc, info = self.venv.step(actions)
        if BUDGET_TRUNCATED in info:   # the budget's end is this batch's own cut (the step cap)
            trunc = trunc & ~info[BUDGET_TRUNCATED]
        return obs, np.asarray(r, dtype=np.float64), term, trunc

    def close(self) -> None:
        self.venv.close()


def np_forward(ppo: Any, obs: np.ndarray, h: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """The policy net on (n, obs) in numpy: a :func:`forward_plan` per row count n on broadcast views of
    the shared weights (one stacked matrix-vector product per env, as the EA's lockstep loop; each row's
    result is independent of the others). Returns fresh arrays."""
    n = obs.shape[0]
    plan = ppo._plans.get(n)
    if plan is None:
        dt = ppo.net_spec.np_dtype
        params = {k: np.broadcast_to(v, (n,) + v.shape) for k, v in ppo._np.items()}
        x = np.zeros((n, ppo.net_spec.obs_dim), dtype=dt)
        hb = np.zeros((n, ppo.spec.recurrent), dtype=dt) if ppo.spec.recurrent else None
        plan = ppo._plans[n] = (forward_plan(ppo.net_spec, params, x, hb), x, hb)
    run, x, hb = plan
    x[...] = obs
    if hb is not None:
        hb[...] = 0.0 if h is None else h
    out, h_new = run()
    return out.copy(), (None if h_new is None else h_new.copy())


def step_cap(ppo: Any) -> int:
    """Env steps this batch may take: what the budget (and ``learn``'s ``until``) leaves, and the batch cap."""
    cap = ppo.budget.remaining
    if ppo._until is not None:
        cap = min(cap, int(ppo._until) - ppo.budget.meter.count)
    if ppo.cfg["max_steps_per_batch"] is not None:
        cap = min(cap, int(ppo.cfg["max_steps_per_batch"]))
    return max(0, int(cap))


def fixed_sigma(ppo: Any, sigma: float | None) -> np.ndarray | None:
    """The batch's one sigma per action dimension (an override, the decay schedule or the learned
    log-sigma), or None where the network outputs it."""
    if sigma is not None:
        return np.full(ppo.act_dim, float(sigma))
    if ppo.sigma_mode == "decay":
        return np.full(ppo.act_dim, ppo._decay_sigma())
    if ppo.sigma_mode == "param":
        return np.exp(ppo._np_log_sigma)
    return None


def collect(ppo: Any, sigma: float | None = None) -> Batch | None:
    """One batch with the stochastic policy (module doc), advantages estimated; None if the budget
    leaves no step. ``sigma`` overrides the sigma mode (decay schedule / learned / network) for this batch."""
    fixed = ppo._fixed_sigma(sigma)
    rows = ppo._collect_episodes(fixed) if ppo.episodic else ppo._collect_continuing(fixed)
    if rows is None:
        return None
    obs, act, rew, nobs, term, ends, hidden, ep_returns, ep_lengths = rows
    cfg = ppo.cfg
    v = ppo._values(obs)
    nv = ppo._values(nobs) * (~term)
    adv, tgt = estimate(cfg["advantage"], rew, v, nv, ends, float(cfg["gamma"]), float(cfg["gae_lambda"]))
    if cfg["normalize_advantages"] and len(adv) > 1:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    return Batch(obs, act, hidden, adv, tgt, ends, ep_returns, ep_lengths,
                 None if fixed is None or ppo.sigma_mode == "param" and sigma is None else float(fixed[0]))


def ensure_pool(ppo: Any) -> Any:
    """The thesis tasks' rollout slots, made once: the vector env where the task has a Body, else Gym envs."""
    if ppo._pool is None:
        n = min(ppo.n_envs, int(ppo.cfg["traj_per_batch"]))
        body = getattr(ppo.task, "body", None)
        if ppo.rollout_envs == "vector" and callable(body) and body() is not None:
            ppo._pool = _VectorPool(ppo.budget.make_vec_env(n, int(ppo.env_seed), batched=True,
                                                            workers=ppo.cfg["workers"],
                                                            autoreset_mode="Disabled", info_terms=False))
        else:
            ppo._pool = _EnvPool(ppo.budget, n)
    return ppo._pool


class _EpisodeCollector:
    """One whole-trajectory batch (thesis tasks): ``traj_per_batch`` episodes on the pool's slots, each
    seeded :func:`episode_seed` ``(env_seed, batch, j)`` with its own noise generator; an env whose episode
    ended takes the next waiting one, or idles (is not stepped) once none is left. ``episodes``: the
    batch's episode numbers this collector runs (default all ``traj_per_batch``; a Ray rollout actor runs
    a part, :mod:`algorithms.ppo_rollout_ray`); ``ppo`` is the learner or anything with the attributes read
    here (``env_seed``, ``act_dim``, ``task.obs_dim``, ``spec.recurrent``, ``net_spec``, ``_np_forward``,
    ``_split_out``)."""

    def __init__(self, ppo: Any, pool: Any, fixed: np.ndarray | None, b: int, cap: int,
                 episodes: list[int] | None = None) -> None:
        self.ppo, self.pool, self.fixed, self.b, self.cap = ppo, pool, fixed, b, cap
        mine = list(range(int(ppo.cfg["traj_per_batch"]))) if episodes is None else [int(j) for j in episodes]
        self.T, S = len(mine), pool.n
        episodes = iter(mine)
        queue = EpisodeQueue(lambda: next(episodes, None),
                             lambda j: (j, np.random.default_rng([ppo.env_seed, b, j]), None), 1)
        self.slots = Slots(S, queue, NoiseBlocks(S, ppo.act_dim, standard_normal, _NOISE_BLOCK))
        self.obs = np.zeros((S, int(ppo.task.obs_dim)))
        R = ppo.spec.recurrent
        self.h = np.zeros((S, R), dtype=ppo.net_spec.np_dtype) if R else None
        self.live = np.zeros(S, dtype=bool)   # the envs whose episode runs (the others idle, not stepped)
        self.rows = np.arange(S)
        self.finished: dict[int, tuple[float, int]] = {}
        self.rec: list[tuple] = []

    def start(self, slots: list[int]) -> list[int]:
        """Reset ``slots`` into the next waiting episodes; the slots left without one."""
        sl = self.slots
        holes = sl.refill(slots)
        got = [s for s in slots if s not in holes] if holes else slots
        if got:
            seeds = [episode_seed(self.ppo.env_seed, self.b, int(sl.episode[s])) for s in got]
            self.obs[got] = self.pool.reset(got, seeds)
            if self.h is not None:
                self.h[got] = 0.0
        return holes

    def step(self, n_live: int) -> np.ndarray:
        """Step the ``n_live`` live envs once with the stochastic policy and record the step; the slots that ended."""
        ppo, sl, live = self.ppo, self.slots, self.live
        # every row is computed (each is independent of the others); idle rows are discarded
        out, h_new = ppo._np_forward(self.obs, self.h)
        mu, log_sig = ppo._split_out(out)
        sig = self.fixed if self.fixed is not None else np.exp(log_sig)
        a = mu + sig * sl.noise.buf[self.rows, sl.t % sl.noise.block]
        # the envs clip to [-1, 1] themselves (clip and float32 rounding commute)
        nobs, r, term, trunc = self.pool.step(live, a.astype(np.float32))
        done = (term | trunc) & live
        self.rec.append((live.copy(), sl.episode.copy(), self.obs, a, r, nobs, term, done, self.h))
        self.cap -= n_live
        sl.ret += r   # idle envs return reward 0
        sl.t += live
        sl.noise.refill(live & (sl.t % sl.noise.block == 0), sl.rngs)   # these episodes' next noise blocks
        self.obs, self.h = nobs, h_new
        if done.any():
            self.obs = nobs.copy()   # the recorded final observations stay as they are
        return np.flatnonzero(done)

    def run(self) -> None:
        """Start the first episodes, then step until every episode ended or the step cap is reached."""
        first = list(range(min(self.pool.n, self.T)))
        self.live[first] = True
        self.start(first)
        n_live = int(self.live.sum())
        while n_live and self.cap >= n_live:
            ended = self.step(n_live)
            if ended.size:
                sl = self.slots
                for s in ended.tolist():
                    self.finished[int(sl.episode[s])] = (float(sl.ret[s]), int(sl.t[s]))
                self.live[self.start(ended.tolist())] = False
                n_live = int(self.live.sum())

    def rows_out(self) -> tuple:
        """The recorded steps, episode-major, each episode's steps in time order (PPO's rollout rows)."""
        rec = self.rec
        stack = lambda i: np.stack([x[i] for x in rec])   # noqa: E731  (steps, envs, ...)
        mask = stack(0)
        ep = stack(1)[mask]   # rows in time order
        order = np.argsort(ep, kind="stable")   # episode-major, each episode's steps in time order
        ep = ep[order]
        obs_b, act, rew, nobs_b, term, ends = (stack(i)[mask][order] for i in range(2, 8))
        ends[np.r_[ep[1:] != ep[:-1], True]] = True   # an episode's last step ends its segment (done or cut)
        hidden = stack(8)[mask][order] if self.h is not None else None
        js = sorted(self.finished)
        return (obs_b, act, rew, nobs_b, term, ends, hidden,
                [self.finished[j][0] for j in js], [self.finished[j][1] for j in js])


def collect_episodes(ppo: Any, fixed: np.ndarray | None) -> tuple | None:
    """Thesis tasks: ``traj_per_batch`` whole episodes, episode-major (module doc). If the step cap is
    smaller than the number of live envs, the batch ends there, cutting every live episode. A run spread
    over Ray (``budget.layout.spread``) collects the batches its budget surely pays for on rollout actors,
    the same rows (:func:`algorithms.ppo_rollout_ray.spread_rows`)."""
    from algorithms import ppo_rollout_ray

    spread = ppo_rollout_ray.spread_rows(ppo, fixed)   # None: this batch is collected here
    if spread is not None:
        return spread
    pool = ppo._ensure_pool()
    cap = ppo._step_cap()
    if cap < min(pool.n, int(ppo.cfg["traj_per_batch"])):
        return None
    b = ppo.n_batches
    ppo.n_batches += 1
    collector = _EpisodeCollector(ppo, pool, fixed, b, cap)
    t0 = time.perf_counter()
    collector.run()
    _time_local_batch(ppo, time.perf_counter() - t0, cap)
    return collector.rows_out()


def _time_local_batch(ppo: Any, seconds: float, cap: int) -> None:
    """Sums over the batches collected on this process (``ppo.local_rollout``; the PPO method writes them to
    provenance, for the cluster planner's check, bench.run.cluster.model_from_run): their seconds, and those
    of the batches a spread run would hand to rollout actors (the step cap pays for the worst case,
    ``traj_per_batch x horizon``: :func:`algorithms.ppo_rollout_ray.spread_rows`)."""
    m = ppo.__dict__.setdefault("local_rollout", {"batches": 0, "seconds": 0.0, "spreadable_batches": 0,
                                                  "spreadable_s": 0.0})
    m["batches"] += 1
    m["seconds"] += seconds
    from algorithms.ppo_rollout_ray import pays_for_batch

    if pays_for_batch(ppo, cap, int(getattr(ppo.task, "horizon", 0) or 0)):
        m["spreadable_batches"] += 1
        m["spreadable_s"] += seconds


def ensure_env(ppo: Any) -> None:
    """Reference tasks: the SB3 vec env (``DummyVecEnv`` / ``SubprocVecEnv``), reset once, and its state."""
    if ppo.venv is None:
        ppo.venv = ppo.budget.make_vec_env(ppo.n_envs, ppo.env_seed, subprocess=ppo.cfg["subprocess_envs"],
                                           batched=False)
        ppo._obs = np.asarray(ppo.venv.reset(), dtype=np.float64)
        n = ppo.venv.num_envs
        ppo._h = np.zeros((n, ppo.spec.recurrent), dtype=ppo.net_spec.np_dtype) if ppo.spec.recurrent else None
        ppo._ep_ret, ppo._ep_len = np.zeros(n), np.zeros(n, dtype=np.int64)


def collect_continuing(ppo: Any, fixed: np.ndarray | None) -> tuple | None:
    """Reference tasks: step all envs until ``traj_per_batch`` episodes finished or the step cap."""
    ppo._ensure_env()
    venv, n = ppo.venv, ppo.venv.num_envs
    cap = ppo._step_cap()
    if cap < n:
        return None
    ppo.n_batches += 1
    obs_l, act_l, rew_l, nobs_l, term_l, done_l, h_l = [], [], [], [], [], [], []
    ep_returns, ep_lengths = [], []
    steps = 0
    while len(ep_returns) < int(ppo.cfg["traj_per_batch"]) and steps + n <= cap:
        out, h_new = ppo._np_forward(ppo._obs, ppo._h)
        mu, log_sig = ppo._split_out(out)
        sig = fixed if fixed is not None else np.exp(log_sig)
        a = mu + sig * ppo.rng.standard_normal(mu.shape)
        nobs, r, dones, infos = venv.step(np.clip(a, -1.0, 1.0).astype(np.float32))
        dones = own_ends(dones, infos)   # the budget's end is this batch's own cut (the step cap)
        nobs = np.asarray(nobs, dtype=np.float64)
        next_obs, term = nobs, np.zeros(n, dtype=bool)
        if dones.any():
            next_obs = nobs.copy()
            for i in np.flatnonzero(dones):
                next_obs[i] = infos[i]["terminal_observation"]
                term[i] = not infos[i].get("TimeLimit.truncated", False)
        obs_l.append(ppo._obs); act_l.append(a); rew_l.append(np.asarray(r, dtype=np.float64))
        nobs_l.append(next_obs); term_l.append(term); done_l.append(np.asarray(dones, dtype=bool))
        if ppo._h is not None:
            h_l.append(ppo._h)
        ppo._ep_ret += r
        ppo._ep_len += 1
        for i in np.flatnonzero(dones):
            ep_returns.append(float(ppo._ep_ret[i])); ep_lengths.append(int(ppo._ep_len[i]))
            ppo._ep_ret[i], ppo._ep_len[i] = 0.0, 0
        if h_new is not None:
            h_new = h_new.copy()
            h_new[dones] = 0.0
        ppo._obs, ppo._h = nobs, h_new
        steps += n

    def flat(xs: list) -> np.ndarray:   # (T, n, ...) -> env-major (n*T, ...)
        x = np.stack(xs)
        return np.swapaxes(x, 0, 1).reshape((-1,) + x.shape[2:])

    T = len(obs_l)
    ends = flat(done_l)
    ends[T - 1::T] = True   # the batch cut ends every env's segment (bootstrapped)
    return (flat(obs_l), flat(act_l), flat(rew_l), flat(nobs_l), flat(term_l), ends,
            flat(h_l) if h_l else None, ep_returns, ep_lengths)


__all__ = ["Batch", "collect", "collect_continuing", "collect_episodes", "ensure_env", "ensure_pool",
           "fixed_sigma", "np_forward", "step_cap"]
