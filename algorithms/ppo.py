"""PPO as the thesis ran it (section 3.2.2, algorithm 2 of section 4.2, appendix B).

One iteration: collect ``traj_per_batch`` whole trajectories with the Gaussian
policy N(mu(s), sigma) on metered parallel envs, estimate advantages (section
2.3.3: discounted return-to-go minus V, or GAE), shuffle, then per minibatch one
Adam step on the value net (MSE to the empirical returns) and one on the policy
(clipped surrogate). Repeat until the budget is spent.

Choices this file makes (the thesis leaves them open):

* Actions: a ~ N(mu, sigma) with mu the tanh network output clipped to [-1, 1];
  the env receives clip(a, -1, 1) while the log-probability uses the unclipped a.
* Time-limit truncation and the batch cut bootstrap the return with V of the
  final observation (``info["terminal_observation"]``); termination does not.
* A batch ends when ``traj_per_batch`` episodes have finished (or
  ``max_steps_per_batch`` steps were taken). The other envs' unfinished episodes
  are cut there (bootstrapped) and continue in the next batch, so no steps are
  wasted; with one env a batch is exactly ``traj_per_batch`` whole episodes.
* The value net has the policy's layer sizes with one output; its hidden layers
  are tanh and its output is linear (returns are not bounded by [-1, 1]). It is
  feed-forward also for RNN policies.
* RNN policies: the hidden state is kept per env during rollouts and stored; the
  update runs truncated BPTT over chunks of ``bptt_len`` consecutive steps of one
  episode, each chunk started from its stored rollout hidden state (so the first
  update's ratios are 1 up to float rounding).
* Rollout inference runs in numpy on the flat weights (no autograd, no torch
  per-step overhead); values and old log-probabilities are computed once per
  batch in torch under ``no_grad``. ``torch.set_num_threads(1)``: the nets are
  tiny, so threads only add overhead and non-determinism.
* sigma modes (section 2.3.4): ``decay`` -- one sigma for all dimensions,
  exponential from ``sigma_start`` to ``sigma_end`` over the step budget (the
  default, appendix B); ``param`` -- a free learned log-sigma per dimension,
  outside the network (figure 2.8); ``network`` -- ``act_dim`` extra network
  outputs u in [-1, 1] mapped to log sigma in [log sigma_min, log sigma_max]
  (figure 2.7); those rows start with zero weights and a bias giving sigma_start.

:class:`PPO` is also the hybrid's building block: ``PPO(..., init_flat=...)``
loads a mean network, :meth:`PPO.burn_in` trains the value net only, and
:meth:`PPO.learn` runs PPO until a step count.
"""
from __future__ import annotations

import dataclasses
import math
import os
from typing import Any

import numpy as np

from algorithms.advantages import estimate
from algorithms.base import Budget, Method, RunLog, TrainingDiverged, merge_config
from algorithms.policies import NetworkPolicy, PolicySpec, forward_batch, make_torch_policy
from algorithms.registry import register

VERSION = "1"

#: One line per config key (the CLI's --help and the docs read this).
CONFIG_DOC: dict[str, str] = {
    "policy": "policy network: 'ffnn' or 'rnn' (an Elman layer of rnn_units after the input)",
    "rnn_units": "Elman recurrent units for policy 'rnn' (figure 6.2: 16)",
    "layers": "policy layer sizes (inputs, hidden..., outputs); appendix B, or (obs, 64, 64, act) for reference tasks",
    "lr": "Adam learning rate of policy and value net (appendix B: 1e-4 pendulum, 5e-5 others; 3e-4 reference tasks)",
    "value_lr": "Adam learning rate of the value net; null = lr",
    "adam_eps": "Adam epsilon (appendix B: 1e-6)",
    "adam_betas": "Adam (beta1, beta2) (appendix B: 0.9, 0.999)",
    "traj_per_batch": "episodes finished per batch (appendix B: 16 pendulum, 32 others)",
    "max_steps_per_batch": "also end a batch after this many env steps (null = no limit)",
    "minibatch": "samples per minibatch (appendix B: 64)",
    "epochs": "passes over each batch (appendix B: 1)",
    "clip": "PPO clip epsilon (section 3.2.2; appendix B: 0.2)",
    "gamma": "reward discount (appendix B: 0.995)",
    "advantage": "advantage estimator: 'mc' (return-to-go minus V, section 2.3.3) or 'gae'",
    "gae_lambda": "GAE lambda (advantage 'gae' only)",
    "normalize_advantages": "normalise advantages to zero mean, unit variance per batch (section 2.3.3)",
    "sigma_mode": "exploration sigma (section 2.3.4): 'decay', 'param' (learned, outside the net) or 'network'",
    "sigma_start": "sigma at the start (decay schedule start; initial sigma for 'param' and 'network')",
    "sigma_end": "sigma at the end of the budget (decay mode)",
    "sigma_min": "lowest sigma the 'network' mode can output",
    "sigma_max": "highest sigma the 'network' mode can output",
    "ent_coef": "entropy bonus weight in the policy loss (thesis: 0)",
    "max_grad_norm": "clip each net's gradient norm to this (null = no clipping, the thesis)",
    "bptt_len": "RNN only: truncated-BPTT chunk length in steps",
    "n_envs": "parallel rollout envs (default: CPU cores; changes the numbers, so fix it in experiments)",
    "subprocess_envs": "run envs in subprocesses (null = when n_envs > 1 and > 1 core)",
    "dtype": "torch dtype of the nets: 'float32' (fast) or 'float64' (bit-matches the EA's numpy policy)",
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
        "traj_per_batch": 16 if pendulum else 32,
        # Reference tasks: cap a batch at 4096 steps (32 x 1000-step episodes would be 32k).
        "max_steps_per_batch": None if thesis else 4096,
        "minibatch": 64, "epochs": 1, "clip": 0.2, "gamma": 0.995,
        "advantage": "mc", "gae_lambda": 0.95, "normalize_advantages": True,
        "sigma_mode": "decay", "sigma_start": 0.5, "sigma_end": 0.2, "sigma_min": 0.05, "sigma_max": 1.0,
        "ent_coef": 0.0, "max_grad_norm": None, "bptt_len": 16,
        "n_envs": int(os.cpu_count() or 1), "subprocess_envs": None, "dtype": "float32",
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
    for k in ("traj_per_batch", "minibatch", "epochs", "n_envs", "bptt_len"):
        if int(cfg[k]) < 1:
            raise ValueError(f"config {k!r}={cfg[k]!r} must be an integer >= 1")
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


@dataclasses.dataclass
class Batch:
    """One iteration's samples, flat, env-major (each env's steps contiguous)."""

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


class PPO:
    """A PPO learner bound to a task, a budget and a log (see the module docstring).

    ``init_flat`` (the mean network's flat vector, :class:`PolicySpec` layout)
    replaces the Xavier init; ``curve`` names the curve ``maybe_evaluate`` writes;
    ``env_seed`` seeds the rollout envs (default ``1000 * seed``); ``eval_tags`` are added
    to every curve point this learner logs (e.g. the hybrid's ``niche_id``).
    """

    def __init__(self, task: Any, budget: Budget, seed: int, config: dict | None, log: RunLog,
                 init_flat: np.ndarray | None = None, curve: str = "main", env_seed: int | None = None,
                 eval_tags: dict | None = None) -> None:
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
        self.net_spec = PolicySpec(tuple(self.spec.layers[:-1]) + (out,), self.spec.recurrent)
        self.dtype = getattr(torch, cfg["dtype"])
        self.policy = make_torch_policy(self.net_spec, self.net_spec.xavier(self.rng), dtype=self.dtype)
        self.value = _make_value_net(torch, list(self.spec.layers[:-1]) + [1], self.rng).to(self.dtype)
        self.log_sigma = torch.nn.Parameter(torch.full((self.act_dim,), math.log(cfg["sigma_start"]),
                                                       dtype=self.dtype))
        if self.sigma_mode == "network":
            self._init_sigma_rows()
        if init_flat is not None:
            self.init_mean_from_flat(init_flat)
        self._make_optimizers()
        self._sync_numpy()
        self.venv = None
        self.env_seed = 1000 * self.seed if env_seed is None else int(env_seed)
        self.eval_tags = dict(eval_tags or {})
        self.iteration = 0
        self._span: tuple[int, int] | None = None

    # -- parameters -----------------------------------------------------------
    def _make_optimizers(self) -> None:
        torch, cfg = self.torch, self.cfg
        kw = dict(eps=float(cfg["adam_eps"]), betas=tuple(float(b) for b in cfg["adam_betas"]))
        params = list(self.policy.parameters()) + ([self.log_sigma] if self.sigma_mode == "param" else [])
        self.policy_opt = torch.optim.Adam(params, lr=float(cfg["lr"]), **kw)
        self.value_opt = torch.optim.Adam(self.value.parameters(), lr=float(cfg["value_lr"] or cfg["lr"]), **kw)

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
        if hasattr(self, "policy_opt"):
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
        """Copy the policy weights to numpy for rollout inference."""
        self._np = {n: self.policy.param(n).detach().double().numpy().copy() for n, _ in self.net_spec.shapes()}
        self._np_log_sigma = self.log_sigma.detach().double().numpy().copy()

    # -- sigma ------------------------------------------------------------------
    def sigma_at(self, step: int) -> float:
        """Decay mode: sigma_start * (sigma_end / sigma_start) ** frac, frac = progress through the span."""
        s0, s1 = float(self.cfg["sigma_start"]), float(self.cfg["sigma_end"])
        a, b = self._span or (0, int(self.budget.env_steps))
        frac = min(1.0, max(0.0, (step - a) / max(1, b - a)))
        return s0 * (s1 / s0) ** frac

    def _split_out(self, out):
        """Network output -> (mean, log_sigma or None); works for numpy and torch."""
        if self.sigma_mode != "network":
            return out, None
        lo, hi = math.log(self.cfg["sigma_min"]), math.log(self.cfg["sigma_max"])
        mu, u = out[..., : self.act_dim], out[..., self.act_dim:]
        return mu, lo + (u + 1.0) * 0.5 * (hi - lo)

    # -- rollouts ---------------------------------------------------------------
    def _np_forward(self, obs: np.ndarray, h: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        """The policy net on (n, obs) in numpy: :func:`forward_batch` on broadcast views (bit-matches NetworkPolicy)."""
        n = obs.shape[0]
        params = {k: np.broadcast_to(v, (n,) + v.shape) for k, v in self._np.items()}
        return forward_batch(self.net_spec, params, obs, h)

    def _ensure_env(self) -> None:
        if self.venv is None:
            # SB3's vec envs as before (numbers unchanged); the batched thesis vector env is issue 14's PPO
            self.venv = self.budget.make_vec_env(int(self.cfg["n_envs"]), self.env_seed,
                                                 subprocess=self.cfg["subprocess_envs"], batched=False)
            self._obs = np.asarray(self.venv.reset(), dtype=np.float64)
            n = self.venv.num_envs
            self._h = np.zeros((n, self.spec.recurrent)) if self.spec.recurrent else None
            self._ep_ret, self._ep_len = np.zeros(n), np.zeros(n, dtype=np.int64)

    def collect(self, sigma: float | None = None) -> Batch:
        """Run the stochastic policy until ``traj_per_batch`` episodes finished; estimate advantages.

        ``sigma`` overrides the sigma mode (decay schedule / learned / network) for this batch.
        """
        self._ensure_env()
        cfg, venv, n = self.cfg, self.venv, self.venv.num_envs
        max_steps = cfg["max_steps_per_batch"]
        obs_l, act_l, rew_l, nobs_l, term_l, done_l, h_l = [], [], [], [], [], [], []
        ep_returns, ep_lengths = [], []
        fixed = None
        if sigma is not None:
            fixed = np.full(self.act_dim, float(sigma))
        elif self.sigma_mode == "decay":
            fixed = np.full(self.act_dim, self.sigma_at(self.budget.meter.count))
        elif self.sigma_mode == "param":
            fixed = np.exp(self._np_log_sigma)
        steps = 0
        while len(ep_returns) < int(cfg["traj_per_batch"]) and (max_steps is None or steps < int(max_steps)):
            out, h_new = self._np_forward(self._obs, self._h)
            mu, log_sig = self._split_out(out)
            sig = fixed if fixed is not None else np.exp(log_sig)
            a = mu + sig * self.rng.standard_normal(mu.shape)
            nobs, r, dones, infos = venv.step(np.clip(a, -1.0, 1.0).astype(np.float32))
            nobs = np.asarray(nobs, dtype=np.float64)
            next_obs, term = nobs, np.zeros(n, dtype=bool)
            if dones.any():
                next_obs = nobs.copy()
                for i in np.flatnonzero(dones):
                    next_obs[i] = infos[i]["terminal_observation"]
                    term[i] = not infos[i].get("TimeLimit.truncated", False)
            obs_l.append(self._obs); act_l.append(a); rew_l.append(np.asarray(r, dtype=np.float64))
            nobs_l.append(next_obs); term_l.append(term); done_l.append(np.asarray(dones, dtype=bool))
            if self._h is not None:
                h_l.append(self._h)
            self._ep_ret += r
            self._ep_len += 1
            for i in np.flatnonzero(dones):
                ep_returns.append(float(self._ep_ret[i])); ep_lengths.append(int(self._ep_len[i]))
                self._ep_ret[i], self._ep_len[i] = 0.0, 0
            if h_new is not None:
                h_new = h_new.copy()
                h_new[dones] = 0.0
            self._obs, self._h = nobs, h_new
            steps += n

        def flat(xs: list) -> np.ndarray:   # (T, n, ...) -> env-major (n*T, ...)
            x = np.stack(xs)
            return np.swapaxes(x, 0, 1).reshape((-1,) + x.shape[2:])

        obs, nobs, rew = flat(obs_l), flat(nobs_l), flat(rew_l)
        term, ends = flat(term_l), flat(done_l)
        T = len(obs_l)
        ends[T - 1::T] = True   # the batch cut ends every env's segment (bootstrapped)
        v = self._values(obs)
        nv = self._values(nobs) * (~term)
        adv, tgt = estimate(cfg["advantage"], rew, v, nv, ends, float(cfg["gamma"]), float(cfg["gae_lambda"]))
        if cfg["normalize_advantages"] and len(adv) > 1:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        return Batch(obs, flat(act_l), flat(h_l) if h_l else None, adv, tgt, ends, ep_returns, ep_lengths,
                     None if fixed is None or self.sigma_mode == "param" and sigma is None else float(fixed[0]))

    def _values(self, obs: np.ndarray) -> np.ndarray:
        with self.torch.no_grad():
            return self.value(self.torch.as_tensor(obs, dtype=self.dtype)).squeeze(-1).double().numpy()

    # -- update -----------------------------------------------------------------
    def _chunks(self, batch: Batch) -> np.ndarray:
        """Sample indices as (n_chunks, L), -1 padded; L = 1 for FFNN, bptt_len within one segment for RNN."""
        if not self.spec.recurrent:
            return np.arange(batch.n)[:, None]
        L = int(self.cfg["bptt_len"])
        rows, cur = [], []
        for t in range(batch.n):
            cur.append(t)
            if batch.ends[t] or len(cur) == L:
                rows.append(cur + [-1] * (L - len(cur)))
                cur = []
        return np.asarray(rows, dtype=np.int64)

    def _log_prob(self, idx, batch: Batch, obs_t, act_t, h_t):
        """Log N(a | mu, sigma) per valid sample of chunk rows ``idx`` (and the entropy); eq. 2.17."""
        torch = self.torch
        valid = idx >= 0
        safe = np.where(valid, idx, 0)
        if not self.spec.recurrent:
            out = self.policy(obs_t[safe[:, 0]])
            a = act_t[safe[:, 0]]
        else:
            h = h_t[safe[:, 0]]
            out, _ = self.policy(obs_t[safe.T], h)          # (L, B, out)
            out = out.transpose(0, 1)[torch.as_tensor(valid)]  # (n_valid, out)
            a = act_t[safe[valid]]
        mu, log_sig = self._split_out(out)
        if self._batch_sigma is not None:   # decay mode, or a burn-in override
            log_sig = torch.full_like(mu[:1], math.log(self._batch_sigma)).expand_as(mu)
        elif log_sig is None:
            log_sig = self.log_sigma.expand_as(mu)
        z = (a - mu) / torch.exp(log_sig)
        logp = (-0.5 * z * z - log_sig - 0.5 * math.log(2 * math.pi)).sum(-1)
        ent = (log_sig + 0.5 * math.log(2 * math.pi * math.e)).sum(-1)
        return logp, ent, (safe[:, 0] if not self.spec.recurrent else safe[valid])

    def update(self, batch: Batch, policy: bool = True) -> dict[str, float]:
        """Shuffle, then per minibatch one value step and (if ``policy``) one clipped-surrogate step."""
        torch, cfg = self.torch, self.cfg
        self._batch_sigma = batch.sigma
        dt = self.dtype
        obs_t = torch.as_tensor(batch.obs, dtype=dt)
        act_t = torch.as_tensor(batch.actions, dtype=dt)
        h_t = torch.as_tensor(batch.hidden, dtype=dt) if batch.hidden is not None else None
        adv_t = torch.as_tensor(batch.advantages, dtype=dt)
        tgt_t = torch.as_tensor(batch.targets, dtype=dt)
        chunks = self._chunks(batch)
        with torch.no_grad():
            old_logp_all = torch.zeros(batch.n, dtype=dt)
            if policy:
                lp, _, ix = self._log_prob(chunks, batch, obs_t, act_t, h_t)
                old_logp_all[torch.as_tensor(ix)] = lp
        per_mb = max(1, int(cfg["minibatch"]) // chunks.shape[1])
        clip, gn = float(cfg["clip"]), cfg["max_grad_norm"]
        stats = {k: [] for k in ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction")}
        for _ in range(int(cfg["epochs"])):
            perm = self.rng.permutation(len(chunks))
            for s in range(0, len(perm), per_mb):
                rows = chunks[perm[s:s + per_mb]]
                ix = rows[rows >= 0]
                ix_t = torch.as_tensor(ix)
                # value net: regression on the empirical returns (section 2.3.5)
                v_loss = ((self.value(obs_t[ix_t]).squeeze(-1) - tgt_t[ix_t]) ** 2).mean()
                self.value_opt.zero_grad(set_to_none=True)
                v_loss.backward()
                if gn is not None:
                    torch.nn.utils.clip_grad_norm_(self.value.parameters(), float(gn))
                self.value_opt.step()
                stats["value_loss"].append(v_loss.item())
                if not policy:
                    continue
                # policy: clipped surrogate (section 3.2.2)
                logp, ent, ixp = self._log_prob(rows, batch, obs_t, act_t, h_t)
                ixp_t = torch.as_tensor(ixp)
                log_ratio = logp - old_logp_all[ixp_t]
                ratio = torch.exp(log_ratio)
                pl = ppo_clip_loss(ratio, adv_t[ixp_t], clip) - float(cfg["ent_coef"]) * ent.mean()
                self.policy_opt.zero_grad(set_to_none=True)
                pl.backward()
                if gn is not None:
                    torch.nn.utils.clip_grad_norm_(self.policy_opt.param_groups[0]["params"], float(gn))
                self.policy_opt.step()
                with torch.no_grad():
                    stats["policy_loss"].append(pl.item())
                    stats["entropy"].append(ent.mean().item())
                    stats["approx_kl"].append(((ratio - 1) - log_ratio).mean().item())
                    stats["clip_fraction"].append(((ratio - 1).abs() > clip).float().mean().item())
        out = {k: float(np.mean(v)) for k, v in stats.items() if v}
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
            return self.sigma_at(self.budget.meter.count)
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
            stats = self.update(batch, policy=False)
            self.log.scalars(iteration=self.iteration, burn_in=1.0, sigma=float(sigma), batch_steps=batch.n,
                             episodes=len(batch.episode_returns), **stats,
                             **_ret_stats(batch))
            self.log.maybe_evaluate(self.deterministic_policy(), curve=self.curve, phase="burn_in",
                                  **self.eval_tags)

    def learn(self, until: int | None = None) -> NetworkPolicy:
        """PPO iterations until the meter reaches ``until`` (default: the budget) or the budget is spent.

        The decay schedule spans from the meter at the first call to ``until`` (or the budget).
        """
        if self._span is None:
            self._span = (int(self.budget.meter.count), int(until if until is not None else self.budget.env_steps))
        self.log.maybe_evaluate(self.deterministic_policy(), curve=self.curve, iteration=self.iteration,
                                **self.eval_tags)
        while not self.budget.spent() and (until is None or self.budget.meter.count < until):
            sigma = self.current_sigma()
            batch = self.collect()
            stats = self.update(batch)
            self.iteration += 1
            row = {"sigma": sigma} if math.isfinite(sigma) else {}
            self.log.scalars(iteration=self.iteration, batch_steps=batch.n, episodes=len(batch.episode_returns),
                             **row, **stats, **_ret_stats(batch))
            self.log.maybe_evaluate(self.deterministic_policy(), curve=self.curve, iteration=self.iteration,
                                **self.eval_tags)
        return self.deterministic_policy()

    def close(self) -> None:
        if self.venv is not None:
            self.venv.close()
            self.venv = None


def ppo_clip_loss(ratio, adv, clip: float):
    """Negative clipped surrogate, -E[min(w A, clip(w, 1-eps, 1+eps) A)] (section 3.2.2)."""
    import torch
    return -torch.min(ratio * adv, torch.clamp(ratio, 1.0 - clip, 1.0 + clip) * adv).mean()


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
    """PPO (algorithm 2) through the method contract."""
    ppo = PPO(task, budget, seed, config, log)
    try:
        return ppo.learn()
    finally:
        ppo.close()


METHOD = register(Method(name="ppo", train=train, default_config=default_config, check=resolve_config,
                         description="PPO as in the thesis (algorithm 2, appendix B; clip 0.2, MC advantages, "
                                     "sigma decay 0.5 -> 0.2)", version=VERSION))
