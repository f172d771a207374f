"""The EA's genetic operators (thesis 2.2.2-2.2.5), pure functions of arrays and a Generator.

Crossover (eqs 2.2, 2.3), creep mutation with momentum (eqs 2.4, 2.5), tournament
selection (2.2.4), rank-linear replacement (2.2.5) and the SM-G-SUM sensitivity
of safe mutations (eqs 2.6-2.9). Nothing here knows about niches or budgets.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np


# --- crossover -------------------------------------------------------------------------

def directional_crossover(x1: np.ndarray, x2: np.ndarray, rng: np.random.Generator,
                          m1: np.ndarray | None = None, m2: np.ndarray | None = None
                          ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Eq 2.2: ``x_mu_j = (1 - gamma_j) x2_j + gamma_j x1_j``, ``gamma_j ~ U(0, 1)`` per gene.

    Returns (child, child momentum or None, gamma). The child's momentum is the
    same per-gene combination of the parents' momenta (our choice: it keeps the
    |m| bound, being a convex combination).
    """
    x1, x2 = np.asarray(x1, dtype=np.float64), np.asarray(x2, dtype=np.float64)
    if x1.shape != x2.shape:
        raise ValueError(f"directional_crossover: parent shapes {x1.shape} and {x2.shape} differ")
    gamma = rng.uniform(0.0, 1.0, size=x1.shape)
    child = (1.0 - gamma) * x2 + gamma * x1
    m = None if m1 is None or m2 is None else (1.0 - gamma) * m2 + gamma * m1
    return child, m, gamma


def simplex_weights(n: int, rng: np.random.Generator) -> np.ndarray:
    """Random multi-parent weights: ``u_i ~ U(0, 1)``, ``alpha = u / sum(u)`` (sums to 1)."""
    if n < 1:
        raise ValueError(f"simplex_weights: n={n} must be >= 1")
    u = rng.uniform(0.0, 1.0, size=n) + 1e-12
    return u / u.sum()


def multi_parent_crossover(parents: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Eq 2.3: ``x_mu_j = sum_i alpha_i x_ij`` with ``sum_i alpha_i = 1``; ``parents`` is (n, genes)."""
    parents, alpha = np.asarray(parents, dtype=np.float64), np.asarray(alpha, dtype=np.float64)
    if parents.ndim != 2 or alpha.shape != (parents.shape[0],):
        raise ValueError(f"multi_parent_crossover: parents {parents.shape} and alpha {alpha.shape} do not match")
    if not np.isclose(alpha.sum(), 1.0, rtol=0, atol=1e-9):
        raise ValueError(f"multi_parent_crossover: weights alpha sum to {alpha.sum()}, must sum to 1")
    return alpha @ parents


# --- selection -------------------------------------------------------------------------

def tournament_probabilities(size: int, p_tour: float) -> np.ndarray:
    """P(the k-th best of a tournament wins): ``p (1-p)^k`` for k < size-1, ``(1-p)^(size-1)`` for the last."""
    if size < 1:
        raise ValueError(f"tournament size={size} must be >= 1")
    k = np.arange(size)
    probs = p_tour * (1.0 - p_tour) ** k
    probs[-1] = (1.0 - p_tour) ** (size - 1)
    return probs


def tournament_select(fitness: np.ndarray, size: int, p_tour: float, rng: np.random.Generator,
                      exclude: int | Sequence[int] | None = None) -> int:
    """Tournament selection (2.2.4): draw ``size`` distinct entrants, rank them by fitness,
    take the best with ``p_tour``, else the next with ``p_tour``, ...; the last one remains.

    Returns an index into ``fitness``; ``exclude`` (indices) never enter. ``size``
    is capped at the number of candidates.
    """
    n = len(fitness)
    cand = np.arange(n) if exclude is None else np.delete(np.arange(n), exclude)
    if cand.size == 0:
        raise ValueError("tournament_select: no candidates")
    k = min(int(size), cand.size)
    entrants = rng.choice(cand, size=k, replace=False)
    order = entrants[np.argsort(-np.asarray(fitness)[entrants], kind="stable")]
    u = rng.uniform()
    cum = np.cumsum(tournament_probabilities(k, p_tour))
    pick = min(int(np.searchsorted(cum, u, side="right")), k - 1)
    return int(order[pick])


# --- replacement -----------------------------------------------------------------------

def kill_probabilities(n: int, start: int) -> np.ndarray:
    """Rank-linear replacement (2.2.5): rank r (0 = best) dies with 0 for r < start and
    ``(r - start + 1) / (n - start)`` for r >= start, so the worst always dies (when n > start)."""
    r = np.arange(n, dtype=np.float64)
    if n <= start:
        return np.zeros(n)
    return np.where(r < start, 0.0, (r - start + 1.0) / (n - start))


def replacement_kills(fitness: np.ndarray, start: int, rng: np.random.Generator) -> np.ndarray:
    """Boolean kill mask (by position in ``fitness``) drawn from :func:`kill_probabilities` of the ranks."""
    fitness = np.asarray(fitness)
    order = np.argsort(-fitness, kind="stable")
    p = kill_probabilities(len(fitness), start)
    killed_rank = rng.uniform(size=len(fitness)) < p
    mask = np.zeros(len(fitness), dtype=bool)
    mask[order[killed_rank]] = True
    return mask


# --- mutation --------------------------------------------------------------------------

def momentum_bound(sigma: float, fraction: float = 0.1) -> float:
    """The largest |m| allowed: just below ``fraction * sigma`` (appendix B: m_j < sigma_j / 10)."""
    return float(np.nextafter(fraction * sigma, 0.0))


def creep_mutation(x: np.ndarray, m: np.ndarray, rng: np.random.Generator, *, p_mutation: float,
                   sigma: float, decay: float, gain: float, m_max: float,
                   sensitivity: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eqs 2.4-2.5 on one genome: each gene with prob ``p_mutation`` gets
    ``delta_j ~ N(m_j, sigma)``; momentum ``m <- clip(decay m + gain delta, -m_max, m_max)``
    (delta = 0 for genes not drawn, so their momentum decays).

    With ``sensitivity`` (SM-G-SUM, eq 2.8) the applied step is ``delta_j / s_j``;
    the momentum follows the raw ``delta``. Returns (x_new, m_new, mutated mask).
    """
    mask = rng.uniform(size=x.shape) < p_mutation
    delta = np.zeros_like(x, dtype=np.float64)
    n = int(mask.sum())
    if n:
        delta[mask] = rng.normal(m[mask], sigma)
    step = delta if sensitivity is None else delta / sensitivity
    m_new = np.clip(decay * m + gain * delta, -m_max, m_max)  # eq 2.5, |m| < sigma/10
    return x + step, m_new, mask


def sm_g_sum_sensitivity(spec, flat: np.ndarray, observations: np.ndarray, floor: float = 0.01) -> np.ndarray:
    """SM-G-SUM sensitivity (eq 2.9): ``s = sqrt(sum_k (mean_i d y_ik / d w)^2)``, coefficient-wise.

    ``observations`` are inputs from the individual's last evaluation: (N, obs_dim)
    samples for an FFNN, a consecutive (N, obs_dim) sequence from the episode start
    for an RNN (run through the recurrence). We average over samples (eq 2.9 sums;
    the mean keeps sigma's scale independent of N). Entries below ``floor`` are
    raised to it so eq 2.8 never divides by ~0.
    """
    import torch

    from algorithms.policies import make_torch_policy

    obs = np.asarray(observations, dtype=np.float64)
    if obs.ndim != 2 or obs.shape[0] == 0:
        return np.ones(spec.n_params)
    net = make_torch_policy(spec, flat, dtype=torch.float64)
    x = torch.as_tensor(obs, dtype=torch.float64)
    y = net(x[:, None, :])[0][:, 0, :] if spec.recurrent else net(x)
    params = net.ordered_parameters()
    sq = torch.zeros(spec.n_params, dtype=torch.float64)
    for k in range(y.shape[1]):
        grads = torch.autograd.grad(y[:, k].mean(), params, retain_graph=True, allow_unused=True)
        g = torch.cat([(gr if gr is not None else torch.zeros_like(p)).reshape(-1) for gr, p in zip(grads, params)])
        sq += g * g
    s = np.sqrt(sq.numpy())
    return np.maximum(s, floor)
