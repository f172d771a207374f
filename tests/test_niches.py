"""Dynamic niche clustering: eq 2.10 by hand, assignment, merge (figure 2.4), split, the cap, growth."""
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
    rm = np.array([ns.niches[i].r_merge for i in ids])
    assert np.all(d >= rm[:, None] + rm[None, :])  # no two merge circles intersect: nothing left to merge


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


def _niches(cfg: NicheConfig, centres: list, labels: list) -> tuple[NicheSet, np.ndarray]:
    ns = NicheSet(cfg)
    for c in centres:
        ns._open(np.asarray(c, dtype=np.float64))
    return ns, np.asarray(labels, dtype=np.int64)


def test_merge_when_the_merge_circles_intersect_figure_2_4():
    """d = 5 merges (5 < 3 + 3, the text's d < r_merge would not); d = 6.5 does not."""
    X = np.array([[-3.0, 0.0], [3.0, 0.0], [5.0, 0.0], [20.0, 0.0], [26.5, 0.0]])
    f = np.array([1.0, 1.0, 2.0, 1.0, 1.0])
    ns, labels = _niches(NicheConfig(r_merge=3.0, r_niche=4.0), [[0, 0], [5, 0], [20, 0], [26.5, 0]],
                         [0, 0, 1, 2, 3])
    labels, merges = ns.merge(X, f, labels)
    assert merges == 1 and ns.ids() == [0, 2, 3] and labels.tolist() == [0, 0, 0, 2, 3]
    n = ns.niches[0]
    # eq 2.10 over the three members: (-3*1 + 3*1 + 5*2) / 4 = 2.5; the farthest member (-3) is 5.5 away
    np.testing.assert_allclose(n.centre, [2.5, 0.0])
    assert n.r_niche == pytest.approx(5.5) and n.r_merge == 3.0   # radius found so that all are included
    assert ns.niches[2].r_niche == 4.0                             # untouched


def test_merge_happens_at_and_above_the_cap():
    X = np.array([[0.0], [5.0], [50.0]])
    for cap in (1, 2, 3):
        ns, labels = _niches(NicheConfig(max_niches=cap, r_merge=3.0), [[0.0], [5.0], [50.0]], [0, 1, 2])
        labels, merges = ns.merge(X, np.ones(3), labels)
        assert merges == 1 and labels.tolist() == [0, 0, 2], cap


def test_enforce_cap_merges_closest_pairs_until_the_cap_holds():
    """Centres 0, 10, 17, 30 (r_merge 1: no circle merges), cap 2: first 10 + 17 (d 7) -> 13.5,
    then 0 + 13.5 (d 13.5 < 16.5) -> eq 2.10 centre 9 over members 0, 10, 17, reach 9."""
    X = np.array([[0.0], [10.0], [17.0], [30.0]])
    ns, labels = _niches(NicheConfig(max_niches=2, r_merge=1.0, r_niche=4.0), X.tolist(), [0, 1, 2, 3])
    labels, merges = ns.merge(X, np.ones(4), labels)
    assert merges == 0
    labels, cap_merges, undone = ns.enforce_cap(X, np.ones(4), labels)
    assert cap_merges == 2 and undone == 0 and labels.tolist() == [0, 0, 0, 3] and ns.ids() == [0, 3]
    np.testing.assert_allclose(ns.niches[0].centre, [9.0])
    assert ns.niches[0].r_niche == pytest.approx(9.0) and ns.niches[3].r_niche == 4.0
    labels2, m2, _ = ns.enforce_cap(X, np.ones(4), labels)  # at the cap: nothing to do
    assert m2 == 0 and np.array_equal(labels2, labels)


def test_initial_population_above_the_cap_ends_at_the_cap():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(128, 100))  # pairwise distances ~ 14: no merge circles (r 3) intersect
    ns = NicheSet(NicheConfig(max_niches=100))
    labels, counts = ns.initial(X, rng.uniform(1, 2, size=128))
    assert counts == {"opened": 128, "merges": 0, "splits": 0, "cap_merges": 28, "splits_undone": 0}
    assert len(ns.niches) == 100
    _check_partition(ns, labels, 128)


def _two_cluster_niche(far: float) -> tuple[np.ndarray, np.ndarray]:
    """Niche 0: 5 members at x = 0 and 5 at x = 10; niche 1 at x = 100, niche 2 at x = far."""
    X = np.array([[0.0]] * 5 + [[10.0]] * 5 + [[100.0], [far]])
    return X, np.array([0] * 10 + [1, 2])


@pytest.mark.parametrize("far, undone", [(103.0, 0), (200.0, 1)])
def test_split_at_the_cap_then_the_cap_merges_the_closest_pair(far, undone):
    """Cap 3, three niches: niche 0 (10 > split_size 4 members) splits into x=0 / x=10 (d 10 >= 2 * 0.5);
    the cap then merges the closest pair: niches 1 + 2 when they are 3 apart, the two halves when 100."""
    X, start = _two_cluster_niche(far)
    f = np.ones(len(X))
    f[7] = 5.0  # the best member is at x = 10: that half keeps id 0
    kept = 0
    for seed in range(20):
        ns, labels = _niches(NicheConfig(max_niches=3, r_merge=1.0, split_size=4), [[5.0], [100.0], [far]], start)
        pairs: set = set()
        labels, splits = ns.split(X, f, labels, np.random.default_rng(seed), pairs)
        if not splits:  # both seeds drawn in one cluster: one half is empty, nothing happens
            assert labels.tolist() == start.tolist() and len(ns.niches) == 3
            continue
        kept += 1
        assert splits == 1 and pairs == {(0, 3)} and len(ns.niches) == 4
        assert labels[:10].tolist() == [3] * 5 + [0] * 5
        np.testing.assert_allclose(ns.niches[0].centre, [10.0])  # eq 2.10: that half's members are all at 10
        assert ns.niches[0].r_merge == ns.niches[3].r_merge == 0.5
        labels, cap_merges, n_undone = ns.enforce_cap(X, f, labels, pairs)
        assert cap_merges == 1 and n_undone == undone and len(ns.niches) == 3
        if undone:
            assert labels.tolist() == start.tolist()
            np.testing.assert_allclose(ns.niches[0].centre, [90.0 / 14])  # (5 * 0 * 1 + 10 * (1+1+5+1+1)) / 14
        else:
            assert labels.tolist() == [3] * 5 + [0] * 5 + [1, 1]
            np.testing.assert_allclose(ns.niches[1].centre, [101.5])
    assert kept >= 5  # seeds in different clusters: probability 50/90 per try


def test_update_at_the_cap_reports_every_count():
    X, labels = _two_cluster_niche(103.0)
    X = np.concatenate([X, [[110.0]]])  # a new member outside every r_niche: the cap is reached, it joins 103
    labels = np.concatenate([labels, [-1]])
    for seed in range(20):
        ns, _ = _niches(NicheConfig(max_niches=3, r_merge=1.0, r_niche=4.0, split_size=4),
                        [[5.0], [100.0], [103.0]], labels.clip(0))
        out, counts = ns.update(X, np.ones(len(X)), labels, np.random.default_rng(seed))
        assert counts["opened"] == 0 and counts["merges"] == 0 and len(ns.niches) == 3
        assert counts["splits"] == counts["cap_merges"] <= 1 and counts["splits_undone"] == 0
        # centre of niche 2 -> 106.5; a split (d 10) is paid for by merging niches 1 and 2 (d 6.5)
        assert out[-1] == out[-2] == (1 if counts["splits"] else 2)
        _check_partition(ns, out, len(X))
        assert all(n.r_niche >= 4.04 for n in ns.niches.values())  # grown by 1 %
