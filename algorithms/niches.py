"""Dynamic niche clustering (thesis 2.2.6): assign, re-centre (eq 2.10), merge, split, cap, grow.

Membership is one label per individual (its niche id), so every individual is in
exactly one niche by construction. Each niche has a centre and its own two radii:
``r_niche`` (the solid circle of figure 2.4: a new member joins when closer than it)
and ``r_merge`` (the dashed circle: two niches merge when their dashed circles intersect).

The merge rule. Step 3 of 2.2.6 reads "merge any two niches whose midpoints are closer
than r_merge"; the caption of figure 2.4 reads "if the dashed circles intersect the
corresponding niches are merged". Step 1 gives every niche "a merge radius", and a
circle's radius is its radius, so we follow the figure: niches i and j merge when
``|c_i - c_j| < r_merge_i + r_merge_j`` (twice the text's reach for equal radii; the
text's rule is the figure's with dashed circles of radius r_merge / 2). ``merge_scale`` (default 1)
multiplies the reach: ``d < merge_scale (r_merge_i + r_merge_j)``, so 0.5 is the text's rule.
The figure's rule (1) merges far more readily than the text's (0.5): with 1 the niche count
falls well below the cap once circles meet, with 0.5 it stays at the cap; the counts measured on
the double pendulum and walker2d are in docs/HISTORY.md.

The cap. ``max_niches`` bounds how many niches exist *after* a generation's clustering,
not whether clustering happens: merges and splits proceed whatever the count, and if
more than ``max_niches`` remain, the closest pair of centres is merged, again and again,
until the count holds (:meth:`NicheSet.enforce_cap`). At the start every individual has
its own niche (algorithm 1, 128 > 100), so generation 0 ends with ``max_niches`` niches.
A split made at the cap therefore survives only if its halves are farther apart than
the closest other pair (the cap merge rejoins them otherwise; ``undone`` counts that).

Choices where the thesis leaves a detail open (all config fields):

* New members join the *nearest* niche whose centre is within its ``r_niche``;
  else a new niche is opened (centre = the individual) while fewer than
  ``max_niches`` exist; else they join the nearest niche (step 2 as written).
* Eq 2.10 needs positive fitness. When a niche's fitness has a value <= 0, it is
  shifted to ``f - min f + eps`` with ``eps = 1e-3 (max f - min f)`` (``1`` when all
  are equal), so the worst member keeps a small weight; positive fitness is used as is.
* A merged niche takes the smaller id and the larger merge radius of the two; its
  ``r_niche`` is "found so that all individuals are included" (figure 2.4): the largest
  of the two radii and the distance from the new (eq-2.10) centre to its farthest member.
* A niche of more than ``split_size`` members tries a random split: two random
  members seed two halves, every member goes to the nearer seed; both halves get the
  decreased merge radius ``split_merge_factor * r_merge``, and the split is kept when
  their dashed circles do not intersect (centres at least twice that apart), so the
  merge rule does not undo it at once. The half with the best member keeps the id.
* Radii grow by the factor ``1 + radius_growth`` per generation (step 5).
"""
from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass
class Niche:
    id: int
    centre: np.ndarray
    r_niche: float
    r_merge: float


@dataclasses.dataclass(frozen=True)
class NicheConfig:
    max_niches: int = 100
    r_merge: float = 3.0
    r_niche: float = 4.0
    split_size: int = 64
    split_merge_factor: float = 0.5
    radius_growth: float = 0.01
    merge_scale: float = 1.0


#: The worst member's eq-2.10 weight after the shift, as a fraction of the niche's fitness spread:
#: small, so it barely moves the centre, but not 0, so every member counts (module doc).
WEIGHT_FLOOR = 1e-3


def positive_weights(fitness: np.ndarray) -> np.ndarray:
    """Fitness as eq-2.10 weights: unchanged when all > 0, else shifted (see module doc)."""
    f = np.asarray(fitness, dtype=np.float64)
    if f.size == 0 or f.min() > 0:
        return f
    spread = f.max() - f.min()
    eps = WEIGHT_FLOOR * spread if spread > 0 else 1.0
    return f - f.min() + eps


def centre_update(centre: np.ndarray, members: np.ndarray, fitness: np.ndarray) -> np.ndarray:
    """Eq 2.10: ``x_mu + sum_i (x_i - x_mu) f_i / sum_i f_i`` over the niche's members."""
    w = positive_weights(fitness)
    return centre + ((members - centre) * w[:, None]).sum(axis=0) / w.sum()


def pairwise_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distances (len(a), len(b))."""
    d2 = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * a @ b.T
    return np.sqrt(np.maximum(d2, 0.0))


class NicheSet:
    """The niches of one EA run and their update rule (steps 2-5 of 2.2.6)."""

    def __init__(self, config: NicheConfig) -> None:
        self.cfg = config
        self.niches: dict[int, Niche] = {}
        self._next_id = 0

    # -- bookkeeping ------------------------------------------------------------------
    def _open(self, centre: np.ndarray, r_niche: float | None = None, r_merge: float | None = None) -> int:
        nid = self._next_id
        self._next_id += 1
        self.niches[nid] = Niche(nid, np.array(centre, dtype=np.float64),
                                 self.cfg.r_niche if r_niche is None else r_niche,
                                 self.cfg.r_merge if r_merge is None else r_merge)
        return nid

    def ids(self) -> list[int]:
        return sorted(self.niches)

    def centres(self, ids: list[int] | None = None) -> np.ndarray:
        ids = self.ids() if ids is None else ids
        return np.stack([self.niches[i].centre for i in ids])

    def init_each(self, X: np.ndarray) -> np.ndarray:
        """Step 1: one niche per individual, centre = its genome. Returns the labels."""
        return np.array([self._open(x) for x in X], dtype=np.int64)

    # -- step 2: assign new members -----------------------------------------------------
    def assign(self, X: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """Give every individual with label -1 a niche (see module doc)."""
        labels = labels.copy()
        new = np.flatnonzero(labels < 0)
        if new.size == 0:
            return labels
        ids = self.ids()
        radii = np.array([self.niches[i].r_niche for i in ids])
        d = pairwise_distances(X[new], self.centres(ids))
        extra: list[int] = []  # niches opened earlier in this call
        for row, ind in enumerate(new):
            x = X[ind]
            dist, cand, r = d[row], ids, radii
            if extra:
                dist = np.concatenate([dist, np.linalg.norm(self.centres(extra) - x, axis=1)])
                cand = ids + extra
                r = np.concatenate([radii, [self.niches[i].r_niche for i in extra]])
            inside = np.flatnonzero(dist < r)
            if inside.size:
                labels[ind] = cand[inside[np.argmin(dist[inside])]]
            elif len(self.niches) < self.cfg.max_niches:
                labels[ind] = self._open(x)
                extra.append(int(labels[ind]))
            else:
                labels[ind] = cand[int(np.argmin(dist))]
        return labels

    # -- step 2 (eq 2.10): centres ------------------------------------------------------
    def update_centres(self, X: np.ndarray, fitness: np.ndarray, labels: np.ndarray) -> None:
        for nid in list(self.niches):
            idx = np.flatnonzero(labels == nid)
            if idx.size == 0:
                del self.niches[nid]
                continue
            n = self.niches[nid]
            n.centre = centre_update(n.centre, X[idx], fitness[idx])

    # -- step 3: merge ---------------------------------------------------------------
    def _join(self, keep: int, gone: int, X: np.ndarray, fitness: np.ndarray, labels: np.ndarray) -> None:
        """Merge niche ``gone`` into ``keep`` (in place): eq-2.10 centre, radii per the module doc."""
        labels[labels == gone] = keep
        k, g = self.niches[keep], self.niches.pop(gone)
        idx = np.flatnonzero(labels == keep)
        k.centre = centre_update(k.centre, X[idx], fitness[idx])
        reach = float(np.linalg.norm(X[idx] - k.centre, axis=1).max()) if idx.size else 0.0
        k.r_niche = max(k.r_niche, g.r_niche, reach)
        k.r_merge = max(k.r_merge, g.r_merge)

    def merge(self, X: np.ndarray, fitness: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, int]:
        """Merge niches whose merge circles intersect (figure 2.4: ``d < r_merge_i + r_merge_j``),
        closest pairs first, until none do. Returns the labels and the number of merges."""
        labels = labels.copy()
        merges = 0
        while len(self.niches) > 1:
            ids = self.ids()
            d = pairwise_distances(self.centres(ids), self.centres(ids))
            rm = np.array([self.niches[i].r_merge for i in ids])
            np.fill_diagonal(d, np.inf)
            close = np.argwhere(np.triu(d < self.cfg.merge_scale * (rm[:, None] + rm[None, :]), 1))
            if close.size == 0:
                break
            close = close[np.argsort(d[close[:, 0], close[:, 1]], kind="stable")]
            used: set[int] = set()
            for a, b in close:
                if a in used or b in used:
                    continue
                used.update((a, b))
                self._join(ids[a], ids[b], X, fitness, labels)  # ids sorted: a < b, the smaller id survives
                merges += 1
        return labels, merges

    # -- the cap -----------------------------------------------------------------------
    def enforce_cap(self, X: np.ndarray, fitness: np.ndarray, labels: np.ndarray,
                    split_pairs: set[tuple[int, int]] | None = None) -> tuple[np.ndarray, int, int]:
        """While more than ``max_niches`` niches exist, merge the pair with the closest centres.

        Returns the labels, the number of such merges and how many of them rejoined the two
        halves of a split in ``split_pairs`` (pairs of niche ids, smaller first)."""
        labels = labels.copy()
        merges = undone = 0
        while len(self.niches) > self.cfg.max_niches:
            ids = self.ids()
            d = pairwise_distances(self.centres(ids), self.centres(ids))
            np.fill_diagonal(d, np.inf)
            a, b = np.unravel_index(int(np.argmin(d)), d.shape)  # first minimum in row-major order
            keep, gone = ids[min(a, b)], ids[max(a, b)]
            undone += int(split_pairs is not None and (keep, gone) in split_pairs)
            self._join(keep, gone, X, fitness, labels)
            merges += 1
        return labels, merges, undone

    # -- step 4: split ---------------------------------------------------------------
    def split(self, X: np.ndarray, fitness: np.ndarray, labels: np.ndarray, rng: np.random.Generator,
              pairs: set[tuple[int, int]] | None = None) -> tuple[np.ndarray, int]:
        """Try a random split of every niche larger than ``split_size`` (module doc), whatever the
        niche count. Adds ``(kept id, new id)`` of every split to ``pairs`` when given."""
        labels = labels.copy()
        splits = 0
        for nid in self.ids():
            idx = np.flatnonzero(labels == nid)
            if idx.size <= self.cfg.split_size:
                continue
            a, b = rng.choice(idx, size=2, replace=False)
            near_a = np.linalg.norm(X[idx] - X[a], axis=1) <= np.linalg.norm(X[idx] - X[b], axis=1)
            part_a, part_b = idx[near_a], idx[~near_a]
            if part_a.size == 0 or part_b.size == 0:
                continue
            n = self.niches[nid]
            ca = centre_update(n.centre, X[part_a], fitness[part_a])
            cb = centre_update(n.centre, X[part_b], fitness[part_b])
            r_new = n.r_merge * self.cfg.split_merge_factor
            if np.linalg.norm(ca - cb) < 2.0 * r_new:  # the halves' merge circles would intersect
                continue
            if fitness[part_b].max() > fitness[part_a].max():
                part_a, part_b, ca, cb = part_b, part_a, cb, ca
            n.centre, n.r_merge = ca, r_new
            new_id = self._open(cb, r_niche=n.r_niche, r_merge=r_new)
            labels[part_b] = new_id
            if pairs is not None:
                pairs.add((nid, new_id))
            splits += 1
        return labels, splits

    # -- step 5: grow ----------------------------------------------------------------
    def grow(self) -> None:
        g = 1.0 + self.cfg.radius_growth
        for n in self.niches.values():
            n.r_niche *= g
            n.r_merge *= g

    def initial(self, X: np.ndarray, fitness: np.ndarray) -> tuple[np.ndarray, dict[str, int]]:
        """Generation 0: one niche per individual (step 1), eq 2.10, merge, then the cap."""
        labels = self.init_each(X)
        self.update_centres(X, fitness, labels)
        labels, merges = self.merge(X, fitness, labels)
        labels, cap_merges, _ = self.enforce_cap(X, fitness, labels)
        return labels, {"opened": len(X), "merges": merges, "splits": 0, "cap_merges": cap_merges,
                        "splits_undone": 0}

    def update(self, X: np.ndarray, fitness: np.ndarray, labels: np.ndarray,
               rng: np.random.Generator) -> tuple[np.ndarray, dict[str, int]]:
        """One generation's niche update: assign, eq 2.10, merge, split, cap, grow.

        Counts: ``opened`` (step 2), ``merges`` (step 3), ``splits`` (step 4, kept ones),
        ``cap_merges`` (closest-pair merges restoring ``max_niches``) and ``splits_undone``
        (cap merges that rejoined the two halves of a split of this generation)."""
        opened_before = self._next_id
        labels = self.assign(X, labels)
        opened = self._next_id - opened_before
        self.update_centres(X, fitness, labels)
        labels, merges = self.merge(X, fitness, labels)
        pairs: set[tuple[int, int]] = set()
        labels, splits = self.split(X, fitness, labels, rng, pairs)
        labels, cap_merges, undone = self.enforce_cap(X, fitness, labels, pairs)
        self.grow()
        return labels, {"opened": opened, "merges": merges, "splits": splits, "cap_merges": cap_merges,
                        "splits_undone": undone}
