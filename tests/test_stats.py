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


def test_stratified_aggregate_uses_every_seed_and_labels_small_iqms():
    a, b = np.array([0.0, 1.0, 2.0, 3.0, 4.0]), np.array([10.0, 11.0])  # uneven seeds: nothing dropped
    v, lo, hi, n = stats.stratified_aggregate([a, b], "mean", reps=REPS, seed=0)
    assert n == 7 and v == pytest.approx(31.0 / 7) and lo < v < hi
    iqm = stats.stratified_aggregate([a, b], "iqm", reps=REPS, seed=0)[0]
    from scipy.stats import trim_mean
    assert iqm == pytest.approx(trim_mean(np.concatenate([a, b]), 0.25))
    one = stats.stratified_aggregate([np.array([5.0])], "iqm", reps=REPS)
    assert one[0] == 5.0 and np.isnan(one[1]) and np.isnan(one[2])  # no CI from one score
    assert stats.metric_name(3) == "mean" and stats.metric_name(4) == "iqm"
    e = stats.interval_estimates({"x": np.array([[1.0]])}, ("iqm",), reps=REPS).iloc[0]
    assert np.isnan(e.ci_low) and e.shown_as == "mean"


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
