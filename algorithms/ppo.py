"""PPO as the thesis ran it (section 3.2.2, algorithm 2 of section 4.2, appendix B).

One iteration: collect ``traj_per_batch`` whole trajectories with the Gaussian
policy N(mu(s), sigma), estimate advantages (section 2.3.3: discounted
return-to-go minus V, or GAE), shuffle, then per minibatch one Adam step on the
value net (MSE to the empirical returns) and one on the policy (clipped
surrogate). Repeat until ``max_iterations`` (appendix B's PPO_max_iterations) or
the step budget, whichever comes first.

Choices this file makes (the thesis leaves them open):

* Actions: a ~ N(mu, sigma) with mu the tanh network output clipped to [-1, 1];
  the env receives clip(a, -1, 1) while the log-probability uses the unclipped a.
* Thesis tasks (whole-trajectory batches, algorithm 2): a batch is exactly
  ``traj_per_batch`` episodes, each started from a reset in this batch and run to
  its end; episode ``j`` of batch ``b`` is seeded :func:`episode_seed` ``(env_seed,
  b, j)`` and draws its exploration noise from its own generator, so the numbers
  depend on neither the number of rollout envs nor the processes stepping them.
  By default one env per trajectory (``n_envs`` null = ``traj_per_batch``), all
  stepped together; an env whose episode ended idles (is not stepped) until the
  batch ends. With fewer envs an env that finishes takes the next waiting
  episode.
* Reference tasks (gym/, dmc/): ``n_envs`` envs (null = ``traj_per_batch``) step
  continuously; a batch ends when ``traj_per_batch`` episodes have finished or
  after ``max_steps_per_batch`` steps; unfinished episodes are cut there
  (bootstrapped) and continue in the next batch.
* Hard budget: a batch never takes more steps than the budget (or ``learn``'s
  ``until``) leaves; the episodes it cuts are bootstrapped like a time-limit
  truncation. Time-limit truncation and every cut bootstrap the return with V of
  the observation reached; termination does not.
* The value net has the policy's layer sizes with one output; its hidden layers
  are tanh and its output is linear (returns are not bounded by [-1, 1]). It is
  feed-forward also for RNN policies.
* RNN policies: the hidden state is kept per env during rollouts and stored; the
  update runs truncated BPTT over chunks of ``bptt_len`` consecutive steps of one
  episode, each chunk started from its stored rollout hidden state (so the first
  update's ratios are 1 up to float rounding).
* Rollout inference runs in numpy (in the learner's ``dtype``) on the flat weights,
  one stacked matrix-vector product per env as the EA's lockstep loop does (each
  env's action is independent of the others); values and old log-probabilities
  are computed once per batch in torch under ``no_grad``. ``train`` runs with one torch thread
  (:func:`algorithms.torch_private.torch_scope`): the nets are tiny, so threads only add overhead and
  non-determinism.
* Learner (:mod:`algorithms.ppo_learner`): per minibatch one forward of each net on contiguous slices of
  the batch shuffled once per epoch (the same minibatches as gathering them), one backward of the summed
  losses (the nets share no parameter, so each gets exactly its own loss's gradient) and one fused Adam
  step over each net's parameters held as one contiguous vector (Adam is elementwise: the same update,
  up to float rounding). Batch tensors are converted once per update, the stats stay tensors until its end.
* Hand-written gradients (config ``backward``; FFNN with one sigma per batch: decay mode and burn-in):
  :class:`algorithms.ppo_learner.ManualFFNNLearner` computes each gradient in closed form with the float
  operations autograd uses, in its order, so the numbers are autograd's bit for bit; no graph is recorded
  and the fused Adam kernel is called directly. ``auto`` (the default) takes it only if a start-up
  self-check on a small batch finds it bit-identical to autograd on this torch build, else autograd;
  ``log.meta["ppo_backward"]`` records which ran. ``param`` / ``network`` sigma policy steps and RNN
  policies use autograd.
* sigma modes (section 2.3.4): ``decay`` -- one sigma for all dimensions,
  exponential from ``sigma_start`` at iteration 0 to ``sigma_end`` at iteration
  ``max_iterations - 1`` (appendix B; with ``max_iterations`` null, over the step
  budget instead); ``param`` -- a free learned log-sigma per dimension, outside
  the network (figure 2.8); ``network`` -- ``act_dim`` extra network outputs u in
  [-1, 1] mapped to log sigma in [log sigma_min, log sigma_max] (figure 2.7);
  those rows start with zero weights and a bias giving sigma_start.

:class:`PPO` is also the hybrid's building block: ``PPO(..., init_flat=...)``
loads a mean network, :meth:`PPO.burn_in` trains the value net only, and
:meth:`PPO.learn` runs PPO until a step count.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from algorithms.base import Budget, Method, RunLog, TrainingDiverged
from algorithms.policies import NetworkPolicy, PolicySpec, make_torch_policy
from algorithms.ppo_config import SIGMA_MODES, PPOConfig  # noqa: F401 (SIGMA_MODES: re-exported)
from algorithms.ppo_learner import (AutogradLearner, BatchTensors, Learner, check_backward, choose_learner,
                                    contiguous, make_adam, value_forward)
from algorithms.ppo_learner import ppo_clip_loss  # noqa: F401  (the loss, as tests and users import it from here)
from algorithms.registry import register
from algorithms.torch_private import torch_scope
from algorithms import ppo_rollout
from algorithms.ppo_rollout import Batch, _EnvPool, _VectorPool  # noqa: F401  (algorithms.ppo.Batch: the batch type)

VERSION = "2"

#: Appendix B, tables B.1-B.4, per thesis task: (PPO_max_iterations, PPO_traj_per_batch, simulated steps
#: per trajectory). Table B.4 lists 2000 steps for the humanoid, whose 10 s horizon is 2500.
APPENDIX_B: dict[str, tuple[int, int, int]] = {
    "thesis/double_pendulum": (5000, 16, 6000), "thesis/walker2d": (15000, 32, 2000),
    "thesis/quadruped": (12000, 32, 2500), "thesis/humanoid": (40000, 32, 2000)}
MAX_ITERATIONS: dict[str, int] = {t: it for t, (it, _, _) in APPENDIX_B.items()}


def appendix_b_budget(task: str) -> int:
    """The thesis's env-step budget of ``task``: iterations x trajectories per batch x steps per trajectory
    (an upper bound: trajectories that end early are shorter). The one source of these numbers."""
    if task not in APPENDIX_B:
        raise KeyError(f"no appendix B budget for task {task!r}; thesis tasks: {sorted(APPENDIX_B)}")
    iterations, trajectories, steps = APPENDIX_B[task]
    return iterations * trajectories * steps

#: One line per config key (from the config model, :class:`algorithms.ppo_config.PPOConfig`).
CONFIG_DOC: dict[str, str] = {name: f.description or "" for name, f in PPOConfig.model_fields.items()}


def default_config(task: Any) -> dict:
    """Appendix B defaults for thesis tasks; documented choices for reference tasks."""
    return PPOConfig.defaults_for(task)


def resolve_config(task: Any, config: dict | None) -> dict:
    """Defaults for ``task`` with ``config`` on top; unknown keys and bad values are refused."""
    return PPOConfig.resolve(task, config)


class PPO:
    """A PPO learner bound to a task, a budget and a log (see the module docstring).

    ``init_flat`` (the mean network's flat vector, :class:`PolicySpec` layout)
    replaces the Xavier init; ``curve`` names the curve ``maybe_evaluate`` writes;
    ``env_seed`` seeds the rollout episodes (default ``1000 * seed``); ``eval_tags`` are added
    to every curve point this learner logs (e.g. the hybrid's ``niche_id``). ``rollout_envs`` (thesis
    tasks): "vector" (the batched vector env) or "gym" (one single Gym env per slot, its reference;
    the same numbers). ``backward`` overrides the config key ``backward`` (tests):
    :func:`algorithms.ppo_learner.choose_learner` picks the learner, and ``log.meta["ppo_backward"]``
    records which runs and why. Torch's thread count and global seed are the caller's (``train`` runs in
    :func:`algorithms.torch_private.torch_scope`); no number here depends on torch's global RNG.
    """

    def __init__(self, task: Any, budget: Budget, seed: int, config: dict | None, log: RunLog,
                 init_flat: np.ndarray | None = None, curve: str = "main", env_seed: int | None = None,
                 eval_tags: dict | None = None, rollout_envs: str = "vector", backward: str | None = None) -> None:
        import torch

        self.torch = torch
        self.task, self.budget, self.seed, self.log, self.curve = task, budget, int(seed), log, curve
        self.cfg = cfg = resolve_config(task, config)
        self.rng = np.random.default_rng(seed)
        self.act_dim = int(task.act_dim)
        self.sigma_mode = cfg["sigma_mode"]
        self.spec = PolicySpec.make(cfg["layers"], cfg["policy"], int(cfg["rnn_units"]))
        out = self.act_dim * (2 if self.sigma_mode == "network" else 1)
        # rollout inference: numpy in the learner's precision (module doc)
        self.net_spec = PolicySpec(tuple(self.spec.layers[:-1]) + (out,), self.spec.recurrent, cfg["dtype"])
        self.dtype = getattr(torch, cfg["dtype"])
        self.policy = make_torch_policy(self.net_spec, self.net_spec.xavier(self.rng), dtype=self.dtype)
        self.value = _make_value_net(torch, list(self.spec.layers[:-1]) + [1], self.rng).to(self.dtype)
        self.log_sigma = torch.nn.Parameter(torch.full((self.act_dim,), math.log(cfg["sigma_start"]),
                                                       dtype=self.dtype))
        # the nets' (W, b) in forward order, for the learner's hand-written forward passes
        self._pw = [(self.policy.param(f"l{i}.W"), self.policy.param(f"l{i}.b"))
                    for i in range(len(self.net_spec.layers) - 1)]
        self._vw = [(m.weight, m.bias) for m in self.value if isinstance(m, torch.nn.Linear)]
        if self.sigma_mode == "network":
            self._init_sigma_rows()
        if init_flat is not None:
            self.init_mean_from_flat(init_flat)
        self._make_optimizers()
        self._sync_numpy()
        self.venv = None    # reference tasks: an SB3 VecEnv stepped continuously
        self._pool = None   # thesis tasks: per-slot rollout envs (whole-trajectory batches)
        self.episodic = getattr(task, "kind", None) == "thesis"
        if rollout_envs not in ("vector", "gym"):
            raise ValueError(f"argument 'rollout_envs'={rollout_envs!r} is not allowed; allowed values: ['vector', 'gym']")
        self.rollout_envs = rollout_envs
        self.backward = (check_backward(cfg["backward"]) if backward is None else
                         check_backward(backward, what="argument 'backward'"))
        self._autograd = AutogradLearner(self, recurrent=bool(self.spec.recurrent))
        self._manual, self.backward_used = choose_learner(self.backward, self, tuple(self.net_spec.layers),
                                                          bool(self.spec.recurrent))
        log.meta["ppo_backward"] = self.backward_used   # the run's provenance: which learner ran, and why
        self.n_envs = int(cfg["n_envs"] or cfg["traj_per_batch"])
        self.env_seed = 1000 * self.seed if env_seed is None else int(env_seed)
        self.eval_tags = dict(eval_tags or {})
        self.iteration = 0
        self.n_batches = 0   # batches collected (burn-in included); seeds the episodes
        self._span: tuple[int, int] | None = None
        self._until: int | None = None
        #: where :meth:`learn` offers its state after each iteration (the ppo method's ``train`` sets the
        #: run's checkpoint; a PPO inside another method, the hybrid's candidates, offers nothing)
        self.checkpoint: Any = None

    # -- parameters -----------------------------------------------------------
    def _make_optimizers(self) -> None:
        """One Adam over two parameter groups, each one contiguous vector (policy [+ log-sigma]; value net),
        fused where torch can: Adam is elementwise, so this is the per-parameter update with less overhead."""
        torch, cfg = self.torch, self.cfg
        if not hasattr(self, "_pol_flat"):
            self._pol_flat = contiguous(torch, list(self.policy.parameters())
                                        + ([self.log_sigma] if self.sigma_mode == "param" else []))
            self._val_flat = contiguous(torch, list(self.value.parameters()))
        self._pol_params, self._val_params = [self._pol_flat], [self._val_flat]
        self.opt = make_adam(torch, self._pol_flat, self._val_flat, float(cfg["lr"]),
                             float(cfg["value_lr"] or cfg["lr"]), float(cfg["adam_eps"]),
                             tuple(float(b) for b in cfg["adam_betas"]))

    def _sigma_u0(self) -> float:
        lo, hi = math.log(self.cfg["sigma_min"]), math.log(self.cfg["sigma_max"])
        return 2.0 * (math.log(self.cfg["sigma_start"]) - lo) / (hi - lo) - 1.0

    def _init_sigma_rows(self) -> None:
        """Network mode: sigma rows of the last layer get zero weights and bias atanh(u0) -> sigma_start."""
        last = len(self.net_spec.layers) - 2
        with self.torch.no_grad():
            self.policy.param(f"l{last}.W")[self.act_dim:] = 0.0
            self.policy.param(f"l{last}.b")[self.act_dim:] = math.atanh(self._sigma_u0())

    def init_mean_from_flat(self, flat: np.ndarray) -> None:
        """Load the mean network from a flat vector in ``self.spec``'s layout (the EA's individuals)."""
        blocks = self.spec.unflatten(np.asarray(flat, dtype=np.float64).reshape(-1))
        with self.torch.no_grad():
            for name, _ in self.spec.shapes():
                p = self.policy.param(name)
                p[: blocks[name].shape[0]] = self.torch.as_tensor(blocks[name], dtype=p.dtype)
        if hasattr(self, "opt"):
            self._make_optimizers()
            self._sync_numpy()

    def mean_flat(self) -> np.ndarray:
        """The mean network's flat vector (``self.spec`` layout; network-mode sigma rows dropped)."""
        return np.concatenate([self.policy.param(name).detach()[: shape[0]].double().reshape(-1).numpy()
                               for name, shape in self.spec.shapes()])

    def deterministic_policy(self) -> NetworkPolicy:
        """sigma = 0: the mean network as a :class:`NetworkPolicy` (what is evaluated and returned)."""
        return NetworkPolicy(self.spec, self.mean_flat(), meta={"method": "ppo", "sigma_mode": self.sigma_mode})

    def _sync_numpy(self) -> None:
        """Copy the policy weights to numpy (in the rollout dtype) for rollout inference."""
        dt = self.net_spec.np_dtype
        if getattr(self, "_np", None) is None:
            self._np = {n: np.zeros(shape, dtype=dt) for n, shape in self.net_spec.shapes()}
            self._plans: dict[int, Any] = {}   # forward plans by row count, reading self._np in place
        for n, _ in self.net_spec.shapes():
            self._np[n][...] = self.policy.param(n).detach().numpy()
        self._np_log_sigma = self.log_sigma.detach().double().numpy().copy()

    # -- sigma ------------------------------------------------------------------
    def sigma_at_iteration(self, k: int) -> float:
        """Decay mode, appendix B: sigma_start * (sigma_end / sigma_start) ** (k / (max_iterations - 1))."""
        s0, s1 = float(self.cfg["sigma_start"]), float(self.cfg["sigma_end"])
        n = int(self.cfg["max_iterations"])
        frac = min(1.0, max(0.0, k / max(1, n - 1)))
        return s0 * (s1 / s0) ** frac

    def sigma_at(self, step: int) -> float:
        """Decay mode without ``max_iterations``: the same exponential over the step span instead."""
        s0, s1 = float(self.cfg["sigma_start"]), float(self.cfg["sigma_end"])
        a, b = self._span or (0, int(self.budget.env_steps))
        frac = min(1.0, max(0.0, (step - a) / max(1, b - a)))
        return s0 * (s1 / s0) ** frac

    def _decay_sigma(self) -> float:
        if self.cfg["max_iterations"] is not None:
            return self.sigma_at_iteration(self.iteration)
        return self.sigma_at(self.budget.meter.count)

    def _split_out(self, out):
        """Network output -> (mean, log_sigma or None); works for numpy and torch."""
        if self.sigma_mode != "network":
            return out, None
        lo, hi = math.log(self.cfg["sigma_min"]), math.log(self.cfg["sigma_max"])
        mu, u = out[..., : self.act_dim], out[..., self.act_dim:]
        return mu, lo + (u + 1.0) * 0.5 * (hi - lo)

    # -- rollouts (algorithms/ppo_rollout.py) ---------------------------------
    def _np_forward(self, obs: np.ndarray, h: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        return ppo_rollout.np_forward(self, obs, h)

    def _step_cap(self) -> int:
        return ppo_rollout.step_cap(self)

    def _fixed_sigma(self, sigma: float | None) -> np.ndarray | None:
        return ppo_rollout.fixed_sigma(self, sigma)

    def collect(self, sigma: float | None = None) -> Batch | None:
        """One batch with the stochastic policy, advantages estimated (:func:`algorithms.ppo_rollout.collect`)."""
        return ppo_rollout.collect(self, sigma)

    def _ensure_pool(self):
        return ppo_rollout.ensure_pool(self)

    def _collect_episodes(self, fixed: np.ndarray | None):
        return ppo_rollout.collect_episodes(self, fixed)

    def _ensure_env(self) -> None:
        ppo_rollout.ensure_env(self)

    def _collect_continuing(self, fixed: np.ndarray | None):
        return ppo_rollout.collect_continuing(self, fixed)

    def _values(self, obs: np.ndarray) -> np.ndarray:
        with self.torch.no_grad():
            return self._value_forward(self.torch.as_tensor(obs, dtype=self.dtype)).double().numpy()

    # -- update -----------------------------------------------------------------
    def _value_forward(self, x):
        """V(s) on (B, in) tensors (:func:`algorithms.ppo_learner.value_forward`)."""
        return value_forward(self.torch, self._vw, x)

    def _learner(self, sigma: float | None, policy: bool) -> Learner:
        """The learner of one update: the manual fast path where it applies (FFNN, one constant ``sigma``;
        a policy step also only in decay mode: 'param' / 'network' steps train sigma parameters), else
        autograd."""
        if self._manual is not None and sigma is not None and (not policy or self.sigma_mode == "decay"):
            return self._manual
        return self._autograd

    def update(self, batch: Batch, policy: bool = True) -> dict[str, float]:
        """Shuffle, then per minibatch one value step and (if ``policy``) one clipped-surrogate step; the
        batch's mean losses and stats."""
        torch = self.torch
        tensors = BatchTensors.of(torch, batch, self.dtype)
        v_rows, p_rows = self._learner(batch.sigma, policy).update(batch, tensors, batch.sigma, policy)
        out = {"value_loss": float(torch.stack(v_rows).double().mean())}
        if p_rows:
            p = torch.stack(p_rows).double().mean(0).tolist()
            out.update(zip(("policy_loss", "entropy", "approx_kl", "clip_fraction"), p))
        self._check_finite(out)
        self._sync_numpy()
        return out

    def _check_finite(self, stats: dict[str, float]) -> None:
        bad = [k for k, v in stats.items() if not math.isfinite(v)]
        params = list(self.policy.parameters()) + list(self.value.parameters()) + [self.log_sigma]
        if bad or not all(bool(self.torch.isfinite(p).all()) for p in params):
            raise TrainingDiverged(f"ppo: non-finite {bad or 'parameters'} at iteration {self.iteration}, "
                                   f"env_steps={self.budget.meter.count}")

    def current_sigma(self) -> float:
        if self.sigma_mode == "decay":
            return self._decay_sigma()
        if self.sigma_mode == "param":
            return float(np.exp(self._np_log_sigma).mean())
        return float("nan")

    # -- phases -----------------------------------------------------------------
    def burn_in(self, n_iterations: int, sigma: float) -> None:
        """Collect ``n_iterations`` batches with a fixed ``sigma`` and train the value net only.

        The policy's parameters (and its optimizer state) are untouched.
        """
        for _ in range(int(n_iterations)):
            if self.budget.spent():
                break
            batch = self.collect(sigma=sigma)
            if batch is None:
                break
            stats = self.update(batch, policy=False)
            self.log.scalars(iteration=self.iteration, burn_in=1.0, sigma=float(sigma), batch_steps=batch.n,
                             episodes=len(batch.episode_returns), **stats,
                             **_ret_stats(batch))
            self.log.maybe_evaluate(self.deterministic_policy(), curve=self.curve, phase="burn_in",
                                    **self.eval_tags)

    def learn(self, until: int | None = None) -> NetworkPolicy:
        """PPO iterations until ``max_iterations``, the meter reaching ``until`` (default: the budget) or
        the budget being spent; no batch passes either step limit.

        Without ``max_iterations`` the decay schedule spans from the meter at the first call to ``until``
        (or the budget).
        """
        if self._span is None:
            self._span = (int(self.budget.meter.count), int(until if until is not None else self.budget.env_steps))
        self._until = None if until is None else int(until)
        max_it = self.cfg["max_iterations"]
        self.log.maybe_evaluate(self.deterministic_policy(), curve=self.curve, iteration=self.iteration,
                                **self.eval_tags)
        while (not self.budget.spent() and (until is None or self.budget.meter.count < until)
               and (max_it is None or self.iteration < int(max_it))):
            sigma = self.current_sigma()
            batch = self.collect()
            if batch is None:
                break
            stats = self.update(batch)
            self.iteration += 1
            row = {"sigma": sigma} if math.isfinite(sigma) else {}
            self.log.scalars(iteration=self.iteration, batch_steps=batch.n, episodes=len(batch.episode_returns),
                             **row, **stats, **_ret_stats(batch))
            self.log.maybe_evaluate(self.deterministic_policy(), curve=self.curve, iteration=self.iteration,
                                    **self.eval_tags)
            if self.checkpoint is not None and self.episodic:   # whole-trajectory batches: nothing in flight
                self.checkpoint.offer(self.state_dict)
        return self.deterministic_policy()

    def state_dict(self) -> dict[str, Any]:
        """Everything the next iterations read, for a checkpoint: both nets' weights (and log-sigma), Adam's
        state, the generator and the counters. Thesis tasks only: their batches hold no episode in flight and
        every episode is seeded from the batch counter, so the rollout envs carry no state between batches."""
        return {"pol": self._pol_flat.detach().clone(), "val": self._val_flat.detach().clone(),
                "log_sigma": self.log_sigma.detach().clone(), "opt": self.opt.state_dict(), "rng": self.rng,
                "iteration": self.iteration, "n_batches": self.n_batches, "span": self._span}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`state_dict` (a fresh optimizer holding the saved Adam state)."""
        with self.torch.no_grad():
            self._pol_flat.copy_(state["pol"])
            self._val_flat.copy_(state["val"])
            self.log_sigma.copy_(state["log_sigma"])
        self._make_optimizers()
        self.opt.load_state_dict(state["opt"])
        self.rng, self.iteration, self.n_batches = state["rng"], int(state["iteration"]), int(state["n_batches"])
        self._span = None if state["span"] is None else tuple(state["span"])
        self._sync_numpy()

    def close(self) -> None:
        """Close the rollout envs and end the rollout actors of a spread run, if any."""
        from algorithms import ppo_rollout_ray

        ppo_rollout_ray.close(self)
        for name in ("venv", "_pool"):
            env = getattr(self, name)
            if env is not None:
                env.close()
                setattr(self, name, None)


def _ret_stats(batch: Batch) -> dict[str, float]:
    if not batch.episode_returns:
        return {}
    return {"train_return_mean": float(np.mean(batch.episode_returns)),
            "train_length_mean": float(np.mean(batch.episode_lengths))}


def _make_value_net(torch: Any, layers: list[int], rng: np.random.Generator):
    """The value net (figure 2.9): tanh hidden layers, linear scalar output, Xavier init, zero biases."""
    mods: list = []
    for i, (a, b) in enumerate(zip(layers[:-1], layers[1:])):
        lin = torch.nn.Linear(a, b)
        bound = math.sqrt(6.0 / (a + b))
        with torch.no_grad():
            lin.weight.copy_(torch.as_tensor(rng.uniform(-bound, bound, size=(b, a)), dtype=torch.float32))
            lin.bias.zero_()
        mods.append(lin)
        if i < len(layers) - 2:
            mods.append(torch.nn.Tanh())
    return torch.nn.Sequential(*mods)


def train(task: Any, budget: Budget, seed: int, config: dict, log: RunLog) -> NetworkPolicy:
    """PPO (algorithm 2) through the method contract, with one torch thread and torch seeded by ``seed``,
    both restored afterwards (:func:`torch_scope`)."""
    with torch_scope(threads=1, seed=seed):
        ppo = PPO(task, budget, seed, config, log)
        try:
            saved = log.checkpoint.restore() if ppo.episodic else None   # a resumed run: its last iteration
            if saved is not None:
                ppo.load_state_dict(saved)
            ppo.checkpoint = log.checkpoint
            policy = ppo.learn()
            # this attempt's local batches (a resumed run: those after its checkpoint), for perf cluster's check
            log.meta["ppo_rollout_local"] = {k: round(v, 4) for k, v in getattr(ppo, "local_rollout", {}).items()}
            return policy
        finally:
            ppo.close()


def run_id_config(cfg: dict) -> dict:
    """``Method.run_id_config``: the resolved config without ``backward`` unless it is 'manual'. 'autograd'
    is the reference; 'auto' takes the hand-written path only where a start-up self-check found it equal to
    autograd bit for bit (on a 130-sample batch; the path that ran is in provenance), so both keep the run
    ids of before the key existed; a forced 'manual' skips the check and may change numbers."""
    return {k: v for k, v in cfg.items() if k != "backward" or v == "manual"}


METHOD = register(Method(name="ppo", checkpoints=True, train=train, config_model=PPOConfig,
                         run_id_config=run_id_config,
                         description="PPO as in the thesis (algorithm 2, appendix B; clip 0.2, MC advantages, "
                                     "sigma decay 0.5 -> 0.2)", version=VERSION))
