"""Statistics against hand-computed values."""
from __future__ import annotations

import numpy as np
import pytest

from bench.analysis import stats

REPS = 200


def test_iqm_of_known_array_and_seeded_ci():
    x = np.arange(8.0).reshape(-1, 1)  # IQM = mean of the middle half {2, 3, 4, 5} = 3.5
    est = stats.interval_estimates({"a": x}, ("iqm", "mean", "median"), reps=REPS, seed=3).set_index("metric")
    assert est.loc["iqm", "value"] == pytest.approx(3.5)
    assert est.loc["mean", "value"] == pytest.approx(3.5)
    assert est.loc["iqm", "ci_low"] < 3.5 < est.loc["iqm", "ci_high"]
    again = stats.interval_estimates({"a": x}, ("iqm",), reps=REPS, seed=3)
    assert again.ci_low.iloc[0] == est.loc["iqm", "ci_low"]  # seeded bootstrap repeats
    y = np.array([[0.0], [1.0], [2.0], [100.0]])  # IQM drops the outliers: mean(1, 2) = 1.5
    assert stats.interval_estimates({"y": y}, ("iqm",), reps=REPS).value.iloc[0] == pytest.approx(1.5)


def test_normalisation_uses_fixed_file_numbers():
    table = stats.load_normalization("v1")
    dp = table["thesis/double_pendulum"]
    assert dp["reference"] == 7200.0 and dp["random"] < 1000
    assert stats.normalize(dp["reference"], "thesis/double_pendulum") == pytest.approx(1.0)
    assert stats.normalize(dp["random"], "thesis/double_pendulum") == pytest.approx(0.0)
    custom = {"t": {"random": 10.0, "reference": 110.0}}
    np.testing.assert_allclose(stats.normalize([10.0, 60.0, 210.0], "t", custom), [0.0, 0.5, 2.0])
    with pytest.raises(KeyError, match="no normalization entry"):
        stats.normalize(1.0, "nope", custom)


def test_probability_of_improvement_known_answers():
    hi, lo = np.array([3.0, 4.0, 5.0]), np.array([0.0, 1.0, 2.0])
    assert stats.probability_of_improvement(hi, lo, reps=REPS) == (1.0, 1.0, 1.0)
    assert stats.probability_of_improvement(lo, hi, reps=REPS) == (0.0, 0.0, 0.0)
    p, a, b = stats.probability_of_improvement(hi, hi.copy(), reps=REPS)
    assert p == 0.5 and a < 0.5 < b
    # interleaved: x = {1, 3}, y = {2}: P(x > y) = 1/2 exactly
    assert stats.probability_of_improvement(np.array([1.0, 3.0]), np.array([2.0]), reps=REPS)[0] == 0.5


def test_adding_a_method_moves_no_earlier_number():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(5, 2)), rng.normal(size=(5, 2))
    one = stats.interval_estimates({"a": a}, ("iqm",), reps=REPS, seed=1)
    two = stats.interval_estimates({"a": a, "b": b}, ("iqm",), reps=REPS, seed=1)
    assert one.iloc[0].to_dict() == two[two.label == "a"].iloc[0].to_dict()


def test_performance_profile_and_sample_efficiency():
    s = np.array([[0.1], [0.3], [0.6], [0.9]])
    prof, ci = stats.performance_profile({"a": s}, np.array([0.0, 0.5, 1.0]), reps=REPS)
    np.testing.assert_allclose(prof["a"], [1.0, 0.5, 0.0])
    curves = {"a": np.stack([np.linspace(0, 1, 5)] * 4)[:, None, :]}  # 4 identical runs
    iqm, ci = stats.sample_efficiency(curves, reps=50)
    np.testing.assert_allclose(iqm["a"], np.linspace(0, 1, 5))
    np.testing.assert_allclose(ci["a"][0], np.linspace(0, 1, 5))


def test_random_policy_entry_regenerates():
    # v1.json's walker2d "random" entry, recomputed as its random_how says
    entry = stats.load_normalization()["thesis/walker2d"]
    r = stats.random_policy_returns("thesis/walker2d", episodes=entry["random_episodes"], seed=0)
    assert round(float(r.mean()), 3) == entry["random"] and round(float(r.std()), 3) == entry["random_std"]


def test_normalization_refuses_constants_of_another_task_version():
    table = {"thesis/walker2d": {**stats.load_normalization()["thesis/walker2d"], "task_version": "thesis/walker2d@9"}}
    with pytest.raises(stats.NormalizationMismatch, match=r"computed for 'thesis/walker2d@9', the registered task "
                                                          r"is 'thesis/walker2d@0'"):
        stats.normalize(100.0, "thesis/walker2d", table)
    assert stats.check_normalization("thesis/walker2d", stats.load_normalization()) is None


def test_stratified_aggregate_uses_every_seed_weighs_tasks_equally_and_labels_small_iqms():
    a, b = np.array([0.0, 1.0, 2.0, 3.0, 4.0]), np.array([10.0, 11.0])  # uneven seeds: nothing dropped
    v, lo, hi, n = stats.stratified_aggregate([a, b], "mean", reps=REPS, seed=0)
    # equal task weight: the mean of the task means (2 + 10.5) / 2, not the pooled 31 / 7
    assert n == 7 and v == pytest.approx(6.25) and lo < v < hi
    # weights a: 0.1 each, b: 0.25 each; the middle half of the mass [0.25, 0.75] holds
    # 0.05 of 2, 0.1 of 3, 0.1 of 4 and 0.25 of 10: (0.1 + 0.3 + 0.4 + 2.5) / 0.5 = 6.6
    iqm = stats.stratified_aggregate([a, b], "iqm", reps=REPS, seed=0)[0]
    assert iqm == pytest.approx(6.6)
    one = stats.stratified_aggregate([np.array([5.0])], "iqm", reps=REPS)
    assert one[0] == 5.0 and np.isnan(one[1]) and np.isnan(one[2])  # no CI from one score
    assert stats.metric_name(3) == "mean" and stats.metric_name(4) == "iqm"
    e = stats.interval_estimates({"x": np.array([[1.0]])}, ("iqm",), reps=REPS).iloc[0]
    assert np.isnan(e.ci_low) and e.shown_as == "mean"


def test_weighted_iqm_by_hand():
    # tasks A = {0, 1}, B = {0.5}, C = {0.2, 0.4, 0.9}: weights 1/6, 1/3, 1/9 per score
    # sorted with cumulative mass: 0 (1/6), 0.2 (5/18), 0.4 (7/18), 0.5 (13/18), 0.9 (15/18), 1 (1)
    # inside [1/4, 3/4]: 1/36 of 0.2, 4/36 of 0.4, 12/36 of 0.5, 1/36 of 0.9 -> (8.7 / 36) / 0.5 = 8.7 / 18
    per = [np.array([0.0, 1.0]), np.array([0.5]), np.array([0.2, 0.4, 0.9])]
    x, w = stats.task_weights(per)
    np.testing.assert_allclose(w, [1 / 6, 1 / 6, 1 / 3, 1 / 9, 1 / 9, 1 / 9])
    assert stats.weighted_trimmed_mean(x, w) == pytest.approx(8.7 / 18)
    assert stats.stratified_aggregate(per, "iqm", reps=REPS)[0] == pytest.approx(8.7 / 18)
    assert stats.stratified_aggregate(per, "median", reps=REPS)[0] == 0.5  # 0.5 spans mass 7/18..13/18
    # equal seeds, 4 per task: the weighted IQM is rliable's IQM of the (runs x tasks) matrix
    m = np.random.default_rng(2).normal(size=(4, 3))
    from rliable import metrics
    assert stats.stratified_aggregate([m[:, j] for j in range(3)], "iqm", reps=REPS)[0] == \
        pytest.approx(metrics.aggregate_iqm(m))


def test_a_task_with_more_seeds_does_not_outweigh_the_others():
    # the attack: the quick profile's 10-seed double pendulum next to 3-seed tasks. Pooled, the same
    # per-task values gave an IQM of 0.545 with 10 seeds and 0.0 with 3
    from scipy.stats import trim_mean
    ten, three, zeros = np.ones(10), np.ones(3), np.zeros(3)
    assert trim_mean(np.concatenate([ten, zeros, zeros, zeros]), 0.25) == pytest.approx(6 / 11)  # the defect
    # equal weight: 1.0 holds the top quarter of the mass, the middle half is all 0.0
    assert stats.stratified_aggregate([ten, zeros, zeros, zeros], "iqm", reps=REPS)[0] == pytest.approx(0.0)
    assert stats.stratified_aggregate([three, zeros, zeros, zeros], "iqm", reps=REPS)[0] == pytest.approx(0.0)
    # a non-zero case by hand: tasks {1 x k}, {0.2, 0.4, 0.6}, {0, 0.5, 1}; 1.0 holds mass 1/3 + 1/9
    # from 5/9; inside [1/4, 3/4]: 0.75/9 of 0.4, 1/9 of 0.5, 1/9 of 0.6, 1.75/9 of 1.0 -> 3.15/9 / 0.5 = 0.7
    b, c = np.array([0.2, 0.4, 0.6]), np.array([0.0, 0.5, 1.0])
    for k in (10, 3):
        assert stats.stratified_aggregate([np.ones(k), b, c], "iqm", reps=REPS)[0] == pytest.approx(0.7)
        assert stats.stratified_aggregate([np.ones(k), b, c], "mean", reps=REPS)[0] == pytest.approx(1.9 / 3)
    assert trim_mean(np.concatenate([np.ones(10), b, c]), 0.25) == pytest.approx(0.95)  # pooled: 0.95 vs 0.7
    # a task's scores repeated 3 times (9 seeds with the 3-seed distribution): the same aggregate
    a3 = np.array([0.1, 0.5, 0.9])
    assert stats.stratified_aggregate([np.repeat(a3, 3), b, c], "iqm", reps=REPS)[0] == \
        pytest.approx(stats.stratified_aggregate([a3, b, c], "iqm", reps=REPS)[0])
    assert "weighted equally" in stats.AGGREGATE_RULE


def test_stratified_profile_equals_rliable_on_equal_seeds_and_keeps_uneven_ones():
    rng = np.random.default_rng(1)
    m = rng.normal(size=(5, 3))
    taus = np.linspace(-2, 2, 9)
    mine, _ = stats.stratified_profile([m[:, j] for j in range(3)], taus, reps=REPS)
    ref, _ = stats.performance_profile({"x": m}, taus, reps=REPS)
    np.testing.assert_allclose(mine, ref["x"])
    # uneven seeds: task 0 has 1 of 2 above 0, task 1 has 3 of 3 -> (0.5 + 1) / 2
    p, band = stats.stratified_profile([np.array([-1.0, 1.0]), np.array([1.0, 2.0, 3.0])], np.array([0.0]), reps=REPS)
    assert p[0] == pytest.approx(0.75) and band[0, 0] <= 0.75 <= band[1, 0]


def test_a_broken_task_registry_does_not_turn_off_the_version_check(monkeypatch):
    """Only an unknown task skips the version test; a registry that fails otherwise is an error (it
    used to give None, and None passed every entry)."""
    import tasks.registry

    table = {"thesis/walker2d": {**stats.load_normalization()["thesis/walker2d"], "task_version": "thesis/walker2d@9"}}

    def broken(name):
        raise RuntimeError("registry import failed")

    monkeypatch.setattr(tasks.registry, "get_task", broken)
    with pytest.raises(RuntimeError, match="registry import failed"):
        stats.check_normalization("thesis/walker2d", table)


def test_an_entry_of_an_unregistered_task_is_reported_unchecked():
    table = {"gym/NoSuchTask-v0": {"random": 0.0, "reference": 1.0, "task_version": "gym/NoSuchTask-v0@1"}}
    with pytest.warns(stats.NormalizationUnchecked, match="not checked: the task is not registered"):
        assert stats.check_normalization("gym/NoSuchTask-v0", table) is None
