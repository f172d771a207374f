"""Two-sample rank tests with exact permutation p-values, ties and censoring included.

Both tests are the same permutation test on per-observation scores: the statistic is
the sum of the first sample's scores, and its null distribution is every split of the
pooled scores into samples of the observed sizes (Mantel 1967). For Mann-Whitney the
scores are mid-ranks, so ties are handled exactly (scipy's "exact" method assumes no
ties, and its asymptotic fallback can be far off at 5 vs 5). For Gehan's generalised
Wilcoxon test the scores come from pairwise comparisons of intervals: a run that
reached a level somewhere in (lo, hi] is earlier than another only when ``hi <= lo``
of the other, so coarse evaluation or a short budget (right-censoring at the run's own
budget) makes pairs undecided instead of deciding them.

Every split is enumerated while there are at most :data:`EXACT_LIMIT` of them (10 vs 10:
184,756); beyond that the p-value is a seeded Monte Carlo estimate, and the returned
method name says which was used.
"""
from __future__ import annotations

import dataclasses
import itertools
from math import comb

import numpy as np

#: Enumerate every split up to this many; above it, Monte Carlo with :data:`MC_DRAWS` draws.
EXACT_LIMIT = 1_000_000
MC_DRAWS = 200_000
#: Relative tolerance when comparing a split's distance from the null mean with the observed one, so
#: sums equal in exact arithmetic (mid-ranks of ties) but different in float rounding count as equal.
SUM_TOL = 1e-9


@dataclasses.dataclass(frozen=True)
class TestResult:
    """A two-sided p-value and the name of the method that produced it."""

    p_value: float
    method: str


def midranks(values: np.ndarray) -> np.ndarray:
    """Ranks 1..N of ``values``, tied values sharing the mean of their ranks."""
    from scipy.stats import rankdata

    return rankdata(np.asarray(values, float), method="average")


def permutation_p(scores: np.ndarray, n_first: int, seed: int = 0) -> TestResult:
    """Two-sided p of ``sum(scores[:n_first])`` over every split of ``scores`` into ``n_first`` and the rest.

    A split counts as at least as extreme when its sum lies at least as far from the null
    mean as the observed sum (to a relative 1e-9, so that equal sums from mid-ranks match).
    """
    s = np.asarray(scores, float)
    n, m = int(n_first), s.size - int(n_first)
    if n < 1 or m < 1:
        raise ValueError(f"permutation_p needs >= 1 observation per side, got {n} and {m}")
    mean = n * s.mean()
    observed = abs(s[:n].sum() - mean)
    tol = SUM_TOL * max(1.0, float(np.abs(s).sum()))
    total = comb(n + m, n)
    if total <= EXACT_LIMIT:
        idx = np.fromiter(itertools.chain.from_iterable(itertools.combinations(range(n + m), n)),
                          dtype=np.int64, count=total * n).reshape(total, n)
        sums = s[idx].sum(axis=1)
        p = float(np.mean(np.abs(sums - mean) >= observed - tol))
        return TestResult(p, f"exact permutation ({total:,} splits)")
    rng = np.random.default_rng(seed)
    draws = np.empty(MC_DRAWS)
    for i in range(MC_DRAWS):
        draws[i] = s[rng.permutation(n + m)[:n]].sum()
    hits = int(np.sum(np.abs(draws - mean) >= observed - tol))
    return TestResult((hits + 1) / (MC_DRAWS + 1), f"Monte Carlo permutation ({MC_DRAWS:,} draws, seed {seed})")


def mann_whitney(x: np.ndarray, y: np.ndarray, seed: int = 0) -> TestResult:
    """Two-sided Mann-Whitney U test, the exact permutation distribution of the mid-rank sum (ties exact)."""
    x, y = np.asarray(x, float).ravel(), np.asarray(y, float).ravel()
    res = permutation_p(midranks(np.concatenate([x, y])), x.size, seed)
    ties = np.unique(np.concatenate([x, y])).size < x.size + y.size
    return TestResult(res.p_value, f"Mann-Whitney U, two-sided, {res.method}" + (", mid-ranks for ties" if ties else ""))


def earlier_matrix(lo_x: np.ndarray, hi_x: np.ndarray, lo_y: np.ndarray, hi_y: np.ndarray) -> np.ndarray:
    """``+1`` where x_i is surely earlier than y_j (``hi_x <= lo_y``), ``-1`` where surely later, else 0.

    Each event time lies in ``(lo, hi]``; a run that never reached is ``(its last step, inf)``.
    """
    lo_x, hi_x, lo_y, hi_y = (np.asarray(a, float).ravel() for a in (lo_x, hi_x, lo_y, hi_y))
    earlier = hi_x[:, None] <= lo_y[None, :]
    later = hi_y[None, :] <= lo_x[:, None]
    return earlier.astype(int) - later.astype(int)


def gehan(lo_x: np.ndarray, hi_x: np.ndarray, lo_y: np.ndarray, hi_y: np.ndarray, seed: int = 0) -> TestResult:
    """Gehan's generalised Wilcoxon test for interval- and right-censored times, exact permutation p.

    Scores (Mantel): each observation's number of pooled observations it is surely earlier
    than minus the number it is surely later than; the statistic is x's score sum.
    """
    lo = np.concatenate([np.asarray(lo_x, float).ravel(), np.asarray(lo_y, float).ravel()])
    hi = np.concatenate([np.asarray(hi_x, float).ravel(), np.asarray(hi_y, float).ravel()])
    scores = earlier_matrix(lo, hi, lo, hi).sum(axis=1).astype(float)
    res = permutation_p(scores, np.size(lo_x), seed)
    return TestResult(res.p_value, f"Gehan's generalised Wilcoxon (interval/right-censored), two-sided, {res.method}")
