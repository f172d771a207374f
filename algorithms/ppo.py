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
  are computed once per batch in torch under ``no_grad``. ``torch.set_num_threads(1)``:
  the nets are tiny, so threads only add overhead and non-determinism.
* Learner: per minibatch one forward of each net on contiguous slices of the
  batch shuffled once per epoch (the same minibatches as gathering them), one
  backward of the summed losses (the nets share no parameter, so each gets
  exactly its own loss's gradient) and one fused Adam step over each net's
  parameters held as one contiguous vector (Adam is elementwise: the same update,
  up to float rounding). Batch tensors are converted once per update, the stats
  stay tensors until its end. Measured (``locobench perf ppo --learner-only``,
  walker2d, 65536 samples, under load): 19-23k samples per CPU second before,
  36-49k after.
* Hand-written gradients (the default ``backward="manual"``, FFNN with one sigma
  per batch: decay mode and burn-in): the minibatch step computes each gradient
  in closed form with the float operations autograd uses, in its order, so the
  numbers are autograd's bit for bit (tests compare every parameter and stat, and
  whole runs; 18 quick-profile PPO and hybrid runs re-made with it equal the
  shipped reference runs, curves and weights); no graph is recorded, the stats
  come once per epoch from per-sample buffers, and the fused Adam kernel is called
  without ``Optimizer.step``'s Python. Measured on an idle 2-core VM
  (``locobench perf ppo --task thesis/walker2d --learner-only``): 78.6k samples/s
  with autograd, 211k with it. ``param`` / ``network`` sigma and RNN policies use
  autograd.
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

Version history: 1 -- first version. 2 -- machine-independent (``n_envs`` no
longer defaults to the host's cores), ``max_iterations``, sigma decayed per
iteration, whole-trajectory batches with per-episode seeds on thesis tasks, hard
budget, fused learner step.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from algorithms.advantages import estimate
from algorithms.base import BUDGET_TRUNCATED, Budget, Method, RunLog, TrainingDiverged, merge_config
from algorithms.metering import own_ends
from algorithms.policies import NetworkPolicy, PolicySpec, forward_plan, make_torch_policy
from algorithms.population_eval import episode_seed
from algorithms.registry import register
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

#: One line per config key (the CLI's --help and the docs read this).
CONFIG_DOC: dict[str, str] = {
    "policy": "policy network: 'ffnn' or 'rnn' (an Elman layer of rnn_units after the input)",
    "rnn_units": "Elman recurrent units for policy 'rnn' (figure 6.2: 16)",
    "layers": "policy layer sizes (inputs, hidden..., outputs); appendix B, or (obs, 64, 64, act) for reference tasks",
    "lr": "Adam learning rate of policy and value net (appendix B: 1e-4 pendulum, 5e-5 others; 3e-4 reference tasks)",
    "value_lr": "Adam learning rate of the value net; null = lr",
    "adam_eps": "Adam epsilon (appendix B: 1e-6)",
    "adam_betas": "Adam (beta1, beta2) (appendix B: 0.9, 0.999)",
    "max_iterations": "PPO iterations at most, and the span of the sigma decay (appendix B PPO_max_iterations: "
                      "5000 pendulum, 15000 walker2d, 12000 quadruped, 40000 humanoid; null = until the budget)",
    "traj_per_batch": "trajectories per batch (appendix B: 16 pendulum, 32 others)",
    "max_steps_per_batch": "also end a batch after this many env steps, cutting its episodes (null = no limit)",
    "minibatch": "samples per minibatch (appendix B: 64)",
    "epochs": "passes over each batch (appendix B: 1)",
    "clip": "PPO clip epsilon (section 3.2.2; appendix B: 0.2)",
    "gamma": "reward discount (appendix B: 0.995)",
    "advantage": "advantage estimator: 'mc' (return-to-go minus V, section 2.3.3) or 'gae'",
    "gae_lambda": "GAE lambda (advantage 'gae' only)",
    "normalize_advantages": "normalise advantages to zero mean, unit variance per batch (section 2.3.3)",
    "sigma_mode": "exploration sigma (section 2.3.4): 'decay', 'param' (learned, outside the net) or 'network'",
    "sigma_start": "sigma at the start (decay schedule start; initial sigma for 'param' and 'network')",
    "sigma_end": "sigma at the last iteration (decay mode)",
    "sigma_min": "lowest sigma the 'network' mode can output",
    "sigma_max": "highest sigma the 'network' mode can output",
    "ent_coef": "entropy bonus weight in the policy loss (thesis: 0)",
    "max_grad_norm": "clip each net's gradient norm to this (null = no clipping, the thesis)",
    "bptt_len": "RNN only: truncated-BPTT chunk length in steps",
    "n_envs": "rollout envs; null = traj_per_batch (one env per trajectory; never the host's core count). "
              "Thesis tasks: the numbers do not depend on it",
    "workers": "thesis tasks: processes stepping the vector env (null = its default); the numbers do not depend on it",
    "subprocess_envs": "reference tasks: run the envs in subprocesses (the numbers do not depend on it)",
    "dtype": "torch dtype of the nets and numpy dtype of rollout inference: 'float32' (fast) or 'float64' "
             "(bit-matches the EA's float64 policy)",
}

SIGMA_MODES = ("decay", "param", "network")


def default_config(task: Any) -> dict:
    """Appendix B defaults for thesis tasks; documented choices for reference tasks."""
    thesis = getattr(task, "layers", None) is not None
    pendulum = "double_pendulum" in str(getattr(task, "name", ""))
    layers = list(task.layers) if thesis else [int(task.obs_dim), 64, 64, int(task.act_dim)]
    return {
        "policy": "ffnn", "rnn_units": 16, "layers": layers,
        # Reference tasks: 3e-4 (the common PPO rate for 64x64 nets, RL Zoo / SB3).
        "lr": 1e-4 if pendulum else (5e-5 if thesis else 3e-4), "value_lr": None,
        "adam_eps": 1e-6, "adam_betas": [0.9, 0.999],
        "max_iterations": MAX_ITERATIONS.get(str(getattr(task, "name", ""))),
        "traj_per_batch": APPENDIX_B[str(task.name)][1] if str(getattr(task, "name", "")) in APPENDIX_B else 32,
        # Reference tasks: cap a batch at 4096 steps (32 x 1000-step episodes would be 32k).
        "max_steps_per_batch": None if thesis else 4096,
        "minibatch": 64, "epochs": 1, "clip": 0.2, "gamma": 0.995,
        "advantage": "mc", "gae_lambda": 0.95, "normalize_advantages": True,
        "sigma_mode": "decay", "sigma_start": 0.5, "sigma_end": 0.2, "sigma_min": 0.05, "sigma_max": 1.0,
        "ent_coef": 0.0, "max_grad_norm": None, "bptt_len": 16,
        "n_envs": None, "workers": None, "subprocess_envs": False, "dtype": "float32",
    }


def resolve_config(task: Any, config: dict | None) -> dict:
    """Defaults for ``task`` with ``config`` on top; unknown keys and bad values are refused."""
    cfg = merge_config("ppo", default_config(task), config)
    if cfg["sigma_mode"] not in SIGMA_MODES:
        raise ValueError(f"config 'sigma_mode'={cfg['sigma_mode']!r} is not allowed; allowed values: {list(SIGMA_MODES)}")
    if cfg["advantage"] not in ("mc", "gae"):
        raise ValueError(f"config 'advantage'={cfg['advantage']!r} is not allowed; allowed values: ['mc', 'gae']")
    if cfg["dtype"] not in ("float32", "float64"):
        raise ValueError(f"config 'dtype'={cfg['dtype']!r} is not allowed; allowed values: ['float32', 'float64']")
    for k in ("traj_per_batch", "minibatch", "epochs", "bptt_len"):
        if not _is_int(cfg[k]) or int(cfg[k]) < 1:
            raise ValueError(f"config {k!r}={cfg[k]!r} must be an integer >= 1")
    for k in ("n_envs", "workers", "max_iterations", "max_steps_per_batch"):
        if cfg[k] is not None and (not _is_int(cfg[k]) or int(cfg[k]) < 1):
            raise ValueError(f"config {k!r}={cfg[k]!r} must be null or an integer >= 1")
    for k in ("sigma_start", "sigma_end", "sigma_min", "sigma_max"):
        if not cfg[k] > 0:
            raise ValueError(f"config {k!r}={cfg[k]!r} must be > 0")
    if not cfg["sigma_min"] < cfg["sigma_max"]:
        raise ValueError(f"config 'sigma_min'={cfg['sigma_min']} must be < 'sigma_max'={cfg['sigma_max']}")
    if cfg["sigma_mode"] == "network" and not cfg["sigma_min"] < cfg["sigma_start"] < cfg["sigma_max"]:
        raise ValueError(f"config 'sigma_start'={cfg['sigma_start']} must lie in (sigma_min, sigma_max) "
                         "for sigma_mode 'network'")
    if int(cfg["layers"][0]) != int(task.obs_dim) or int(cfg["layers"][-1]) != int(task.act_dim):
        raise ValueError(f"config 'layers'={cfg['layers']!r} must start with obs_dim={task.obs_dim} "
                         f"and end with act_dim={task.act_dim}")
    return cfg


def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


class PPO:
    """A PPO learner bound to a task, a budget and a log (see the module docstring).

    ``init_flat`` (the mean network's flat vector, :class:`PolicySpec` layout)
    replaces the Xavier init; ``curve`` names the curve ``maybe_evaluate`` writes;
    ``env_seed`` seeds the rollout episodes (default ``1000 * seed``); ``eval_tags`` are added
    to every curve point this learner logs (e.g. the hybrid's ``niche_id``). ``rollout_envs`` (thesis
    tasks): "vector" (the batched vector env) or "gym" (one single Gym env per slot, its reference;
    the same numbers). ``backward``: "manual" (FFNN with one sigma per batch: hand-written gradients,
    :meth:`_update_ffnn_manual`) or "autograd" (its reference; the same numbers, bit for bit).
    """

    def __init__(self, task: Any, budget: Budget, seed: int, config: dict | None, log: RunLog,
                 init_flat: np.ndarray | None = None, curve: str = "main", env_seed: int | None = None,
                 eval_tags: dict | None = None, rollout_envs: str = "vector", backward: str = "manual") -> None:
        import torch

        self.torch = torch
        torch.set_num_threads(1)
        torch.manual_seed(seed)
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
        if backward not in ("manual", "autograd"):
            raise ValueError(f"argument 'backward'={backward!r} is not allowed; allowed values: ['manual', 'autograd']")
        self.backward = backward
        self.n_envs = int(cfg["n_envs"] or cfg["traj_per_batch"])
        self.env_seed = 1000 * self.seed if env_seed is None else int(env_seed)
        self.eval_tags = dict(eval_tags or {})
        self.iteration = 0
        self.n_batches = 0   # batches collected (burn-in included); seeds the episodes
        self._span: tuple[int, int] | None = None
        self._until: int | None = None

    # -- parameters -----------------------------------------------------------
    def _make_optimizers(self) -> None:
        """One Adam over two parameter groups, each one contiguous vector (policy [+ log-sigma]; value net),
        fused where torch can: Adam is elementwise, so this is the per-parameter update with less overhead."""
        torch, cfg = self.torch, self.cfg
        kw = dict(eps=float(cfg["adam_eps"]), betas=tuple(float(b) for b in cfg["adam_betas"]))
        if not hasattr(self, "_pol_flat"):
            self._pol_flat = _contiguous(torch, list(self.policy.parameters())
                                         + ([self.log_sigma] if self.sigma_mode == "param" else []))
            self._val_flat = _contiguous(torch, list(self.value.parameters()))
        self._pol_params, self._val_params = [self._pol_flat], [self._val_flat]
        lr, vlr = float(cfg["lr"]), float(cfg["value_lr"] or cfg["lr"])
        groups = ([{"params": self._pol_params + self._val_params, "lr": lr}] if lr == vlr else
                  [{"params": self._pol_params, "lr": lr}, {"params": self._val_params, "lr": vlr}])
        self._fused = None   # the fused kernel's argument lists (:meth:`_adam`), rebuilt with the optimizer
        try:
            self.opt = torch.optim.Adam(groups, fused=True, **kw)
        except (RuntimeError, TypeError, ValueError):  # a torch without fused CPU Adam
            self.opt = torch.optim.Adam(groups, **kw)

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
        """V(s) (figure 2.9): tanh hidden layers, linear output; (B, in) -> (B,)."""
        torch, last = self.torch, len(self._vw) - 1
        for i, (W, b) in enumerate(self._vw):
            x = torch.addmm(b, x, W.t())
            if i < last:
                x = torch.tanh(x)
        return x.squeeze(-1)

    def _policy_forward(self, x):
        """The FFNN policy net on (B, in): tanh layers (the output in [-1, 1], so the clip is the identity)."""
        torch = self.torch
        for W, b in self._pw:
            x = torch.tanh(torch.addmm(b, x, W.t()))
        return x

    def _gauss_log_prob(self, out, a):
        """Log N(a | mu, sigma) (eq. 2.17) and the entropy, per sample; sigma per the batch / mode."""
        torch = self.torch
        mu, log_sig = self._split_out(out)
        c = 0.5 * math.log(2 * math.pi)
        if self._batch_sigma is not None:   # decay mode, or a burn-in override: one constant sigma
            s = float(self._batch_sigma)
            z = (a - mu) / s
            logp = -0.5 * (z * z).sum(-1) - self.act_dim * (math.log(s) + c)
            ent = torch.full_like(logp, self.act_dim * (math.log(s) + c + 0.5))
            return logp, ent
        if log_sig is None:
            log_sig = self.log_sigma.expand_as(mu)
        z = (a - mu) / torch.exp(log_sig)
        logp = (-0.5 * z * z - log_sig - c).sum(-1)
        ent = (log_sig + c + 0.5).sum(-1)
        return logp, ent

    def _chunks(self, batch: Batch) -> np.ndarray:
        """RNN: sample indices as (n_chunks, bptt_len) rows within one segment, -1 padded."""
        L = int(self.cfg["bptt_len"])
        rows, cur = [], []
        for t in range(batch.n):
            cur.append(t)
            if batch.ends[t] or len(cur) == L:
                rows.append(cur + [-1] * (L - len(cur)))
                cur = []
        return np.asarray(rows, dtype=np.int64)

    def _rnn_log_prob(self, idx: np.ndarray, obs_t, act_t, h_t):
        """Log-probs (and entropies) of the valid samples of chunk rows ``idx``, with their sample indices."""
        torch = self.torch
        valid = idx >= 0
        safe = np.where(valid, idx, 0)
        out, _ = self.policy(obs_t[safe.T], h_t[safe[:, 0]])   # (L, B, out)
        out = out.transpose(0, 1)[torch.as_tensor(valid)]      # (n_valid, out)
        logp, ent = self._gauss_log_prob(out, act_t[safe[valid]])
        return logp, ent, safe[valid]

    def _step(self, v_loss, p_loss) -> None:
        """One backward of the summed losses (no shared parameters) and one Adam step on both nets.

        Gradients accumulate into the contiguous buffers (:func:`_contiguous`); then :meth:`_opt_step`.
        """
        self._val_flat.grad.zero_()
        if p_loss is None:
            v_loss.backward()
        else:
            self._pol_flat.grad.zero_()
            (v_loss + p_loss).backward()
        self._opt_step(p_loss is not None)

    def _opt_step(self, policy: bool) -> None:
        """``max_grad_norm`` clipping and ``Optimizer.step`` on the gradients in the buffers. Without
        ``policy`` the policy's vector has no gradient for the step, so Adam leaves it and its state untouched."""
        gn, pol = self.cfg["max_grad_norm"], self._pol_flat
        g = pol.grad
        if not policy:
            pol.grad = None
        if gn is not None:
            self.torch.nn.utils.clip_grad_norm_(self._val_params, float(gn))
            if policy:
                self.torch.nn.utils.clip_grad_norm_(self._pol_params, float(gn))
        self.opt.step()
        pol.grad = g

    def _policy_loss(self, logp, ent, old_logp, adv):
        """Clipped surrogate minus the entropy bonus, and the stats row (policy loss, entropy, KL, clip frac)."""
        torch, clip = self.torch, float(self.cfg["clip"])
        log_ratio = logp - old_logp
        ratio = torch.exp(log_ratio)
        ent_m, ent_coef = ent.mean(), float(self.cfg["ent_coef"])
        pl = ppo_clip_loss(ratio, adv, clip)
        if ent_coef:   # (the thesis: 0; subtracting 0 * entropy would change nothing)
            pl = pl - ent_coef * ent_m
        with torch.no_grad():
            row = torch.stack([pl, ent_m, ((ratio - 1) - log_ratio).mean(),
                               ((ratio - 1).abs() > clip).to(ratio.dtype).mean()])
        return pl, row

    def update(self, batch: Batch, policy: bool = True) -> dict[str, float]:
        """Shuffle, then per minibatch one value step and (if ``policy``) one clipped-surrogate step."""
        torch, cfg = self.torch, self.cfg
        self._batch_sigma = batch.sigma
        dt = self.dtype
        obs_t = torch.as_tensor(batch.obs, dtype=dt)
        act_t = torch.as_tensor(batch.actions, dtype=dt)
        adv_t = torch.as_tensor(batch.advantages, dtype=dt)
        tgt_t = torch.as_tensor(batch.targets, dtype=dt)
        if self.spec.recurrent:
            v_rows, p_rows = self._update_rnn(batch, policy, obs_t, act_t, adv_t, tgt_t)
        elif self.backward == "manual" and self._batch_sigma is not None and (not policy or self.sigma_mode == "decay"):
            # (a policy step in 'param' / 'network' mode also trains sigma parameters: autograd)
            v_rows, p_rows = self._update_ffnn_manual(batch, policy, obs_t, act_t, adv_t, tgt_t)
        else:
            v_rows, p_rows = self._update_ffnn(batch, policy, obs_t, act_t, adv_t, tgt_t)
        out = {"value_loss": float(torch.stack(v_rows).double().mean())}
        if p_rows:
            p = torch.stack(p_rows).double().mean(0).tolist()
            out.update(zip(("policy_loss", "entropy", "approx_kl", "clip_fraction"), p))
        self._check_finite(out)
        self._sync_numpy()
        return out

    def _update_ffnn(self, batch, policy, obs_t, act_t, adv_t, tgt_t):
        """Each epoch: one shuffle of the whole batch, then contiguous minibatch slices (no per-minibatch gathers)."""
        torch, mb = self.torch, int(self.cfg["minibatch"])
        with torch.no_grad():
            old_all = self._gauss_log_prob(self._policy_forward(obs_t), act_t)[0] if policy else None
        v_rows, p_rows = [], []
        for _ in range(int(self.cfg["epochs"])):
            perm = torch.as_tensor(self.rng.permutation(batch.n))
            o, tg = obs_t[perm], tgt_t[perm]
            if policy:
                a, ad, old = act_t[perm], adv_t[perm], old_all[perm]
            for s in range(0, batch.n, mb):
                e = s + mb
                # value net: regression on the empirical returns (section 2.3.5)
                v_loss = (self._value_forward(o[s:e]) - tg[s:e]).square().mean()
                pl = None
                if policy:   # policy: clipped surrogate (section 3.2.2)
                    logp, ent = self._gauss_log_prob(self._policy_forward(o[s:e]), a[s:e])
                    pl, row = self._policy_loss(logp, ent, old[s:e], ad[s:e])
                    p_rows.append(row)
                self._step(v_loss, pl)
                v_rows.append(v_loss.detach())
        return v_rows, p_rows

    def _update_ffnn_manual(self, batch, policy, obs_t, act_t, adv_t, tgt_t):
        """:meth:`_update_ffnn` with the gradients written by hand: the same numbers, bit for bit (tested).

        For an FFNN with one constant sigma per batch (decay mode, or a burn-in's fixed sigma), the entropy
        is a constant and every gradient has a short closed form. Each is computed with the same float
        operations, in the same order, as torch's autograd computes it for :meth:`_update_ffnn`'s losses
        (mean -> 1/B; square -> 2 r; minimum -> ties split in halves, clamp passes inside [1-eps, 1+eps];
        exp -> times the ratio; z*z -> 2 z g; division by sigma; tanh_backward; addmm -> g^T x, sum_0 g,
        g W), so one Adam step gets the same gradient vectors. Saved: the autograd graph (about 40
        recorded nodes per minibatch), the per-minibatch stats (losses, KL and clip fraction are computed
        once per epoch from buffers the minibatches write into) and ``Optimizer.step``'s Python (the fused
        Adam kernel is called directly, :meth:`_adam`). Measured 1.65x samples/s before these last two.
        """
        torch, cfg = self.torch, self.cfg
        mb, clip, n = int(cfg["minibatch"]), float(cfg["clip"]), batch.n
        s = float(self._batch_sigma)
        c = 0.5 * math.log(2 * math.pi)
        const = self.act_dim * (math.log(s) + c)   # as _gauss_log_prob
        lo, hi = 1.0 - clip, 1.0 + clip
        pw = [(W, b, W.t(), W.grad, b.grad) for W, b in self._pw]
        vw = [(W, b, W.t(), W.grad, b.grad) for W, b in self._vw]
        dt = self.dtype
        # per-sample results the minibatches write into; the stats rows come from them once per epoch
        res = torch.empty((n, 1), dtype=dt)
        if policy:
            log_ratio_b, ratio_b, surr_b = (torch.empty(n, dtype=dt) for _ in range(3))
        v_rows, p_rows = [], []
        with torch.no_grad():
            old_all = self._gauss_log_prob(self._policy_forward(obs_t), act_t)[0] if policy else None
            for _ in range(int(cfg["epochs"])):
                perm = torch.as_tensor(self.rng.permutation(n))
                o, tg = obs_t[perm], tgt_t[perm].unsqueeze(-1)
                if policy:
                    a, ad, old = act_t[perm], adv_t[perm], old_all[perm]
                for st in range(0, n, mb):
                    e = min(st + mb, n)
                    x = o[st:e]
                    two_over_b, minus_one_over_b = _mean_grads(e - st)
                    # value net: forward, residual r = V - target, dL/dV = 2 r / B, back through the layers
                    hs = _mlp_forward(torch, vw, x, linear_out=True)
                    g = torch.sub(hs[-1], tg[st:e], out=res[st:e]) * two_over_b
                    _mlp_backward(torch, vw, hs, g, linear_out=True)
                    if policy:   # clipped surrogate, sigma constant
                        hs = _mlp_forward(torch, pw, x, linear_out=False)
                        z = (a[st:e] - hs[-1]) / s
                        logp = -0.5 * (z * z).sum(-1) - const
                        lr_ = torch.sub(logp, old[st:e], out=log_ratio_b[st:e])
                        ratio = torch.exp(lr_, out=ratio_b[st:e])
                        adv = ad[st:e]
                        cl = torch.clamp(ratio, lo, hi)
                        s1, s2 = ratio * adv, cl * adv
                        torch.minimum(s1, s2, out=surr_b[st:e])
                        # d min(s1, s2) / d ratio = adv * w: w = 1 inside the clip range, else 1 / 0.5 / 0
                        # for s1 < / == / > s2 (a tie's halves; the clamp passes nothing outside)
                        w = torch.where(cl == ratio, 1.0, torch.sign(s2 - s1).mul_(0.5).add_(0.5))
                        g = (adv * minus_one_over_b).mul_(w).mul_(ratio)   # dL/dlog_ratio
                        g = (g.unsqueeze(-1) * z).div_(s)                   # dL/dmu
                        _mlp_backward(torch, pw, hs, g, linear_out=False)
                    self._adam(policy)
                v_rows.extend(_row_means(torch, res.squeeze(-1).square(), mb))
                if policy:
                    ent = torch.full((n,), self.act_dim * (math.log(s) + c + 0.5), dtype=dt)
                    pl = -torch.stack(_row_means(torch, surr_b, mb))
                    ent_coef = float(cfg["ent_coef"])
                    ent_m = torch.stack(_row_means(torch, ent, mb))
                    if ent_coef:
                        pl = pl - ent_coef * ent_m
                    kl = torch.stack(_row_means(torch, (ratio_b - 1) - log_ratio_b, mb))
                    cf = torch.stack(_row_means(torch, ((ratio_b - 1).abs() > clip).to(dt), mb))
                    p_rows.extend(torch.stack([pl, ent_m, kl, cf], 1).unbind(0))
        return v_rows, p_rows

    def _adam(self, policy: bool) -> None:
        """:meth:`_opt_step` on gradients already in the buffers (``policy`` False: the value net only).

        Calls torch's fused Adam kernel as ``torch.optim.Adam.step`` does (steps + 1, then
        ``torch._fused_adam_`` per group), without its per-call Python; :meth:`_opt_step` itself while a
        parameter has no state yet, without the fused kernel, or with gradient clipping.
        """
        pol, val = self._pol_flat, self._val_flat
        if self._fused is None:
            self._fused = _fused_adam_groups(self.torch, self.opt)
        fused = self._fused
        if fused is False or self.cfg["max_grad_norm"] is not None or any(p not in self.opt.state for p in (pol, val)):
            self._opt_step(policy)
            return
        for group, params in fused:
            keep = [i for i, p in enumerate(params) if policy or p is not pol]
            if not keep:
                continue
            st = [self.opt.state[params[i]] for i in keep]
            steps = [x["step"] for x in st]
            self.torch._foreach_add_(steps, 1)
            self.torch._fused_adam_([params[i] for i in keep], [params[i].grad for i in keep],
                                    [x["exp_avg"] for x in st], [x["exp_avg_sq"] for x in st], [], steps,
                                    amsgrad=False, lr=group["lr"], beta1=group["betas"][0],
                                    beta2=group["betas"][1], weight_decay=group["weight_decay"], eps=group["eps"],
                                    maximize=False, grad_scale=None, found_inf=None)

    def _update_rnn(self, batch, policy, obs_t, act_t, adv_t, tgt_t):
        """Truncated BPTT over chunks of one segment, each from its stored rollout hidden state."""
        torch = self.torch
        h_t = torch.as_tensor(batch.hidden, dtype=self.dtype)
        chunks = self._chunks(batch)
        with torch.no_grad():
            old_all = torch.zeros(batch.n, dtype=self.dtype)
            if policy:
                lp, _, ix = self._rnn_log_prob(chunks, obs_t, act_t, h_t)
                old_all[torch.as_tensor(ix)] = lp
        per_mb = max(1, int(self.cfg["minibatch"]) // chunks.shape[1])
        v_rows, p_rows = [], []
        for _ in range(int(self.cfg["epochs"])):
            perm = self.rng.permutation(len(chunks))
            for s in range(0, len(perm), per_mb):
                rows = chunks[perm[s:s + per_mb]]
                ix_t = torch.as_tensor(rows[rows >= 0])
                v_loss = (self._value_forward(obs_t[ix_t]) - tgt_t[ix_t]).square().mean()
                pl = None
                if policy:
                    logp, ent, ixp = self._rnn_log_prob(rows, obs_t, act_t, h_t)
                    ixp_t = torch.as_tensor(ixp)
                    pl, row = self._policy_loss(logp, ent, old_all[ixp_t], adv_t[ixp_t])
                    p_rows.append(row)
                self._step(v_loss, pl)
                v_rows.append(v_loss.detach())
        return v_rows, p_rows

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
        return self.deterministic_policy()

    def close(self) -> None:
        for name in ("venv", "_pool"):
            env = getattr(self, name)
            if env is not None:
                env.close()
                setattr(self, name, None)


def _mlp_forward(torch: Any, layers: list, x: Any, linear_out: bool) -> list:
    """The activations ``[x, h1, ..., out]`` of tanh layers ``(W, b, W^T, W.grad, b.grad)`` (the last one
    linear if ``linear_out``), as :meth:`PPO._value_forward` / :meth:`PPO._policy_forward` compute them."""
    hs, last = [x], len(layers) - 1
    for i, (_, b, Wt, _, _) in enumerate(layers):
        h = torch.addmm(b, hs[-1], Wt)
        hs.append(h if linear_out and i == last else torch.tanh_(h))
    return hs


def _mlp_backward(torch: Any, layers: list, hs: list, g: Any, linear_out: bool) -> None:
    """Back from ``g`` = dL/d(output) through :func:`_mlp_forward`'s layers, writing each ``W.grad`` and
    ``b.grad`` in place as autograd's addmm and tanh backward compute them (g^T x, sum_0 g, g W;
    ``tanh_backward``)."""
    tb, last = torch.ops.aten.tanh_backward, len(layers) - 1
    for i in range(last, -1, -1):
        W, _, _, gW, gb = layers[i]
        if not (linear_out and i == last):
            g = tb(g, hs[i + 1])
        torch.mm(g.t(), hs[i], out=gW)
        torch.sum(g, 0, out=gb)
        if i:
            g = torch.mm(g, W)


def _mean_grads(b: int) -> tuple[float, float]:
    """The gradients autograd gives a mean over ``b`` rows, per row: 2 / b for a squared residual (2 r times
    1 / b), -1 / b for a negated mean. As Python floats, which torch rounds to float32 when multiplying:
    the same numbers as float32's own 1 / b and 2 / b for every b up to 4096 (checked, tests)."""
    return 2.0 / b, -1.0 / b


def _row_means(torch: Any, x: Any, mb: int) -> list:
    """Means of ``x``'s consecutive slices of ``mb`` rows (the last may be shorter), as 0-d tensors; the
    same numbers as ``x[s:s + mb].mean()`` per slice (tested)."""
    n = x.shape[0]
    k = n // mb
    out = list(x[: k * mb].view(k, mb).mean(1).unbind(0)) if k else []
    if n > k * mb:
        out.append(x[k * mb:].mean())
    return out


def _fused_adam_groups(torch: Any, opt: Any) -> Any:
    """``[(group, params)]`` for calling ``torch._fused_adam_`` as ``opt.step`` would, or False when ``opt``
    is not a plain fused Adam (no amsgrad, weight decay 0, not maximizing, float lr) of this torch."""
    if not hasattr(torch, "_fused_adam_"):
        return False
    out = []
    for g in opt.param_groups:
        if (not g.get("fused") or g.get("amsgrad") or g.get("maximize") or g.get("weight_decay")
                or g.get("capturable") or g.get("differentiable") or not isinstance(g["lr"], float)):
            return False
        out.append((g, list(g["params"])))
    return out


def ppo_clip_loss(ratio, adv, clip: float):
    """Negative clipped surrogate, -E[min(w A, clip(w, 1-eps, 1+eps) A)] (section 3.2.2)."""
    import torch
    return -torch.min(ratio * adv, torch.clamp(ratio, 1.0 - clip, 1.0 + clip) * adv).mean()


def _ret_stats(batch: Batch) -> dict[str, float]:
    if not batch.episode_returns:
        return {}
    return {"train_return_mean": float(np.mean(batch.episode_returns)),
            "train_length_mean": float(np.mean(batch.episode_lengths))}


def _contiguous(torch: Any, params: list) -> Any:
    """One Parameter holding ``params`` back to back: each keeps its identity, its data and its ``.grad``
    become views into the vector's data and gradient buffers (autograd accumulates into them in place)."""
    n = sum(p.numel() for p in params)
    data = torch.empty(n, dtype=params[0].dtype)
    grad = torch.zeros(n, dtype=params[0].dtype)
    i = 0
    with torch.no_grad():
        for p in params:
            k = p.numel()
            data[i:i + k].copy_(p.reshape(-1))
            p.data = data[i:i + k].view_as(p)
            p.grad = grad[i:i + k].view_as(p)
            i += k
    flat = torch.nn.Parameter(data)
    flat.grad = grad
    return flat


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
    """PPO (algorithm 2) through the method contract."""
    ppo = PPO(task, budget, seed, config, log)
    try:
        return ppo.learn()
    finally:
        ppo.close()


METHOD = register(Method(name="ppo", train=train, default_config=default_config, check=resolve_config,
                         description="PPO as in the thesis (algorithm 2, appendix B; clip 0.2, MC advantages, "
                                     "sigma decay 0.5 -> 0.2)", version=VERSION))
