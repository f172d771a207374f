"""The one place private torch APIs are reached, and the torch process state a run scopes.

PPO's hand-written learner (:class:`algorithms.ppo_learner.ManualFFNNLearner`) calls three private torch
functions: ``torch._fused_adam_`` (the kernel ``torch.optim.Adam(fused=True).step`` calls, without that
method's per-call Python), ``torch._foreach_add_`` (how ``step`` advances the step counters) and
``torch.ops.aten.tanh_backward`` (the gradient autograd's ``tanh`` node computes). Private APIs may be
renamed or change their signature in any torch release, so :func:`ops` checks each once per process: it
exists, it accepts the call the learner makes, and on tiny tensors it gives exactly (``torch.equal``)
what the public equivalent gives (``Adam(fused=True).step``; autograd through ``torch.tanh``).
:func:`available` / :func:`reason` report the outcome; the learner takes the autograd reference when
they are unavailable, and the run records why.

:func:`torch_scope` sets torch's thread count and global seed for a method's ``train`` and restores
both on exit, so a run leaves no global torch state behind.
"""
from __future__ import annotations

import contextlib
import dataclasses
from typing import Any, Iterator


@dataclasses.dataclass(frozen=True)
class PrivateOps:
    """The checked private callables, exactly as torch exposes them (no wrapper: they sit in the learner's
    inner loop)."""

    fused_adam_: Any
    foreach_add_: Any
    tanh_backward: Any


_STATE: dict[str, Any] = {}   # "ops": PrivateOps | None, "reason": str; filled by the first check


def _check_tanh_backward(torch: Any) -> None:
    """``tanh_backward(g, tanh(x))`` equals autograd's gradient of ``tanh`` at ``x`` times ``g``."""
    x = torch.linspace(-2.0, 2.0, 7, dtype=torch.float32, requires_grad=True)
    g = torch.linspace(0.3, -1.1, 7, dtype=torch.float32)
    y = torch.tanh(x)
    y.backward(g)
    got = torch.ops.aten.tanh_backward(g, y.detach())
    if not torch.equal(got, x.grad):
        raise RuntimeError("torch.ops.aten.tanh_backward differs from autograd's tanh gradient")


def _check_fused_adam(torch: Any) -> None:
    """Two Adam steps on a tiny parameter: the second through ``_foreach_add_`` + ``_fused_adam_`` as the
    learner calls them equals ``Adam(fused=True).step`` bit for bit (parameter and state)."""
    def make() -> tuple[Any, Any]:
        p = torch.nn.Parameter(torch.linspace(-1.0, 1.0, 5, dtype=torch.float32))
        return p, torch.optim.Adam([p], lr=0.01, betas=(0.9, 0.999), eps=1e-6, fused=True)

    grads = [torch.linspace(0.5, -0.25, 5, dtype=torch.float32), torch.linspace(-0.75, 1.5, 5, dtype=torch.float32)]
    (ref, ref_opt), (new, new_opt) = make(), make()
    for p, opt in ((ref, ref_opt), (new, new_opt)):   # the first step creates the state
        p.grad = grads[0].clone()
        opt.step()
    ref.grad = grads[1].clone()
    ref_opt.step()
    new.grad = grads[1].clone()
    group, st = new_opt.param_groups[0], new_opt.state[new]
    torch._foreach_add_([st["step"]], 1)
    torch._fused_adam_([new], [new.grad], [st["exp_avg"]], [st["exp_avg_sq"]], [], [st["step"]],
                       amsgrad=False, lr=group["lr"], beta1=group["betas"][0], beta2=group["betas"][1],
                       weight_decay=group["weight_decay"], eps=group["eps"], maximize=False,
                       grad_scale=None, found_inf=None)
    rst = ref_opt.state[ref]
    if not (torch.equal(ref, new) and all(torch.equal(rst[k], st[k]) for k in ("exp_avg", "exp_avg_sq", "step"))):
        raise RuntimeError("torch._fused_adam_ differs from torch.optim.Adam(fused=True).step")


def ops() -> PrivateOps | None:
    """The checked private ops, or None (then :func:`reason` says why); checked once per process."""
    if "reason" not in _STATE:
        import torch

        missing = [name for name, ok in (("torch._fused_adam_", hasattr(torch, "_fused_adam_")),
                                         ("torch._foreach_add_", hasattr(torch, "_foreach_add_")),
                                         ("torch.ops.aten.tanh_backward", hasattr(torch.ops.aten, "tanh_backward")))
                   if not ok]
        if missing:
            _STATE.update(ops=None, reason=f"torch {torch.__version__} lacks {', '.join(missing)}")
        else:
            try:
                _check_tanh_backward(torch)
                _check_fused_adam(torch)
            except (RuntimeError, TypeError) as e:   # a changed signature or result: recorded, not hidden
                _STATE.update(ops=None, reason=f"torch {torch.__version__}: {type(e).__name__}: {e}")
            else:
                _STATE.update(ops=PrivateOps(torch._fused_adam_, torch._foreach_add_, torch.ops.aten.tanh_backward),
                              reason=f"torch {torch.__version__}: private ops checked")
    return _STATE["ops"]


def available() -> bool:
    """True if every private op the manual learner uses exists and matches its public equivalent."""
    return ops() is not None


def reason() -> str:
    """Why :func:`available` is what it is (the torch version and the failed check, if any)."""
    ops()
    return str(_STATE["reason"])


@contextlib.contextmanager
def torch_scope(threads: int | None = 1, seed: int | None = None) -> Iterator[None]:
    """Run the block with ``threads`` torch threads (None: unchanged) and, if ``seed`` is given, torch's
    global RNG seeded with it; on exit restore the previous thread count and global RNG state.

    The nets are tiny, so one thread avoids threading overhead and non-determinism; restoring keeps a
    method's ``train`` from changing the caller's torch state (tests, notebooks, the next run in a process).
    """
    import torch

    prev_threads, prev_rng = torch.get_num_threads(), torch.get_rng_state()
    try:
        if threads is not None:
            torch.set_num_threads(int(threads))
        if seed is not None:
            torch.manual_seed(int(seed))
        yield
    finally:
        torch.set_num_threads(prev_threads)
        torch.set_rng_state(prev_rng)
