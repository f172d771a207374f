"""Returns-to-go, Monte-Carlo advantages (thesis 2.3.3) and GAE, on flat batches of segments.

A batch is a flat sequence of steps made of segments (episode pieces). Step ``t``
ends its segment when ``ends[t]`` is true (the episode terminated or was
truncated, or the batch was cut there). ``next_values[t]`` is V(s_{t+1}): the
value of the final observation at a time-limit truncation or batch cut (bootstrap),
and 0 at a termination (a fall has no future). Inside a segment it is V(s_{t+1}).
"""
from __future__ import annotations

import numpy as np


def discounted_returns(rewards: np.ndarray, next_values: np.ndarray, ends: np.ndarray,
                       gamma: float) -> np.ndarray:
    """Empirical discounted return-to-go G_t = sum_l gamma^l r_{t+l}, bootstrapped at segment ends.

    G_t = r_t + gamma * (next_values[t] if ends[t] else G_{t+1})  (the Q estimate of section 2.3.3).
    """
    r = np.asarray(rewards, dtype=np.float64)
    nv = np.asarray(next_values, dtype=np.float64)
    e = np.asarray(ends, dtype=bool)
    _check(r, nv, e)
    out = np.empty_like(r)
    g = 0.0
    for t in range(len(r) - 1, -1, -1):
        g = r[t] + gamma * (nv[t] if e[t] else g)
        out[t] = g
    return out


def mc_advantages(rewards: np.ndarray, values: np.ndarray, next_values: np.ndarray, ends: np.ndarray,
                  gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """Section 2.3.3: A_t = G_t - V(s_t). Returns (advantages, value targets G)."""
    g = discounted_returns(rewards, next_values, ends, gamma)
    return g - np.asarray(values, dtype=np.float64), g


def gae_advantages(rewards: np.ndarray, values: np.ndarray, next_values: np.ndarray, ends: np.ndarray,
                   gamma: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Generalised advantage estimation (Schulman et al. 2016). Returns (advantages, A + V targets).

    delta_t = r_t + gamma V(s_{t+1}) - V(s_t);  A_t = delta_t + gamma lam A_{t+1} inside a segment.
    """
    r = np.asarray(rewards, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    nv = np.asarray(next_values, dtype=np.float64)
    e = np.asarray(ends, dtype=bool)
    _check(r, nv, e)
    if v.shape != r.shape:
        raise ValueError(f"values shape {v.shape} != rewards shape {r.shape}")
    delta = r + gamma * nv - v
    adv = np.empty_like(r)
    a = 0.0
    for t in range(len(r) - 1, -1, -1):
        a = delta[t] + (0.0 if e[t] else gamma * lam * a)
        adv[t] = a
    return adv, adv + v


def estimate(kind: str, rewards: np.ndarray, values: np.ndarray, next_values: np.ndarray, ends: np.ndarray,
             gamma: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Dispatch on config ``advantage`` ("mc" | "gae"); returns (advantages, value targets)."""
    if kind == "mc":
        return mc_advantages(rewards, values, next_values, ends, gamma)
    if kind == "gae":
        return gae_advantages(rewards, values, next_values, ends, gamma, lam)
    raise ValueError(f"config 'advantage'={kind!r} is not allowed; allowed values: ['mc', 'gae']")


def _check(r: np.ndarray, nv: np.ndarray, e: np.ndarray) -> None:
    if r.ndim != 1 or nv.shape != r.shape or e.shape != r.shape:
        raise ValueError(f"rewards {r.shape}, next_values {nv.shape}, ends {e.shape} must be equal 1-D shapes")
    if len(e) and not e[-1]:
        raise ValueError("ends[-1] must be True: the last step of a batch always ends its segment")
