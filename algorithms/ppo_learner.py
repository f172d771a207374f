"""PPO's loss and learners: what one update does to the nets, apart from how the batch was collected.

* :func:`compute_ppo_loss` is the loss as a pure function (as brax's ``compute_ppo_loss``): from the value
  net's outputs, the policy's log-probabilities and entropies of a minibatch's actions, the typed
  :class:`Minibatch`, the clip epsilon and the entropy weight to the value loss (MSE to the empirical
  returns, section 2.3.5), the policy loss (the clipped surrogate of section 3.2.2 minus the entropy bonus)
  and the stats row (policy loss, entropy, approximate KL, clip fraction).
* :class:`AutogradLearner` is the reference: per minibatch one forward of each net, one backward of the
  summed losses (the nets share no parameter, so each gets exactly its own loss's gradient) and one Adam
  step over both nets' contiguous parameter vectors. It runs every configuration (FFNN and RNN policies,
  every sigma mode).
* :class:`ManualFFNNLearner` is a fast path for an FFNN policy with one constant sigma per batch (decay
  mode, or a burn-in's fixed sigma): every gradient in closed form with the float operations autograd uses,
  in its order, so the numbers are the reference's bit for bit; no graph is recorded, the stats come once
  per epoch from per-sample buffers, and torch's fused Adam kernel is called directly. It reaches torch's
  private ops only through :mod:`algorithms.torch_private`.
* :func:`choose_learner` resolves the config key ``backward`` (``auto`` / ``autograd`` / ``manual``):
  ``auto`` takes the manual path only if :func:`self_check` finds it bit-identical to the reference on
  this torch build, and returns the sentence the run's provenance records.

The learners update parameters and an optimizer that their host (:class:`algorithms.ppo.PPO`, or the
self-check's synthetic nets) owns; see :class:`LearnerHost` for what they read.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Protocol

import numpy as np

from algorithms import torch_private

BACKWARDS = ("auto", "autograd", "manual")

#: The self-check's synthetic batch: 130 samples in minibatches of 64, so the last minibatch is short (2);
#: a learning rate high enough that the later minibatches' ratios leave the clip range.
CHECK_SAMPLES, CHECK_MINIBATCH, CHECK_LR, CHECK_SIGMA = 130, 64, 1e-2, 0.4
_CHECK_CFG = {"minibatch": CHECK_MINIBATCH, "epochs": 1, "clip": 0.2, "ent_coef": 0.0, "max_grad_norm": None}
_CHECKS: dict[tuple, tuple[bool, str]] = {}   # self-check results per (torch version, dtype, layer sizes)


class LearnerHost(Protocol):
    """What a learner reads from the object that owns the nets (:class:`algorithms.ppo.PPO`)."""

    torch: Any
    cfg: dict            # minibatch, epochs, clip, ent_coef, max_grad_norm, bptt_len
    rng: np.random.Generator   # the per-epoch shuffles
    dtype: Any
    act_dim: int
    opt: Any             # one Adam over [_pol_flat] + [_val_flat] (one or two groups)
    _pol_flat: Any       # the policy's parameters [+ log-sigma] as one contiguous Parameter
    _val_flat: Any
    _pol_params: list
    _val_params: list
    _pw: list            # the policy's (W, b) per layer, forward order (views into _pol_flat)
    _vw: list
    log_sigma: Any       # 'param' sigma mode's learned log-sigma (else unused)
    policy: Any          # the torch policy module (RNN updates)

    def _split_out(self, out: Any) -> tuple[Any, Any]: ...


class Learner(Protocol):
    """What :class:`algorithms.ppo.PPO` calls for one update (:class:`AutogradLearner`,
    :class:`ManualFFNNLearner`)."""

    name: str

    def update(self, batch: Any, t: "BatchTensors", sigma: float | None, policy: bool) -> tuple[list, list]:
        """Update the host's nets on ``batch`` (its tensors ``t``; ``sigma`` its one constant sigma or None;
        ``policy`` False: the value net only); the per-minibatch value losses and (policy steps) stats rows
        (policy loss, entropy, approximate KL, clip fraction), as tensors."""
        ...


@dataclasses.dataclass(frozen=True)
class BatchTensors:
    """A batch's arrays as torch tensors in the learner's dtype, converted once per update."""

    obs: Any
    actions: Any
    advantages: Any
    targets: Any

    @classmethod
    def of(cls, torch: Any, batch: Any, dtype: Any) -> "BatchTensors":
        return cls(*(torch.as_tensor(x, dtype=dtype)
                     for x in (batch.obs, batch.actions, batch.advantages, batch.targets)))


@dataclasses.dataclass(frozen=True)
class Minibatch:
    """The samples one loss is computed on; ``old_logp`` is None for a value-only step."""

    targets: Any
    advantages: Any = None
    old_logp: Any = None


@dataclasses.dataclass(frozen=True)
class Loss:
    """The value loss, and (policy steps) the policy loss and its stats row."""

    value: Any
    policy: Any = None
    row: Any = None


def ppo_clip_loss(ratio, adv, clip: float):
    """Negative clipped surrogate, -E[min(w A, clip(w, 1-eps, 1+eps) A)] (section 3.2.2)."""
    import torch
    return -torch.min(ratio * adv, torch.clamp(ratio, 1.0 - clip, 1.0 + clip) * adv).mean()


def compute_ppo_loss(values: Any, dist: tuple[Any, Any] | None, mb: Minibatch, clip: float,
                     ent_coef: float) -> Loss:
    """The losses of one minibatch: ``values`` the value net's outputs (B,), ``dist`` the policy's
    (log-probabilities, entropies) of the minibatch's actions (None: a value-only step)."""
    import torch

    v_loss = (values - mb.targets).square().mean()   # value net: regression on the empirical returns
    if dist is None:
        return Loss(v_loss)
    logp, ent = dist
    log_ratio = logp - mb.old_logp
    ratio = torch.exp(log_ratio)
    ent_m = ent.mean()
    pl = ppo_clip_loss(ratio, mb.advantages, clip)
    if ent_coef:   # (the thesis: 0; subtracting 0 * entropy would change nothing)
        pl = pl - ent_coef * ent_m
    with torch.no_grad():
        row = torch.stack([pl, ent_m, ((ratio - 1) - log_ratio).mean(),
                           ((ratio - 1).abs() > clip).to(ratio.dtype).mean()])
    return Loss(v_loss, pl, row)


def gaussian_log_prob(torch: Any, mu: Any, log_sig: Any, actions: Any, sigma: float | None) -> tuple[Any, Any]:
    """Log N(a | mu, sigma) (eq. 2.17) and the entropy, per sample: with one constant ``sigma`` (decay
    mode, a burn-in override) or per-dimension ``log_sig`` (learned)."""
    c = 0.5 * math.log(2 * math.pi)
    act_dim = mu.shape[-1]
    if sigma is not None:
        s = float(sigma)
        z = (actions - mu) / s
        logp = -0.5 * (z * z).sum(-1) - act_dim * (math.log(s) + c)
        ent = torch.full_like(logp, act_dim * (math.log(s) + c + 0.5))
        return logp, ent
    z = (actions - mu) / torch.exp(log_sig)
    logp = (-0.5 * z * z - log_sig - c).sum(-1)
    ent = (log_sig + c + 0.5).sum(-1)
    return logp, ent


def value_forward(torch: Any, vw: list, x: Any) -> Any:
    """V(s) (figure 2.9): tanh hidden layers, linear output; (B, in) -> (B,)."""
    last = len(vw) - 1
    for i, (W, b) in enumerate(vw):
        x = torch.addmm(b, x, W.t())
        if i < last:
            x = torch.tanh(x)
    return x.squeeze(-1)


def policy_forward(torch: Any, pw: list, x: Any) -> Any:
    """The FFNN policy net on (B, in): tanh layers (the output in [-1, 1], so the clip is the identity)."""
    for W, b in pw:
        x = torch.tanh(torch.addmm(b, x, W.t()))
    return x


def contiguous(torch: Any, params: list) -> Any:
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


def make_adam(torch: Any, pol_flat: Any, val_flat: Any, lr: float, value_lr: float, eps: float,
              betas: tuple[float, float]) -> Any:
    """One Adam over two parameter groups (policy; value net), one group when the rates are equal; fused
    where torch can (Adam is elementwise: the per-parameter update with less overhead)."""
    groups = ([{"params": [pol_flat, val_flat], "lr": lr}] if lr == value_lr else
              [{"params": [pol_flat], "lr": lr}, {"params": [val_flat], "lr": value_lr}])
    try:
        return torch.optim.Adam(groups, fused=True, eps=eps, betas=betas)
    except (RuntimeError, TypeError, ValueError):  # a torch without fused CPU Adam: the plain optimizer
        return torch.optim.Adam(groups, eps=eps, betas=betas)


def opt_step(host: LearnerHost, policy: bool) -> None:
    """``max_grad_norm`` clipping and ``Optimizer.step`` on the gradients in the buffers. Without
    ``policy`` the policy's vector has no gradient for the step, so Adam leaves it and its state untouched."""
    torch, gn, pol = host.torch, host.cfg["max_grad_norm"], host._pol_flat
    g = pol.grad
    if not policy:
        pol.grad = None
    if gn is not None:
        torch.nn.utils.clip_grad_norm_(host._val_params, float(gn))
        if policy:
            torch.nn.utils.clip_grad_norm_(host._pol_params, float(gn))
    host.opt.step()
    pol.grad = g


class AutogradLearner:
    """The reference learner: torch autograd through :func:`compute_ppo_loss` (every configuration)."""

    name = "autograd"

    def __init__(self, host: LearnerHost, recurrent: bool) -> None:
        self.host, self.torch, self.recurrent = host, host.torch, bool(recurrent)

    def update(self, batch: Any, t: BatchTensors, sigma: float | None, policy: bool) -> tuple[list, list]:
        """:meth:`Learner.update`: RNN policies by truncated BPTT, FFNN policies per minibatch slice."""
        if self.recurrent:
            return self._update_rnn(batch, t, sigma, policy)
        return self._update_ffnn(batch, t, sigma, policy)

    def _log_prob(self, out: Any, actions: Any, sigma: float | None) -> tuple[Any, Any]:
        """:func:`gaussian_log_prob` of the policy net's outputs ``out`` (the host's sigma mode)."""
        mu, log_sig = self.host._split_out(out)
        if sigma is None and log_sig is None:
            log_sig = self.host.log_sigma.expand_as(mu)
        return gaussian_log_prob(self.torch, mu, log_sig, actions, sigma)

    def _loss(self, values: Any, dist: Any, mb: Minibatch) -> Loss:
        cfg = self.host.cfg
        return compute_ppo_loss(values, dist, mb, float(cfg["clip"]), float(cfg["ent_coef"]))

    def _update_ffnn(self, batch: Any, t: BatchTensors, sigma: float | None, policy: bool) -> tuple[list, list]:
        """Each epoch: one shuffle of the whole batch, then contiguous minibatch slices (no per-minibatch
        gathers)."""
        torch, h, mb = self.torch, self.host, int(self.host.cfg["minibatch"])
        with torch.no_grad():
            old_all = self._log_prob(policy_forward(torch, h._pw, t.obs), t.actions, sigma)[0] if policy else None
        v_rows, p_rows = [], []
        for _ in range(int(h.cfg["epochs"])):
            perm = torch.as_tensor(h.rng.permutation(batch.n))
            o, tg = t.obs[perm], t.targets[perm]
            if policy:
                a, ad, old = t.actions[perm], t.advantages[perm], old_all[perm]
            for s in range(0, batch.n, mb):
                e = s + mb
                values = value_forward(torch, h._vw, o[s:e])
                if policy:   # policy: clipped surrogate (section 3.2.2)
                    dist = self._log_prob(policy_forward(torch, h._pw, o[s:e]), a[s:e], sigma)
                    loss = self._loss(values, dist, Minibatch(tg[s:e], ad[s:e], old[s:e]))
                    p_rows.append(loss.row)
                else:
                    loss = self._loss(values, None, Minibatch(tg[s:e]))
                self._step(loss.value, loss.policy)
                v_rows.append(loss.value.detach())
        return v_rows, p_rows

    def _update_rnn(self, batch: Any, t: BatchTensors, sigma: float | None, policy: bool) -> tuple[list, list]:
        """Truncated BPTT over chunks of one segment, each from its stored rollout hidden state."""
        torch, h = self.torch, self.host
        h_t = torch.as_tensor(batch.hidden, dtype=h.dtype)
        chunks = self._chunks(batch)
        with torch.no_grad():
            old_all = torch.zeros(batch.n, dtype=h.dtype)
            if policy:
                lp, _, ix = self._rnn_log_prob(chunks, t, h_t, sigma)
                old_all[torch.as_tensor(ix)] = lp
        per_mb = max(1, int(h.cfg["minibatch"]) // chunks.shape[1])
        v_rows, p_rows = [], []
        for _ in range(int(h.cfg["epochs"])):
            perm = h.rng.permutation(len(chunks))
            for s in range(0, len(perm), per_mb):
                rows = chunks[perm[s:s + per_mb]]
                ix_t = torch.as_tensor(rows[rows >= 0])
                values = value_forward(torch, h._vw, t.obs[ix_t])
                if policy:
                    logp, ent, ixp = self._rnn_log_prob(rows, t, h_t, sigma)
                    ixp_t = torch.as_tensor(ixp)
                    loss = self._loss(values, (logp, ent),
                                      Minibatch(t.targets[ix_t], t.advantages[ixp_t], old_all[ixp_t]))
                    p_rows.append(loss.row)
                else:
                    loss = self._loss(values, None, Minibatch(t.targets[ix_t]))
                self._step(loss.value, loss.policy)
                v_rows.append(loss.value.detach())
        return v_rows, p_rows

    def _chunks(self, batch: Any) -> np.ndarray:
        """RNN: sample indices as (n_chunks, bptt_len) rows within one segment, -1 padded."""
        L = int(self.host.cfg["bptt_len"])
        rows, cur = [], []
        for t in range(batch.n):
            cur.append(t)
            if batch.ends[t] or len(cur) == L:
                rows.append(cur + [-1] * (L - len(cur)))
                cur = []
        return np.asarray(rows, dtype=np.int64)

    def _rnn_log_prob(self, idx: np.ndarray, t: BatchTensors, h_t: Any, sigma: float | None):
        """Log-probs (and entropies) of the valid samples of chunk rows ``idx``, with their sample indices."""
        torch = self.torch
        valid = idx >= 0
        safe = np.where(valid, idx, 0)
        out, _ = self.host.policy(t.obs[safe.T], h_t[safe[:, 0]])   # (L, B, out)
        out = out.transpose(0, 1)[torch.as_tensor(valid)]           # (n_valid, out)
        logp, ent = self._log_prob(out, t.actions[safe[valid]], sigma)
        return logp, ent, safe[valid]

    def _step(self, v_loss: Any, p_loss: Any) -> None:
        """One backward of the summed losses (no shared parameters) and one Adam step on both nets.

        Gradients accumulate into the contiguous buffers (:func:`contiguous`); then :func:`opt_step`.
        """
        h = self.host
        h._val_flat.grad.zero_()
        if p_loss is None:
            v_loss.backward()
        else:
            h._pol_flat.grad.zero_()
            (v_loss + p_loss).backward()
        opt_step(h, p_loss is not None)


@dataclasses.dataclass(frozen=True)
class _Consts:
    """One batch's constants of the manual path: sigma, the log-density's constant, the clip range."""

    s: float       # the batch's sigma
    c: float       # 0.5 log(2 pi)
    const: float   # act_dim (log s + c), as gaussian_log_prob subtracts it
    lo: float
    hi: float
    clip: float

    @classmethod
    def of(cls, sigma: float, act_dim: int, clip: float) -> "_Consts":
        s, c = float(sigma), 0.5 * math.log(2 * math.pi)
        return cls(s, c, act_dim * (math.log(s) + c), 1.0 - clip, 1.0 + clip, clip)


@dataclasses.dataclass
class _Buffers:
    """Per-sample results the minibatches write into; the stats rows come from them once per epoch."""

    res: Any                # (n, 1) value residuals V - target
    log_ratio: Any = None   # (n,) policy steps: log ratio, ratio, min(s1, s2)
    ratio: Any = None
    surr: Any = None


class ManualFFNNLearner:
    """:class:`AutogradLearner`'s FFNN update with the gradients written by hand: the same numbers, bit for
    bit, for an FFNN with one constant sigma per batch (then the entropy is a constant and every gradient has
    a short closed form).

    Each gradient is computed with the same float operations, in the same order, as autograd computes it
    for :func:`compute_ppo_loss` (mean -> 1/B; square -> 2 r; minimum -> ties split in halves, clamp passes
    inside [1-eps, 1+eps]; exp -> times the ratio; z*z -> 2 z g; division by sigma; tanh_backward; addmm ->
    g^T x, sum_0 g, g W), so one Adam step gets the same gradient vectors. What it saves: the autograd graph,
    the per-minibatch stats (computed once per epoch from buffers) and ``Optimizer.step``'s Python (the
    fused Adam kernel is called directly, :meth:`_adam`).
    """

    name = "manual"

    def __init__(self, host: LearnerHost, ops: torch_private.PrivateOps) -> None:
        self.host, self.torch, self.ops = host, host.torch, ops
        self._fused: tuple[Any, Any] | None = None   # (optimizer, its fused argument lists), see _adam

    def update(self, batch: Any, t: BatchTensors, sigma: float, policy: bool) -> tuple[list, list]:
        """As :meth:`AutogradLearner.update`, for an FFNN and a constant ``sigma``."""
        torch, h = self.torch, self.host
        k = _Consts.of(sigma, h.act_dim, float(h.cfg["clip"]))
        pw = [(W, b, W.t(), W.grad, b.grad) for W, b in h._pw]
        vw = [(W, b, W.t(), W.grad, b.grad) for W, b in h._vw]
        n, dt = batch.n, h.dtype
        buf = _Buffers(torch.empty((n, 1), dtype=dt),
                       *((torch.empty(n, dtype=dt) for _ in range(3)) if policy else ()))
        v_rows, p_rows = [], []
        with torch.no_grad():
            old_all = gaussian_log_prob(torch, policy_forward(torch, h._pw, t.obs), None, t.actions, k.s)[0] \
                if policy else None
            for _ in range(int(h.cfg["epochs"])):
                self._epoch(t, old_all, pw, vw, buf, k, policy)
                v_rows.extend(_row_means(torch, buf.res.squeeze(-1).square(), int(h.cfg["minibatch"])))
                if policy:
                    p_rows.extend(self._policy_rows(buf, n, k))
        return v_rows, p_rows

    def _epoch(self, t: BatchTensors, old_all: Any, pw: list, vw: list, buf: _Buffers, k: _Consts,
               policy: bool) -> None:
        """One shuffle, then per contiguous minibatch slice the value gradients, (``policy``) the policy
        gradients, and one Adam step."""
        torch, h = self.torch, self.host
        n, mb = t.targets.shape[0], int(h.cfg["minibatch"])
        perm = torch.as_tensor(h.rng.permutation(n))
        o, tg = t.obs[perm], t.targets[perm].unsqueeze(-1)
        if policy:
            a, ad, old = t.actions[perm], t.advantages[perm], old_all[perm]
        for st in range(0, n, mb):
            e = min(st + mb, n)
            x = o[st:e]
            two_over_b, minus_one_over_b = _mean_grads(e - st)
            self._value_grads(vw, x, tg[st:e], buf.res[st:e], two_over_b)
            if policy:
                self._policy_grads(pw, x, a[st:e], ad[st:e], old[st:e], buf, slice(st, e), k, minus_one_over_b)
            self._adam(policy)

    def _value_grads(self, vw: list, x: Any, tg: Any, res: Any, two_over_b: float) -> None:
        """Value net: forward, residual r = V - target (into ``res``), dL/dV = 2 r / B, back through the layers."""
        torch = self.torch
        hs = _mlp_forward(torch, vw, x, linear_out=True)
        g = torch.sub(hs[-1], tg, out=res) * two_over_b
        _mlp_backward(torch, self.ops.tanh_backward, vw, hs, g, linear_out=True)

    def _policy_grads(self, pw: list, x: Any, a: Any, adv: Any, old: Any, buf: _Buffers, sl: slice, k: _Consts,
                      minus_one_over_b: float) -> None:
        """Policy net, clipped surrogate with sigma constant: forward, log ratio, ratio and min(s1, s2) (into
        the buffers' rows ``sl``), dL/dmu, back through the layers."""
        torch = self.torch
        hs = _mlp_forward(torch, pw, x, linear_out=False)
        z = (a - hs[-1]) / k.s
        logp = -0.5 * (z * z).sum(-1) - k.const
        lr_ = torch.sub(logp, old, out=buf.log_ratio[sl])
        ratio = torch.exp(lr_, out=buf.ratio[sl])
        cl = torch.clamp(ratio, k.lo, k.hi)
        s1, s2 = ratio * adv, cl * adv
        torch.minimum(s1, s2, out=buf.surr[sl])
        # d min(s1, s2) / d ratio = adv * w: w = 1 inside the clip range, else 1 / 0.5 / 0
        # for s1 < / == / > s2 (a tie's halves; the clamp passes nothing outside)
        w = torch.where(cl == ratio, 1.0, torch.sign(s2 - s1).mul_(0.5).add_(0.5))
        g = (adv * minus_one_over_b).mul_(w).mul_(ratio)   # dL/dlog_ratio
        g = (g.unsqueeze(-1) * z).div_(k.s)                 # dL/dmu
        _mlp_backward(torch, self.ops.tanh_backward, pw, hs, g, linear_out=False)

    def _policy_rows(self, buf: _Buffers, n: int, k: _Consts) -> list:
        """One epoch's policy stats rows (policy loss, entropy, KL, clip fraction) per minibatch, from the
        buffers, as :func:`compute_ppo_loss` computes them per minibatch."""
        torch, h = self.torch, self.host
        mb, dt = int(h.cfg["minibatch"]), h.dtype
        ent = torch.full((n,), h.act_dim * (math.log(k.s) + k.c + 0.5), dtype=dt)
        pl = -torch.stack(_row_means(torch, buf.surr, mb))
        ent_coef = float(h.cfg["ent_coef"])
        ent_m = torch.stack(_row_means(torch, ent, mb))
        if ent_coef:
            pl = pl - ent_coef * ent_m
        kl = torch.stack(_row_means(torch, (buf.ratio - 1) - buf.log_ratio, mb))
        cf = torch.stack(_row_means(torch, ((buf.ratio - 1).abs() > k.clip).to(dt), mb))
        return list(torch.stack([pl, ent_m, kl, cf], 1).unbind(0))

    def _adam(self, policy: bool) -> None:
        """:func:`opt_step` on gradients already in the buffers (``policy`` False: the value net only).

        Calls torch's fused Adam kernel as ``torch.optim.Adam.step`` does (steps + 1, then
        ``_fused_adam_`` per group), without its per-call Python; :func:`opt_step` itself while a
        parameter has no state yet, for an optimizer that is not plain fused Adam, or with gradient clipping.
        """
        h = self.host
        pol, val, opt = h._pol_flat, h._val_flat, h.opt
        if self._fused is None or self._fused[0] is not opt:   # the host rebuilt its optimizer
            self._fused = (opt, _fused_adam_groups(opt))
        fused = self._fused[1]
        if fused is False or h.cfg["max_grad_norm"] is not None or any(p not in opt.state for p in (pol, val)):
            opt_step(h, policy)
            return
        for group, params in fused:
            keep = [i for i, p in enumerate(params) if policy or p is not pol]
            if not keep:
                continue
            st = [opt.state[params[i]] for i in keep]
            steps = [x["step"] for x in st]
            self.ops.foreach_add_(steps, 1)
            self.ops.fused_adam_([params[i] for i in keep], [params[i].grad for i in keep],
                                 [x["exp_avg"] for x in st], [x["exp_avg_sq"] for x in st], [], steps,
                                 amsgrad=False, lr=group["lr"], beta1=group["betas"][0],
                                 beta2=group["betas"][1], weight_decay=group["weight_decay"], eps=group["eps"],
                                 maximize=False, grad_scale=None, found_inf=None)


def _mlp_forward(torch: Any, layers: list, x: Any, linear_out: bool) -> list:
    """The activations ``[x, h1, ..., out]`` of tanh layers ``(W, b, W^T, W.grad, b.grad)`` (the last one
    linear if ``linear_out``), as :func:`value_forward` / :func:`policy_forward` compute them."""
    hs, last = [x], len(layers) - 1
    for i, (_, b, Wt, _, _) in enumerate(layers):
        h = torch.addmm(b, hs[-1], Wt)
        hs.append(h if linear_out and i == last else torch.tanh_(h))
    return hs


def _mlp_backward(torch: Any, tanh_backward: Any, layers: list, hs: list, g: Any, linear_out: bool) -> None:
    """Back from ``g`` = dL/d(output) through :func:`_mlp_forward`'s layers, writing each ``W.grad`` and
    ``b.grad`` in place as autograd's addmm and tanh backward compute them (g^T x, sum_0 g, g W;
    ``tanh_backward``)."""
    last = len(layers) - 1
    for i in range(last, -1, -1):
        W, _, _, gW, gb = layers[i]
        if not (linear_out and i == last):
            g = tanh_backward(g, hs[i + 1])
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


def _fused_adam_groups(opt: Any) -> Any:
    """``[(group, params)]`` for calling ``_fused_adam_`` as ``opt.step`` would, or False when ``opt`` is
    not a plain fused Adam (no amsgrad, weight decay 0, not maximizing, float lr)."""
    out = []
    for g in opt.param_groups:
        if (not g.get("fused") or g.get("amsgrad") or g.get("maximize") or g.get("weight_decay")
                or g.get("capturable") or g.get("differentiable") or not isinstance(g["lr"], float)):
            return False
        out.append((g, list(g["params"])))
    return out


class _CheckNets:
    """Synthetic nets for :func:`self_check`: a tanh policy and a linear-output value net of the given layer
    sizes with seeded uniform weights and biases, in contiguous vectors under one fused Adam, as PPO holds
    them. Two built with the same seed are identical copies (parameters, optimizer state, shuffles)."""

    def __init__(self, torch: Any, layers: tuple[int, ...], dtype: Any, seed: int) -> None:
        self.torch, self.dtype, self.act_dim = torch, dtype, int(layers[-1])
        self.cfg = dict(_CHECK_CFG)
        self.rng = np.random.default_rng(seed)
        init = np.random.default_rng(seed)

        def net(sizes: tuple[int, ...]) -> list:
            out = []
            for a, b in zip(sizes[:-1], sizes[1:]):
                bound = math.sqrt(6.0 / (a + b))
                W = torch.nn.Parameter(torch.as_tensor(init.uniform(-bound, bound, (b, a)), dtype=dtype))
                out.append((W, torch.nn.Parameter(torch.as_tensor(init.uniform(-0.1, 0.1, b), dtype=dtype))))
            return out

        self._pw, self._vw = net(tuple(layers)), net(tuple(layers[:-1]) + (1,))
        self._pol_flat = contiguous(torch, [p for wb in self._pw for p in wb])
        self._val_flat = contiguous(torch, [p for wb in self._vw for p in wb])
        self._pol_params, self._val_params = [self._pol_flat], [self._val_flat]
        self.opt = make_adam(torch, self._pol_flat, self._val_flat, CHECK_LR, CHECK_LR, 1e-6, (0.9, 0.999))
        self.log_sigma, self.policy = None, None

    def _split_out(self, out: Any) -> tuple[Any, None]:
        return out, None


@dataclasses.dataclass(frozen=True)
class _CheckBatch:
    """The self-check's synthetic batch (the fields of :class:`algorithms.ppo.Batch` a learner reads)."""

    obs: np.ndarray
    actions: np.ndarray
    advantages: np.ndarray
    targets: np.ndarray

    @property
    def n(self) -> int:
        return len(self.targets)

    @classmethod
    def make(cls, layers: tuple[int, ...], seed: int) -> "_CheckBatch":
        """:data:`CHECK_SAMPLES` normal observations, advantages and targets; actions uniform in [-1.2, 1.2]."""
        rng = np.random.default_rng(seed)
        n, obs_dim, act_dim = CHECK_SAMPLES, int(layers[0]), int(layers[-1])
        return cls(rng.standard_normal((n, obs_dim)), rng.uniform(-1.2, 1.2, (n, act_dim)),
                   rng.standard_normal(n), rng.standard_normal(n))


def _first_difference(ref: _CheckNets, new: _CheckNets, rows: tuple, what: str) -> str | None:
    """What differs between the two nets' parameters, optimizer states and stats rows, or None."""
    torch = ref.torch
    (v_ref, p_ref), (v_new, p_new) = rows
    if len(v_ref) != len(v_new) or not torch.equal(torch.stack(v_ref), torch.stack(v_new)):
        return f"value losses differ after the {what} update"
    if len(p_ref) != len(p_new) or (p_ref and not torch.equal(torch.stack(p_ref), torch.stack(p_new))):
        return f"policy stats differ after the {what} update"
    for name in ("_pol_flat", "_val_flat"):
        a, b = getattr(ref, name), getattr(new, name)
        if not torch.equal(a, b):
            return f"{'policy' if name == '_pol_flat' else 'value'} parameters differ after the {what} update"
        sa, sb = ref.opt.state.get(a, {}), new.opt.state.get(b, {})
        if sorted(sa) != sorted(sb) or not all(torch.equal(sa[k], sb[k]) for k in sa):
            return f"Adam state of the {'policy' if name == '_pol_flat' else 'value'} net differs after the {what} update"
    return None


def self_check(torch: Any, layers: tuple[int, ...], dtype: Any) -> tuple[bool, str]:
    """Is :class:`ManualFFNNLearner` bit-identical to :class:`AutogradLearner` on this torch build, for
    these layer sizes and dtype? One value+policy update, then one value-only update, of a synthetic batch
    (clip active, a short last minibatch) by each learner from identical copies of the nets and optimizer
    state; every parameter, Adam state and stats row must be ``torch.equal``. Cached per (torch version,
    dtype, layer sizes) in the process. Returns (passed, what differed or why it could not run)."""
    key = (str(torch.__version__), str(dtype), tuple(int(x) for x in layers))
    if key not in _CHECKS:
        ops = torch_private.ops()
        if ops is None:
            _CHECKS[key] = (False, f"private torch ops unavailable: {torch_private.reason()}")
        else:
            ref, new = _CheckNets(torch, key[2], dtype, seed=0), _CheckNets(torch, key[2], dtype, seed=0)
            learners = AutogradLearner(ref, recurrent=False), ManualFFNNLearner(new, ops)
            diff = None
            for k, policy in enumerate((True, False)):
                batch = _CheckBatch.make(key[2], seed=k)
                tensors = BatchTensors.of(torch, batch, dtype)
                rows = tuple(lr.update(batch, tensors, CHECK_SIGMA, policy) for lr in learners)
                diff = _first_difference(ref, new, rows, "value+policy" if policy else "value-only")
                if diff:
                    break
            _CHECKS[key] = (diff is None, diff or "bit-identical to autograd")
    return _CHECKS[key]


def clear_self_checks() -> None:
    """Forget the cached :func:`self_check` results (tests that change a learner)."""
    _CHECKS.clear()


def check_backward(value: Any, what: str = "config 'backward'") -> str:
    """The value of ``backward``, checked: one of :data:`BACKWARDS` (``what`` names it in the error: the
    config key, the hybrid's ``ppo.backward``, PPO's constructor argument)."""
    if value not in BACKWARDS:
        raise ValueError(f"{what}={value!r} is not allowed; allowed values: {list(BACKWARDS)}")
    return str(value)


def choose_learner(backward: str, host: LearnerHost, layers: tuple[int, ...], recurrent: bool
                   ) -> tuple[ManualFFNNLearner | None, str]:
    """The manual fast path for ``host`` (or None: autograd only) and the sentence saying which learner
    runs and why, for the run's provenance. ``backward``: 'autograd' (the reference), 'manual' (the fast
    path without a check; it refuses if the private ops are missing) or 'auto' (the fast path if
    :func:`self_check` passes). RNN policies always take autograd; so do policy steps in the 'param' and
    'network' sigma modes (the caller's choice per update)."""
    check_backward(backward)
    if backward == "autograd":
        return None, "autograd (config backward='autograd')"
    if recurrent:
        return None, "autograd (RNN policy: the manual path covers FFNN policies only)"
    ops = torch_private.ops()
    if backward == "manual":
        if ops is None:
            raise RuntimeError(f"config backward='manual' needs torch's private ops: {torch_private.reason()}; "
                               "use backward 'auto' or 'autograd'")
        return ManualFFNNLearner(host, ops), "manual (config backward='manual', no self-check)"
    passed, why = self_check(host.torch, layers, host.dtype)
    if not passed:
        return None, f"autograd (self-check failed: {why})"
    return ManualFFNNLearner(host, ops), "manual (self-check passed)"
