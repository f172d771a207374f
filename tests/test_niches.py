"""Dynamic niche clustering: eq 2.10 by hand, assignment, merge, split, growth."""
import numpy as np
import pytest

from algorithms.niches import NicheConfig, NicheSet, centre_update, positive_weights


def _check_partition(ns: NicheSet, labels: np.ndarray, n: int) -> None:
    assert labels.shape == (n,)
    assert set(labels.tolist()) == set(ns.niches)  # every label a niche, every niche non-empty


def test_centre_update_eq_2_10_by_hand():
    c = centre_update(np.array([0.0, 0.0]), np.array([[1.0, 0.0], [0.0, 2.0]]), np.array([1.0, 3.0]))
    np.testing.assert_allclose(c, [0.25, 1.5])  # (1*1 + 0*3)/4, (0*1 + 2*3)/4
    c = centre_update(np.array([1.0, 1.0]), np.array([[2.0, 1.0], [1.0, 3.0]]), np.array([2.0, 2.0]))
    np.testing.assert_allclose(c, [1.5, 2.0])


def test_negative_fitness_is_shifted_positive():
    np.testing.assert_allclose(positive_weights(np.array([2.0, 5.0])), [2.0, 5.0])
    np.testing.assert_allclose(positive_weights(np.array([-1.0, 1.0])), [0.002, 2.002])
    np.testing.assert_allclose(positive_weights(np.array([-3.0, -3.0])), [1.0, 1.0])
    c = centre_update(np.zeros(1), np.array([[0.0], [10.0]]), np.array([-1.0, 1.0]))
    np.testing.assert_allclose(c, [10.0 * 2.002 / 2.004])


def test_assign_joins_nearest_within_radius_opens_then_falls_back():
    ns = NicheSet(NicheConfig(max_niches=3, r_niche=4.0, r_merge=3.0))
    X = np.array([[0.0, 0.0], [10.0, 0.0], [1.0, 0.0], [9.0, 0.5], [20.0, 0.0], [21.0, 0.0], [40.0, 0.0]])
    labels = np.concatenate([ns.init_each(X[:2]), -np.ones(5, dtype=np.int64)])
    labels = ns.assign(X, labels)
    assert labels[2] == labels[0] and labels[3] == labels[1]
    assert labels[4] not in (labels[0], labels[1])      # opened the third niche
    assert labels[5] == labels[4]                        # joins the niche opened in the same call
    assert labels[6] == labels[4]                        # max_niches reached: nearest (centre 20)
    _check_partition(ns, labels, 7)


def test_merge_close_niches_and_keep_far_ones():
    ns = NicheSet(NicheConfig(r_merge=3.0, r_niche=4.0))
    X = np.array([[0.0, 0.0], [2.0, 0.0], [10.0, 0.0], [10.0, 2.5], [30.0, 0.0]])
    labels = ns.init_each(X)
    f = np.ones(5)
    labels, merges = ns.merge(X, f, labels)
    assert merges == 2 and len(ns.niches) == 3
    assert labels[0] == labels[1] and labels[2] == labels[3] and len({labels[0], labels[2], labels[4]}) == 3
    np.testing.assert_allclose(ns.niches[int(labels[0])].centre, [1.0, 0.0])
    _check_partition(ns, labels, 5)


def test_merge_random_population_partition():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(200, 3)) * 3
    ns = NicheSet(NicheConfig(r_merge=3.0))
    labels, _ = ns.merge(X, rng.normal(size=200), ns.init_each(X))
    _check_partition(ns, labels, 200)
    ids = ns.ids()
    c = ns.centres(ids)
    d = np.linalg.norm(c[:, None] - c[None], axis=-1) + np.eye(len(ids)) * 1e9
    assert d.min() >= 3.0  # nothing left to merge


def test_split_separates_two_clusters_and_keeps_partition():
    rng = np.random.default_rng(1)
    X = np.concatenate([rng.normal(size=(40, 2)) * 0.1, rng.normal(size=(40, 2)) * 0.1 + [5.0, 0.0]])
    f = np.concatenate([np.ones(40), 2 * np.ones(40)])
    f[45] = 10.0
    by_cluster = 0
    for seed in range(10):
        ns = NicheSet(NicheConfig(split_size=64, split_merge_factor=0.5, r_merge=3.0))
        ns._open(X.mean(0))
        labels, splits = ns.split(X, f, np.zeros(80, dtype=np.int64), np.random.default_rng(seed))
        _check_partition(ns, labels, 80)
        if not splits:
            continue
        assert len(ns.niches) == 2 and all(n.r_merge == pytest.approx(1.5) for n in ns.niches.values())
        c = ns.centres()
        assert np.linalg.norm(c[0] - c[1]) >= 1.5
        assert labels[np.argmax(f)] == 0  # the half with the best member keeps the id
        if len(set(labels[:40])) == 1 and len(set(labels[40:])) == 1 and labels[0] != labels[40]:
            by_cluster += 1
    # seeds in different clusters (prob 40/79 per try) split exactly along the clusters
    assert by_cluster >= 2


def test_split_refused_when_halves_are_too_close():
    rng = np.random.default_rng(2)
    X = rng.normal(size=(100, 2)) * 0.01
    ns = NicheSet(NicheConfig(split_size=64))
    ns._open(X.mean(0))
    labels, splits = ns.split(X, np.ones(100), np.zeros(100, dtype=np.int64), rng)
    assert splits == 0 and len(ns.niches) == 1


def test_radii_grow():
    ns = NicheSet(NicheConfig(r_merge=3.0, r_niche=4.0, radius_growth=0.1))
    ns.init_each(np.zeros((1, 2)))
    ns.grow()
    ns.grow()
    n = ns.niches[0]
    assert n.r_merge == pytest.approx(3.63) and n.r_niche == pytest.approx(4.84)
