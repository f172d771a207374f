"""One vector env for the thesis bodies: n copies stepped in batched MuJoCo calls over the machine's cores.

``make_vector_env(task, n, seed, workers=None, meter=None)`` returns a :class:`ThesisVectorEnv`, a
``gymnasium.vector.VectorEnv``. Env ``i``'s trajectory is bit for bit the one the single Gym env
(``task.make_env()``, :class:`tasks.gym_env.BodyEnv`) gives after ``reset(seed=seed + i)`` and the same
actions: observations, rewards, terminations, truncations and the ``reward_<name>`` info terms; that
seeding is :meth:`algorithms.base.Budget.make_vec_env`'s. The body's own code runs (``Body.reset``,
``ctrl_from_action``, ``lockstep_plan``, ``reward_terms``); nothing about a body is defined here.

How it steps. The envs are split into ``workers`` contiguous shares; share 0 runs in the calling
process (0.85x a worker's envs, :func:`share_bounds`: it also runs the Gymnasium API), the others in
worker processes (forked where the platform can fork, else spawned) that stay alive until
:meth:`~ThesisVectorEnv.close`.
Each share holds one persistent ``mujoco.batch.Batch`` of its envs, so a step is one Python call per
share, not per env: clip the actions (``np.clip`` to [-1, 1] in float64, as ``BodyEnv.step``), map them
to controls (a plain clip is a copy; verified additive Gaussian motor noise is pre-drawn per env in
blocks (:class:`tasks.lockstep.RewindableNoise`), the exact numbers ``ctrl_from_action`` would draw; any other ``ctrl_from_action`` is called per
env with its generator), one ``Batch.step`` (``mj_step2`` then ``mj_step1`` per env in C, the order of
:func:`tasks.base.physics_step`), then the body's ``lockstep_plan`` and ``reward_terms`` on the share's
stacked ``sensordata``. Actions, observations and rewards travel through one block of shared memory;
the commands and replies through a :class:`tasks.ipc.WorkerPool`. A waiting side first makes one episode
start ahead (plain-clip bodies: the reset's work off the step). Results do not depend on
``workers`` or the split (each env's arithmetic is independent of the rows beside it).

Fast and portable path (``ipc``: "auto", "fast", "portable"; :mod:`tasks.ipc`). The fast path, taken
by "auto" on Linux x86-64 where the futex syscall works, signals commands and replies through 32-bit
counters in shared memory (busy-wait up to ``spin_s``, then a futex; it relies on x86's store order)
and calls the guarded private APIs of :mod:`tasks.fastpath` (numpy's clip ufunc, ``mujoco.batch``'s C
step). The portable path, taken elsewhere, sends every command and reply as a ``multiprocessing`` pipe
message (correct on any CPU's memory model and start method) and calls only ``np.clip`` and
``Batch.step``. Both give the same numbers, bit for bit (tested); the fast path saves a wake-up per step.

RNG. Every env has its own ``numpy.random.Generator`` (:func:`tasks.base.make_rng`, as Gymnasium seeds
``np_random``), drawn from in the single env's order: the reset noise at each reset, then the motor
noise of each step. ``reset(seed=s)`` seeds env ``i`` with ``s + i`` (a list gives one seed per env);
``reset()`` without a seed continues every env's stream (the first one uses the construction ``seed``).
Autoresets continue the stream, as ``BodyEnv.reset()`` without a seed does.

Autoreset (Gymnasium 1.x, ``metadata["autoreset_mode"]``). The default is ``AutoresetMode.SAME_STEP``
(as Stable-Baselines3's vec envs): when env ``i``'s episode ends at a step (``terminations[i]`` or
``truncations[i]``; truncation = the body's ``horizon`` steps), that step's return values for ``i`` are
its reward and flags, but ``obs[i]`` is already the first observation of its next episode (reset in the
same call); the final observation is ``infos["final_obs"][i]`` and the final step's info (the reward
terms) ``infos["final_info"]`` (masks ``infos["_final_obs"]``, ``infos["final_info"]["_reward_<name>"]``).
The top-level ``infos["reward_<name>"]`` arrays hold the steps that did not end an episode
(``infos["_reward_<name>"]`` masks them), exactly as ``gymnasium.vector.SyncVectorEnv`` in SAME_STEP
mode. So a trajectory of env ``i`` runs from a reset observation to the step with ``terminations[i] or
truncations[i]``; bootstrap a truncation from ``infos["final_obs"][i]``.

``autoreset_mode=NEXT_STEP`` is Gymnasium's default: the ending step returns the final observation, and
env ``i``'s next ``step`` ignores its action and resets it (reward 0, flags False, not metered).
``autoreset_mode=DISABLED``: an env whose episode ended is not stepped again (its action is ignored,
not metered; it returns its final observation, reward 0 and flags False) until
``reset(options={"reset_mask": mask})`` resets it -- for collecting exactly one whole trajectory per env.
:attr:`ThesisVectorEnv.ended` shows which envs wait for a reset.

Metering: ``meter.add(k)`` (an :class:`algorithms.base.StepMeter` or anything with ``add``) at each
``step``, ``k`` = the number of envs whose physics stepped. A meter with a limit (a ``StepMeter`` of a
``Budget``: ``left``, ``exhausted``, ``refuse``) is enforced: a step on an exhausted meter raises
``algorithms.base.BudgetError``; a step that the rest of the budget cannot pay for every env that would
step steps only the first ``left`` of them (in index order; the others are not stepped: reward 0, same
observation); and the step at which the meter reaches the budget ends every running episode:
``truncations[i] = True`` where the env itself neither terminated nor truncated, ``infos["budget_truncated"]``
marks those envs, ``infos["budget_exhausted"]`` is all True (masks ``_budget_*``). Envs the budget ended
are not reset (SAME_STEP: their final observation is both ``obs[i]`` and ``infos["final_obs"][i]``; at a
step that stepped only some envs no env is reset). :class:`SB3VecEnv` (or :func:`to_sb3`) is a
Stable-Baselines3 ``VecEnv`` over a SAME_STEP vector env (``terminal_observation`` and
``TimeLimit.truncated`` in the infos, auto-reset, float64 rewards as ``SubprocVecEnv`` gives).
"""
from __future__ import annotations

import collections
import multiprocessing as mp
import os
import weakref
from collections.abc import Sequence
from typing import Any

import gymnasium
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space
from mujoco import batch as mjbatch

from tasks import fastpath
from tasks.base import Body, make_rng, reset_episode
from tasks.ipc import Layout, SharedBlock, WorkerPool, resolve_ipc
from tasks.lockstep import NOISE_BLOCK, EpisodeQueue, RewindableNoise, StepTimer, motor_noise, timed  # noqa: F401

PARENT_WEIGHT = 0.85  # the calling process's share of envs relative to a worker's (it also runs the API)
PREFETCH = 8  # episode starts an env makes ahead, plain-clip bodies (any number gives the same numbers)
SPIN_S = 0.002  # seconds a process busy-waits for the other side before it blocks (default)
#: info keys of the step at which a metered budget ran out (= algorithms.base.BUDGET_EXHAUSTED / BUDGET_TRUNCATED)
BUDGET_EXHAUSTED, BUDGET_TRUNCATED = "budget_exhausted", "budget_truncated"
INTEGRATION = mujoco.mjtState.mjSTATE_INTEGRATION
STAGE_VEL = mujoco.mjtStage.mjSTAGE_VEL
STAGE_VEL_INT = int(STAGE_VEL)
#: accepted spellings of the autoreset modes: the enum's values ("SameStep") and names ("SAME_STEP", "same_step")
_MODES = {**{m.value: m for m in AutoresetMode}, **{m.name: m for m in AutoresetMode},
          **{m.name.lower(): m for m in AutoresetMode}}


# --- shared with the EA's lockstep evaluation (algorithms/population_eval.py) ------------------------

def available_cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - non-Linux
        return os.cpu_count() or 1


def default_workers() -> int:
    """Worker processes for a vector env or a population evaluation: this process's cores divided by the
    runs sharing the machine (``LOCOBENCH_JOBS``, set by the matrix runner for ``--jobs``), at least 1.

    Only speed depends on it (results are identical for any worker count, tested). Two runs with two
    workers each would put four busy processes in lockstep on two cores, each waiting for the others
    (docs/PERFORMANCE.md has the measurement).
    """
    try:
        jobs = max(1, int(os.environ.get("LOCOBENCH_JOBS", "1")))
    except ValueError:
        jobs = 1
    return max(1, available_cores() // jobs)


def additive_gaussian_noise_std(body: Body) -> float | None:
    """``std`` if ``body.ctrl_from_action(a, rng)`` equals ``clip(a) + rng.normal(0, std, act_dim)``
    bit for bit (checked on random in- and out-of-range actions, generator states included), else None."""
    std = getattr(body, "motor_noise_std", None)
    if std is None or type(body).ctrl_from_action is Body.ctrl_from_action:
        return None
    probe = np.random.default_rng(12345)
    for trial in range(6):
        a = probe.uniform(-2.0, 2.0, size=body.act_dim)
        r1, r2 = make_rng(777 + trial), make_rng(777 + trial)
        c1 = np.asarray(body.ctrl_from_action(a.copy(), r1), dtype=np.float64).reshape(-1)
        c2 = np.clip(a, -1.0, 1.0) + r2.normal(0.0, std, size=body.act_dim)
        if c1.shape != c2.shape or not np.array_equal(c1, c2) or r1.bit_generator.state != r2.bit_generator.state:
            return None
    return float(std)


def reset_fast(body: Body, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
    """``mj_resetData`` then ``body.reset`` (which ends with ``mj_forward``): :func:`reset_episode`
    without its two actuation-free ``mj_forward`` calls, for bodies where they change nothing."""
    mujoco.mj_resetData(model, data)
    body.reset(model, data, rng)


def fast_reset_is_exact(body: Body, model: mujoco.MjModel, trials: int = 4) -> bool:
    """True if :func:`reset_fast` leaves the same state, sensors and generator as :func:`reset_episode`.

    ``mj_forward`` writes only derived quantities, so the first call is redundant when
    ``body.reset`` reads none of them, and the last one when the body's own closing
    ``mj_forward`` with the (zero) controls computes the same sensors as one with actuation
    disabled. Checked from a data left dirty by random steps (as a reset scratch data is
    between episodes), on several seeds.
    """
    d1, d2 = mujoco.MjData(model), mujoco.MjData(model)
    probe = np.random.default_rng(4321)
    for trial in range(trials):
        ctrl = probe.uniform(-1.0, 1.0, model.nu)
        for d in (d1, d2):  # the same dirty start for both
            mujoco.mj_resetData(model, d)
            d.ctrl[:] = ctrl
            for _ in range(5):
                mujoco.mj_step(model, d)
        r1, r2 = make_rng(99 + trial), make_rng(99 + trial)
        reset_episode(body, model, d1, r1)
        reset_fast(body, model, d2, r2)
        s1, s2 = (np.empty(mujoco.mj_stateSize(model, INTEGRATION)) for _ in range(2))
        mujoco.mj_getState(model, d1, s1, INTEGRATION)
        mujoco.mj_getState(model, d2, s2, INTEGRATION)
        if not (np.array_equal(s1, s2) and np.array_equal(d1.sensordata, d2.sensordata)
                and r1.bit_generator.state == r2.bit_generator.state):
            return False
    return True


class BatchedBody:
    """A body's model, a reset scratch data and one persistent ``nsim``-slot ``mujoco.batch.Batch`` on this
    thread, with the body facts the lockstep loops need: which reset is exact, which motor-noise path."""

    def __init__(self, body: Body, nsim: int) -> None:
        self.body = body
        self.model = body.make_model()
        self.scratch = mujoco.MjData(self.model)  # resets run here; the state is then copied into a slot
        self.sim = mjbatch.Batch(self.model, int(nsim), nthread=1, persistent=True)
        self.ctrl, self.sensordata = self.sim.bind("ctrl"), self.sim.bind("sensordata")
        self.reset = reset_fast if fast_reset_is_exact(body, self.model) else reset_episode
        self.noise_std = additive_gaussian_noise_std(body)
        self.plain_clip = type(body).ctrl_from_action is Body.ctrl_from_action

    def reset_state(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Reset the scratch data with ``rng``: (its integration state, the observation)."""
        self.reset(self.body, self.model, self.scratch, rng)
        state = np.empty(self.sim.state.shape[1])
        mujoco.mj_getState(self.model, self.scratch, state, INTEGRATION)
        return state, np.asarray(self.body.observation(self.scratch.sensordata), dtype=np.float64)


# --- the vector env --------------------------------------------------------------------------------

def _layout(n: int, obs_dim: int, act_dim: int, n_terms: int) -> Layout:
    """The shared block's arrays (rows = envs)."""
    return Layout([("actions", np.float64, (n, act_dim)), ("obs", np.float64, (n, obs_dim)),
                   ("final_obs", np.float64, (n, obs_dim)), ("reward", np.float64, (n,)),
                   ("terms", np.float64, (max(1, n_terms), n)), ("seed", np.int64, (n,)),
                   ("term", np.bool_, (n,)), ("trunc", np.bool_, (n,)), ("do_step", np.bool_, (n,)),
                   ("do_reset", np.bool_, (n,)), ("has_seed", np.bool_, (n,))])


class _Share:
    """Envs ``lo..hi-1`` of a vector env in one process: their batch, generators and step counters.

    A step is a fixed, small number of numpy calls on views and buffers made here (each call after the
    physics step runs with caches the physics has evicted): the clip writes straight into the batch's
    controls for a plain-clip body, ``lockstep_plan`` writes the observations straight into the shared
    block, and time-limit truncation is checked only at the step where the earliest one is due.
    ``fast``: the guarded private calls of :mod:`tasks.fastpath` (else ``np.clip`` and ``Batch.step``);
    ``timer``: a :class:`tasks.lockstep.StepTimer` for perf breakdowns.
    """

    def __init__(self, body: Body, horizon: int, lo: int, hi: int, seed: int | None,
                 views: dict[str, np.ndarray], info_terms: bool, fast: bool = True,
                 timer: StepTimer | None = None) -> None:
        self.lo, self.hi, self.k = lo, hi, hi - lo
        self.horizon = int(horizon)
        self.bb = bb = BatchedBody(body, self.k)
        self.body = body
        self.v = v = {name: a[:, lo:hi] if name == "terms" else a[lo:hi] for name, a in views.items()}
        self.info_terms = info_terms
        self.ids = np.arange(self.k, dtype=np.int32)
        self.first_seed = [None if seed is None else int(seed) + i for i in range(lo, hi)]
        self.rngs: list[np.random.Generator | None] = [None] * self.k
        # per env, its episode starts made ahead from its own (continuing) stream
        self.ready = [EpisodeQueue(lambda r=r: self.rngs[r], bb.reset_state, PREFETCH) for r in range(self.k)]
        self.low: collections.deque = collections.deque()  # envs whose queue top_up fills (in turn)
        self.in_low = [False] * self.k
        # steps taken so far (by every env in the share) and the count at each env's episode start
        self.clock, self.start = 0, np.zeros(self.k, dtype=np.int64)
        self.due = self.horizon        # the clock at which the earliest truncation is due
        self.trunc_set = False         # some v["trunc"] rows are True
        # clipped float64 actions: a plain clip writes them straight into the batch's controls
        self.a = bb.ctrl if bb.plain_clip else np.zeros((self.k, body.act_dim))
        self.clip = fastpath.clip if fast else np.clip
        raw = fastpath.raw_step(bb.sim) if fast else (lambda ids, nstep, stage: bb.sim.step(ids, nstep, stage) or 0)
        # (the body's plan writes the observations into the block)
        self.plan = timed(timer, body.lockstep_plan(bb.sensordata, self.a, v["obs"]), "body_functions")
        self.raw_step = timed(timer, raw, "mujoco_step")
        self.reward_terms = timed(timer, body.reward_terms, "body_functions")
        if timer is not None:
            self._resets = timer.wrap(self._resets, "resets")
            self.step = timer.wrap(self.step, "share")
        self.noise = None if bb.noise_std is None else RewindableNoise(self.k, body.act_dim, motor_noise(bb.noise_std))

    def reset_env(self, r: int, seed: int | None) -> None:
        """Reset env ``r`` (share row) into its slot: a new generator from ``seed``, else its stream continued.
        (The caller updates ``due``.)"""
        if seed is not None:
            self.rngs[r] = make_rng(int(seed))
            self.ready[r].clear()
            if self.noise is not None:
                self.noise.forget(r)
        elif self.rngs[r] is None:
            self.rngs[r] = make_rng(self.first_seed[r])
        elif self.noise is not None:   # the single env's generator has drawn only the steps taken
            self.noise.rewind(r, self.rngs[r])
        if self.bb.plain_clip:
            # the generator is drawn from only at resets: the next episodes' starts can be made ahead
            state, obs = self.ready[r].pop()
            if not self.in_low[r]:
                self.low.append(r)
                self.in_low[r] = True
        else:
            state, obs = self.bb.reset_state(self.rngs[r])
        self.bb.sim.state[r] = state
        self.v["obs"][r] = obs
        self.start[r] = self.clock
        if self.noise is not None:
            self.noise.start(r, self.rngs[r])

    def top_up(self) -> None:
        """Make one episode start ahead for the env first in line whose queue is short: run while this
        process waits for another, it takes the resets' work off the step (plain-clip bodies)."""
        if self.low and self.ready[self.low[0]].ahead():
            self.in_low[self.low.popleft()] = False

    def _resets(self, rows: list[int], seeds: list[int | None] | None = None) -> None:
        for i, r in enumerate(rows):
            self.reset_env(r, None if seeds is None else seeds[i])
        # (``due`` stays a lower bound of the earliest truncation: a reset only moves a start later)

    # -- commands ---------------------------------------------------------------------------------
    def reset(self) -> None:
        """Reset the rows flagged ``do_reset`` (seeded where ``has_seed``)."""
        v = self.v
        rows = np.flatnonzero(v["do_reset"]).tolist()
        self._resets(rows, [int(v["seed"][r]) if v["has_seed"][r] else None for r in rows])

    def run(self, code: int) -> None:
        """Carry out command ``code`` (:data:`_CMDS`) on this share."""
        if code == _RESET:
            self.reset()
        else:
            self.step(code == _STEP_SAME, code != _STEP_MASKED)

    def step(self, same_step: bool, everyone: bool) -> None:
        """Step every row (``everyone``) or the ``do_step`` rows and reset the ``do_reset`` rows (NEXT_STEP,
        after the step: they were not stepped); autoreset the rows that ended if ``same_step``."""
        v, bb = self.v, self.bb
        if not everyone:
            self._step_masked(v["do_step"].copy(), np.flatnonzero(v["do_reset"]).tolist())
            return
        if self.k == 0:
            return
        self.clip(v["actions"], -1.0, 1.0, out=self.a)  # = BodyEnv.step's np.clip, float64
        if not bb.plain_clip:
            self._controls(None)
        nfail = self.raw_step(None, 1, STAGE_VEL_INT)  # per env in C: mj_step2, then mj_step1 at the new state
        if nfail:
            fastpath.check_step(bb.sim, None, nfail)  # raises mujoco.batch.SimulationError, as Batch.step
        reward, term = self.plan()       # observations written into the block
        np.copyto(v["reward"], reward)
        np.copyto(v["term"], term)
        self.clock += 1
        if self.clock >= self.due or self.trunc_set:
            self._truncations(None)
        if self.info_terms:
            for row, val in zip(v["terms"], self.reward_terms(bb.sensordata, self.a).values()):
                np.copyto(row, val)
        if self.trunc_set or np.count_nonzero(term):
            if same_step:
                ended = (np.flatnonzero(v["term"] | v["trunc"]) if self.trunc_set else np.flatnonzero(term)).tolist()
                obs, final = v["obs"], v["final_obs"]
                for r in ended:
                    final[r] = obs[r]
                self._resets(ended)

    def _truncations(self, stepped: np.ndarray | None) -> None:
        """``v["trunc"]``: the stepped rows whose episode reached the horizon (computed only when one is due)."""
        v = self.v
        if self.clock >= self.due:
            self.due = int(self.start.min()) + self.horizon  # was a lower bound; now exact
        if self.clock >= self.due:
            trunc = np.greater_equal(self.clock - self.start, self.horizon, out=v["trunc"])
            if stepped is not None:
                trunc &= stepped
            self.trunc_set = True
        elif self.trunc_set:
            v["trunc"][:] = False
            self.trunc_set = False

    def _step_masked(self, stepping: np.ndarray, resets: list[int]) -> None:
        """NEXT_STEP / DISABLED with some envs out: step only ``stepping``; rows out keep their clock."""
        v, bb = self.v, self.bb
        rows = np.flatnonzero(stepping)
        out = np.flatnonzero(~stepping)
        kept = v["obs"][out].copy()
        if rows.size:
            np.clip(v["actions"], -1.0, 1.0, out=self.a)
            if not bb.plain_clip:
                self._controls(rows)
            bb.sim.step(self.ids[rows], 1, STAGE_VEL)
            reward, term = self.plan()
            v["obs"][out] = kept  # rows out were not stepped: their observation stays
            v["reward"][:] = np.where(stepping, reward, 0.0)
            v["term"][:] = term & stepping
            if self.info_terms:
                for row, val in zip(v["terms"], self.reward_terms(bb.sensordata, self.a).values()):
                    row[:] = val
        else:
            v["reward"][:], v["term"][:] = 0.0, False
        self.start[out] += 1  # an env out of the step does not age (due stays a lower bound)
        self.clock += 1
        self._truncations(stepping)
        self._resets(resets)

    def _controls(self, rows: np.ndarray | None) -> None:
        """``data.ctrl`` of the stepping rows from their clipped actions (module doc: motor noise)."""
        bb, a = self.bb, self.a
        idx = np.arange(self.k) if rows is None else rows
        if self.noise is not None:
            bb.ctrl[idx] = a[idx] + self.noise.rows(idx, self.rngs)
            return
        for r in idx.tolist():
            bb.ctrl[r] = np.asarray(self.body.ctrl_from_action(a[r], self.rngs[r]), dtype=np.float64).reshape(-1)


_CMDS = {b"r": 1, b"A": 2, b"N": 3, b"s": 4}  # command codes: reset; step every env SAME_STEP / other
                                             # modes; step the do_step rows and reset the do_reset rows
_RESET, _STEP_SAME, _STEP_MASKED = _CMDS[b"r"], _CMDS[b"A"], _CMDS[b"s"]


class _ShareWorker:
    """A worker process's handler (:class:`tasks.ipc.WorkerPool`): its share of the envs, one command at a time."""

    def __init__(self, w: int, layout: Layout, block_ref: Any, body: Body, horizon: int, bounds: list[int],
                 seed: int | None, info_terms: bool, fast: bool) -> None:
        self._keep, buf = SharedBlock.attach(block_ref)
        self.share = _Share(body, horizon, bounds[w + 1], bounds[w + 2], seed, layout.views(buf), info_terms, fast)
        self.idle = self.share.top_up

    def handle(self, code: int, payload: Any) -> None:
        self.share.run(code)


def share_bounds(n: int, workers: int, parent_weight: float = PARENT_WEIGHT) -> list[int]:
    """Row bounds of the shares: share 0 (the calling process, which also runs the Gymnasium API and the
    infos while the workers idle) gets ``parent_weight`` times a worker's envs; the rest split evenly."""
    if workers <= 1:
        return [0, n]
    k0 = max(1, min(n - (workers - 1), int(round(n * parent_weight / (parent_weight + workers - 1)))))
    rest = n - k0
    return [0] + [k0 + rest * w // (workers - 1) for w in range(workers)]


def _check_arguments(n: Any, seed: Any, workers: Any, autoreset_mode: Any, horizon: Any,
                     spin_s: Any) -> tuple[int, AutoresetMode]:
    """(worker count, autoreset mode) of :class:`ThesisVectorEnv`'s arguments; a ValueError names a bad one."""
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 1:
        raise ValueError(f"argument 'n'={n!r} must be a positive int (the number of envs)")
    if seed is not None and not (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0):
        raise ValueError(f"argument 'seed'={seed!r} must be a non-negative int or None")
    w = default_workers() if workers is None else workers
    if not isinstance(w, (int, np.integer)) or isinstance(w, bool) or w < 1:
        raise ValueError(f"argument 'workers'={workers!r} must be a positive int or None (all cores)")
    mode = _MODES.get(autoreset_mode, autoreset_mode) if isinstance(autoreset_mode, str) else autoreset_mode
    if mode not in tuple(AutoresetMode):
        raise ValueError(f"argument 'autoreset_mode'={autoreset_mode!r} is not allowed; allowed values: "
                         f"{[m.value for m in AutoresetMode]}, their names (e.g. 'same_step') or "
                         f"gymnasium.vector.AutoresetMode members")
    if not isinstance(horizon, (int, np.integer)) or horizon < 1:
        raise ValueError(f"argument 'horizon'={horizon!r} must be a positive int")
    if not (isinstance(spin_s, (int, float)) and 0.0 <= spin_s <= 1.0):
        raise ValueError(f"argument 'spin_s'={spin_s!r} must be a number of seconds in [0, 1]")
    return int(w), mode


def _close_pool(pool: WorkerPool | None, block: SharedBlock) -> None:
    """Stop the workers, then free the shared block (a finalizer: holds no reference to the env)."""
    if pool is not None:
        pool.close()
    block.release()


class ThesisVectorEnv(gymnasium.vector.VectorEnv):
    """``num_envs`` copies of a thesis body as a Gymnasium vector env (see the module doc for the semantics).

    Made by :func:`make_vector_env`. Spaces are the single env's (float64 observations, a float32
    ``Box(-1, 1)`` action space); actions of any float dtype are cast to float64, not rounded to float32,
    exactly as ``BodyEnv.step`` does. ``ipc``: the workers' transport (module doc: fast and portable path);
    ``timer``: a :class:`tasks.lockstep.StepTimer` that times the parts of this process's share (perf).
    """

    def __init__(self, body: Body, n: int, seed: int | None, *, horizon: int, workers: int | None = None,
                 meter: Any = None, autoreset_mode: AutoresetMode | str = AutoresetMode.SAME_STEP,
                 info_terms: bool = True, spin_s: float = SPIN_S, name: str | None = None,
                 ipc: str | None = None, timer: StepTimer | None = None) -> None:
        w, mode = _check_arguments(n, seed, workers, autoreset_mode, horizon, spin_s)
        self.body, self.num_envs, self.horizon = body, int(n), int(horizon)
        self.workers = min(int(w), self.num_envs)
        self.autoreset_mode, self.meter, self.info_terms = mode, meter, bool(info_terms)
        self._limited = meter is not None and hasattr(meter, "left")   # a meter with a budget to enforce
        self.spin_s = float(spin_s)
        self.ipc = resolve_ipc(ipc)
        self.name = name or getattr(body, "harness_name", type(body).__name__)
        self._make_spaces(seed)
        self._start(seed, timer)
        self._actions = self._v["actions"]
        self._all_true = np.ones((max(1, len(self.term_names)), self.num_envs), dtype=bool)
        self._ended = np.zeros(self.num_envs, dtype=bool)   # episode over, no reset yet (NEXT_STEP / DISABLED)
        self._needs_reset = True

    def _make_spaces(self, seed: int | None) -> None:
        """The single env's spaces, their batches, and the info terms' names (from one evaluation of the
        body's reward terms)."""
        body = self.body
        self.metadata = {"autoreset_mode": self.autoreset_mode, "render_modes": []}
        self.single_observation_space = spaces.Box(-np.inf, np.inf, shape=(body.obs_dim,), dtype=np.float64)
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(body.act_dim,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        if seed is not None:
            self.action_space.seed(int(seed))
        with np.errstate(all="ignore"):
            probe = np.zeros((1, body.make_model().nsensordata))
            self.term_names = [f"reward_{k}" for k in body.reward_terms(probe, np.zeros((1, body.act_dim)))]

    def _start(self, seed: int | None, timer: StepTimer | None) -> None:
        """The shared block, the worker processes with their shares, and this process's share (share 0)."""
        body, fast = self.body, self.ipc == "fast"
        layout = _layout(self.num_envs, body.obs_dim, body.act_dim, len(self.term_names))
        bounds = share_bounds(self.num_envs, self.workers)
        self._pool: WorkerPool | None = None
        if self.workers > 1:
            # anonymous shared memory where the workers are forked, else one they open by name
            forked = "fork" in mp.get_all_start_methods()
            self._block = SharedBlock.anonymous(layout.nbytes) if forked else SharedBlock.named(layout.nbytes)
            self._pool = WorkerPool(self.workers - 1, _ShareWorker,
                                    (layout, self._block.ref, body, self.horizon, bounds, seed, self.info_terms, fast),
                                    ipc=self.ipc, spin_s=self.spin_s, what="vector env worker",
                                    start_method="fork" if forked else None)
            self._finalizer = weakref.finalize(self, _close_pool, self._pool, self._block)
        else:
            self._block = SharedBlock.anonymous(layout.nbytes)
            self._finalizer = weakref.finalize(self, _close_pool, None, self._block)
        self._v = layout.views(self._block.buf)
        try:
            try:
                self._share = _Share(body, self.horizon, 0, bounds[1], seed, self._v, self.info_terms, fast, timer)
            finally:
                if self._pool is not None:
                    self._pool.started()  # the workers' "ready" (raises if one failed)
        except BaseException:
            self._finalizer()
            raise

    @property
    def _procs(self) -> list[Any]:
        """The worker processes (none with one worker)."""
        return [] if self._pool is None else self._pool.procs

    def _run(self, cmd: bytes) -> None:
        """Command ``cmd`` on every share: the workers' first, then this process's, then every reply."""
        code = _CMDS[cmd]
        if self._pool is None:
            self._share.run(code)
            return
        self._pool.send(code)
        try:
            self._share.run(code)
        finally:
            self._pool.replies(self._share.top_up)

    # -- Gymnasium API --------------------------------------------------------------------------------
    @property
    def ended(self) -> np.ndarray:
        """Envs whose episode ended and that wait for a reset (NEXT_STEP: the next step; DISABLED: a reset_mask)."""
        return self._ended.copy()

    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every env (or those in ``options["reset_mask"]``); ``seed``: None, int (env i: seed + i) or a list."""
        self._check_open()
        n, v = self.num_envs, self._v
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"reset: 'seed' has {len(seeds)} entries; expected num_envs={n}")
        for s in seeds:
            if s is not None and not (isinstance(s, (int, np.integer)) and s >= 0):
                raise ValueError(f"reset: seed {s!r} must be a non-negative int or None")
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if options:
            raise ValueError(f"reset: unknown options {sorted(options)}; allowed: ['reset_mask']")
        if mask is None:
            mask = np.ones(n, dtype=bool)
        else:
            if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (n,):
                raise ValueError(f"reset: options['reset_mask'] must be a numpy bool array of shape ({n},)")
            if not mask.any():
                raise ValueError("reset: options['reset_mask'] must contain at least one True value")
            if self._needs_reset and not mask.all():
                raise ValueError("reset: the first reset must reset every env (no reset_mask)")
        v["do_reset"][:] = mask
        v["has_seed"][:] = [s is not None for s in seeds]
        v["seed"][:] = [0 if s is None else s for s in seeds]
        self._run(b"r")
        self._ended[mask] = False
        self._needs_reset = False
        return v["obs"].copy(), {}

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every env with its row of ``actions`` ``(num_envs, act_dim)``; see the module doc for autoresets."""
        if self._needs_reset:
            self._check_open()
            raise RuntimeError("ThesisVectorEnv.step called before reset()")
        v, n, mode = self._v, self.num_envs, self.autoreset_mode
        act = self._actions
        try:
            act[...] = actions  # cast to float64 (as BodyEnv.step does), no rounding
        except ValueError:
            a = np.asarray(actions, dtype=np.float64)
            if a.size != act.size:
                raise ValueError(f"step: actions have shape {np.shape(actions)}; expected {act.shape}") from None
            act[...] = a.reshape(act.shape)
        ended = self._ended
        if self._limited:
            live = n if mode is AutoresetMode.SAME_STEP else n - int(np.count_nonzero(ended))
            left = self.meter.left
            if self.meter.exhausted or (live and left is not None and left < live):
                return self._budget_step(live, left)
        if mode is AutoresetMode.SAME_STEP:
            self._run(b"A")
            if self.meter is not None:
                self.meter.add(n)
            term, trunc = v["term"].copy(), v["trunc"].copy()
            if self._limited and self.meter.exhausted:
                return self._budget_end(np.ones(n, dtype=bool), None, term, trunc)
            # (count_nonzero: one C call; the ends are rare)
            done = term | trunc if np.count_nonzero(term) or np.count_nonzero(trunc) else None
            return v["obs"].copy(), v["reward"].copy(), term, trunc, self._infos(None, done)
        if not np.count_nonzero(ended):
            stepped, cmd = n, b"N"
        else:
            np.logical_not(ended, out=v["do_step"])
            v["do_reset"][:] = ended if mode is AutoresetMode.NEXT_STEP else False
            stepped, cmd = n - int(np.count_nonzero(ended)), b"s"
        self._run(cmd)
        if self.meter is not None and stepped:
            self.meter.add(stepped)
        term, trunc = v["term"].copy(), v["trunc"].copy()
        if self._limited and self.meter.exhausted:
            return self._budget_end(~ended, None if cmd != b"s" else v["do_step"].copy(), term, trunc)
        done = term | trunc
        if mode is AutoresetMode.NEXT_STEP:
            self._ended = done
        else:
            self._ended = ended | done
        infos = self._infos(None if cmd != b"s" else v["do_step"].copy(), None)
        return v["obs"].copy(), v["reward"].copy(), term, trunc, infos

    def _budget_step(self, live: int, left: int | None):
        """A step the meter's budget cannot pay for every env that would step (module doc: Metering):
        refused on an exhausted meter, else only the first ``left`` of them step, and the budget ends
        every running episode."""
        if self.meter.exhausted:
            self.meter.refuse(max(1, live), "a step of this vector env" + (f" ({live} running envs)" if live else ""))
        v, n = self._v, self.num_envs
        running = np.ones(n, dtype=bool) if self.autoreset_mode is AutoresetMode.SAME_STEP else ~self._ended
        stepping = np.zeros(n, dtype=bool)
        stepping[np.flatnonzero(running)[:left]] = True
        v["do_step"][:] = stepping
        v["do_reset"][:] = False   # nothing is reset: the budget has no next episode
        self._run(b"s")
        self.meter.add(int(left))
        v["terms"][:, ~stepping] = 0.0   # the envs out of the step have no reward terms
        return self._budget_end(running, stepping, v["term"].copy(), v["trunc"].copy())

    def _budget_end(self, running: np.ndarray, stepped: np.ndarray | None, term: np.ndarray,
                    trunc: np.ndarray):
        """The results of the step at which the meter reached its budget: every ``running`` episode the
        env did not end itself is truncated by the budget (``infos["budget_truncated"]``) and not reset."""
        v, n = self._v, self.num_envs
        cut = running & ~(term | trunc)
        trunc = trunc | cut
        if self.autoreset_mode is AutoresetMode.SAME_STEP:
            rows = np.flatnonzero(cut if stepped is None else running)   # partial step: nobody was reset
            v["final_obs"][rows] = v["obs"][rows]
            infos = self._infos(stepped, running)
        else:
            self._ended = self._ended | running
            infos = self._infos(stepped, None)
        infos[BUDGET_EXHAUSTED], infos["_" + BUDGET_EXHAUSTED] = np.ones(n, dtype=bool), np.ones(n, dtype=bool)
        infos[BUDGET_TRUNCATED], infos["_" + BUDGET_TRUNCATED] = cut, np.ones(n, dtype=bool)
        return v["obs"].copy(), v["reward"].copy(), term, trunc, infos

    def _infos(self, stepped: np.ndarray | None, ended: np.ndarray | None) -> dict[str, Any]:
        """The infos ``SyncVectorEnv`` builds from the single envs' infos: ``reward_<name>`` of the envs
        that stepped (``stepped``, None = all) and did not end (SAME_STEP, ``ended``), then final_*."""
        infos: dict[str, Any] = {}
        n, terms = self.num_envs, self._v["terms"]
        show = stepped
        if ended is not None:
            show = ~ended if stepped is None else stepped & ~ended
        if self.info_terms and (show is None or show.any()):
            vals = terms.copy()  # one copy; each info array is a row of it
            if show is None:
                masks = self._all_true.copy()
            else:
                vals[:, ~show] = 0.0
                masks = np.broadcast_to(show, vals.shape).copy()
            for i, key in enumerate(self.term_names):
                infos[key], infos["_" + key] = vals[i], masks[i]
        if ended is not None:
            final_obs = np.full(n, None, dtype=object)
            fo = self._v["final_obs"]
            for r in np.flatnonzero(ended).tolist():
                final_obs[r] = fo[r].copy()
            final_info: dict[str, Any] = {}
            if self.info_terms:
                for row, key in zip(terms, self.term_names):
                    final_info[key], final_info["_" + key] = np.where(ended, row, 0.0), ended.copy()
            infos["final_obs"], infos["_final_obs"] = final_obs, ended.copy()
            infos["final_info"], infos["_final_info"] = final_info, ended.copy()
        return infos

    def _check_open(self) -> None:
        if self.closed:
            raise RuntimeError("ThesisVectorEnv is closed")

    def close_extras(self, **kwargs: Any) -> None:
        self._needs_reset = True  # step() now raises "closed"
        self._finalizer()

    def __enter__(self) -> "ThesisVectorEnv":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"ThesisVectorEnv({self.name}, num_envs={self.num_envs}, workers={self.workers})"


def make_vector_env(task: Any, n: int, seed: int | None, *, workers: int | None = None, meter: Any = None,
                    autoreset_mode: AutoresetMode | str = AutoresetMode.SAME_STEP, horizon: int | None = None,
                    info_terms: bool = True, spin_s: float = SPIN_S, ipc: str | None = None) -> ThesisVectorEnv:
    """``n`` batched copies of a thesis task (name, :class:`~tasks.registry.TaskSpec` or :class:`Body`).

    ``horizon`` defaults to the task's (a ``TaskSpec`` with a shorter ``horizon`` truncates there);
    ``workers`` processes (None: all cores, at most ``n``); ``meter.add(k)`` per step;
    ``info_terms=False`` leaves the reward terms out of the infos (fewer numpy calls per step); ``spin_s``:
    seconds each process busy-waits for the other side before it blocks (0: always block); ``ipc``: "auto"
    (None: the ``LOCOBENCH_IPC`` variable, else auto), "fast" or "portable" (module doc).
    """
    if isinstance(task, Body):
        body, name = task, getattr(task, "harness_name", None)
        horizon = int(task.horizon if horizon is None else horizon)
    else:
        from tasks.registry import TaskSpec, get_task
        spec = get_task(task) if isinstance(task, str) else task
        if not isinstance(spec, TaskSpec):
            raise TypeError(f"argument 'task'={task!r} must be a task name, a TaskSpec or a Body")
        body = spec.body()
        if body is None:
            from tasks.registry import THESIS_TASKS
            raise ValueError(f"argument 'task'={spec.name!r} has no Body; the vector env runs the thesis tasks: "
                             f"{sorted(THESIS_TASKS)}")
        name, horizon = spec.name, int(spec.horizon if horizon is None else horizon)
    return ThesisVectorEnv(body, n, seed, horizon=horizon, workers=workers, meter=meter,
                           autoreset_mode=autoreset_mode, info_terms=info_terms, spin_s=spin_s, name=name, ipc=ipc)


_NEUTRAL_WRAPPERS = ("OrderEnforcing", "PassiveEnvChecker")


def body_of_env(env: Any) -> tuple[Body, int] | None:
    """(Body, horizon) of a Gym env that is a :class:`tasks.gym_env.BodyEnv` under only behaviour-neutral
    wrappers (those ``gymnasium.make`` adds), else None (then the vector env would not be the same env)."""
    from tasks.gym_env import BodyEnv
    e, limit = env, None
    while isinstance(e, gymnasium.Wrapper):
        if isinstance(e, gymnasium.wrappers.TimeLimit):
            # truncated once its step count reaches max_episode_steps, whatever `terminated` says: exactly
            # BodyEnv's own rule at its horizon, so the pair is BodyEnv with the smaller horizon
            limit = int(e._max_episode_steps) if limit is None else min(limit, int(e._max_episode_steps))
        elif type(e).__name__ not in _NEUTRAL_WRAPPERS:
            return None
        e = e.env
    if type(e) is not BodyEnv:
        return None
    return e.body, int(e.horizon) if limit is None else min(int(e.horizon), limit)


# --- Stable-Baselines3 (tasks/sb3_vec.py; imported on first use, so this module imports neither SB3 nor torch) ---

def __getattr__(name: str) -> Any:
    if name == "SB3VecEnv":
        from tasks.sb3_vec import sb3_class
        return sb3_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def to_sb3(venv: Any) -> Any:
    """:func:`tasks.sb3_vec.to_sb3`: an SB3 ``VecEnv`` of ``venv``."""
    from tasks.sb3_vec import to_sb3 as _to_sb3
    return _to_sb3(venv)


__all__ = ["BatchedBody", "ThesisVectorEnv", "additive_gaussian_noise_std", "body_of_env",
           "available_cores", "default_workers", "fast_reset_is_exact", "make_vector_env", "reset_fast", "share_bounds", "to_sb3"]
