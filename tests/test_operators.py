"""EA operators against hand computations under fixed generators (thesis eqs 2.2-2.9)."""
import numpy as np
import pytest

from algorithms import operators as ops
from algorithms.policies import PolicySpec, forward_batch


def test_directional_crossover_matches_eq_2_2_and_stays_on_segment():
    x1, x2 = np.array([0.0, 1.0, 2.0, -4.0]), np.array([2.0, 1.0, 0.0, 4.0])
    child, _, gamma = ops.directional_crossover(x1, x2, np.random.default_rng(7))
    g = np.random.default_rng(7).uniform(0.0, 1.0, size=4)
    np.testing.assert_array_equal(gamma, g)
    np.testing.assert_allclose(child, (1 - g) * x2 + g * x1, rtol=0, atol=1e-15)
    # hand value of gene 0: (1 - g0) * 2 + g0 * 0
    assert child[0] == pytest.approx(2.0 * (1.0 - g[0]))
    assert child[1] == 1.0
    lo, hi = np.minimum(x1, x2), np.maximum(x1, x2)
    assert np.all(child >= lo) and np.all(child <= hi)


def test_directional_crossover_many_genes_inside_box():
    rng = np.random.default_rng(0)
    x1, x2 = rng.normal(size=1000), rng.normal(size=1000)
    child, m, _ = ops.directional_crossover(x1, x2, rng, np.full(1000, 0.05), np.full(1000, -0.05))
    assert np.all(child >= np.minimum(x1, x2)) and np.all(child <= np.maximum(x1, x2))
    assert np.all(np.abs(m) <= 0.05)


def test_multi_parent_weights_sum_to_one_and_child_is_weighted_sum():
    alpha = ops.simplex_weights(4, np.random.default_rng(3))
    assert alpha.sum() == pytest.approx(1.0, abs=1e-12) and np.all(alpha > 0)
    parents = np.array([[1.0, 0.0], [0.0, 1.0], [2.0, 2.0], [-1.0, 3.0]])
    child = ops.multi_parent_crossover(parents, np.array([0.1, 0.2, 0.3, 0.4]))
    # by hand: x = 0.1*1 + 0 + 0.6 - 0.4 = 0.3 ; y = 0 + 0.2 + 0.6 + 1.2 = 2.0
    np.testing.assert_allclose(child, [0.3, 2.0], atol=1e-12)
    with pytest.raises(ValueError, match="sum to"):
        ops.multi_parent_crossover(parents, np.array([0.5, 0.5, 0.5, 0.5]))


def test_tournament_probabilities_exact():
    np.testing.assert_allclose(ops.tournament_probabilities(3, 0.6), [0.6, 0.24, 0.16])
    np.testing.assert_allclose(ops.tournament_probabilities(8, 0.6).sum(), 1.0)
    np.testing.assert_allclose(ops.tournament_probabilities(1, 0.6), [1.0])


def test_tournament_selection_frequencies():
    rng = np.random.default_rng(11)
    fitness = np.array([3.0, 1.0, 2.0])  # ranks: 0 best, 2 second, 1 worst
    n = 40000
    picks = np.array([ops.tournament_select(fitness, 3, 0.6, rng) for _ in range(n)])
    freq = np.bincount(picks, minlength=3) / n
    # best 0.6, second 0.6*0.4, last 0.4^2; 5 sigma is < 0.013
    np.testing.assert_allclose(freq[[0, 2, 1]], [0.6, 0.24, 0.16], atol=0.013)
    # size 3 out of 5: the overall best wins iff drawn (3/5) and taken (0.6) = 0.36
    f5 = np.arange(5.0)
    wins = np.mean([ops.tournament_select(f5, 3, 0.6, rng) == 4 for _ in range(20000)])
    assert abs(wins - 0.36) < 0.02
    assert all(ops.tournament_select(f5, 8, 0.6, rng, exclude=[4]) != 4 for _ in range(300))


def test_kill_probabilities_and_replacement():
    p = ops.kill_probabilities(25, 20)
    np.testing.assert_allclose(p[:20], 0.0)
    np.testing.assert_allclose(p[20:], [0.2, 0.4, 0.6, 0.8, 1.0])
    np.testing.assert_allclose(ops.kill_probabilities(20, 20), 0.0)
    rng = np.random.default_rng(5)
    fitness = rng.normal(size=40)
    order = np.argsort(-fitness)
    for _ in range(300):
        kill = ops.replacement_kills(fitness, 20, rng)
        assert not kill[order[:20]].any()   # protected ranks survive
        assert kill[order[-1]]              # the worst always dies
    # expected kills (n - s + 1) / 2 = 10.5
    mean_kills = np.mean([ops.replacement_kills(fitness, 20, rng).sum() for _ in range(2000)])
    assert abs(mean_kills - 10.5) < 0.2


def test_creep_mutation_matches_eqs_2_4_2_5_and_clips_momentum():
    x, m = np.array([0.0, 1.0, 2.0]), np.array([0.05, -0.05, 0.0])
    sigma, decay, gain = 0.5, 0.9, 0.1
    bound = ops.momentum_bound(sigma)
    x_new, m_new, mask = ops.creep_mutation(x, m, np.random.default_rng(2), p_mutation=1.0, sigma=sigma,
                                            decay=decay, gain=gain, m_max=bound)
    r = np.random.default_rng(2)
    r.uniform(size=3)
    delta = r.normal(m, sigma)
    np.testing.assert_allclose(x_new, x + delta, atol=1e-15)
    np.testing.assert_allclose(m_new, np.clip(decay * m + gain * delta, -bound, bound), atol=1e-15)
    assert mask.all()
    # a huge gain pushes momentum to the bound, never to sigma/10 or beyond
    m = np.zeros(2000)
    rng = np.random.default_rng(0)
    for _ in range(5):
        _, m, _ = ops.creep_mutation(np.zeros(2000), m, rng, p_mutation=1.0, sigma=1.0, decay=0.9, gain=10.0,
                                     m_max=ops.momentum_bound(1.0))
    assert np.abs(m).max() < 0.1 and np.abs(m).max() > 0.0999


def test_creep_mutation_rate():
    rng = np.random.default_rng(1)
    _, _, mask = ops.creep_mutation(np.zeros(100000), np.zeros(100000), rng, p_mutation=0.01, sigma=1.0,
                                    decay=0.9, gain=0.1, m_max=0.099)
    assert abs(mask.mean() - 0.01) < 0.0015


@pytest.mark.parametrize("kind", ["ffnn", "rnn"])
def test_sm_g_sum_sensitivity_matches_finite_differences(kind):
    spec = PolicySpec.make((2, 3, 2), kind, rnn_units=2)
    rng = np.random.default_rng(4)
    w = spec.xavier(rng) + 0.1 * rng.normal(size=spec.n_params)
    obs = rng.normal(size=(5, 2))

    def outputs(flat):  # (N, m): feed-forward samples or an RNN sequence from h = 0
        params = spec.unflatten(flat[None])
        if not spec.recurrent:
            return np.stack([forward_batch(spec, params, o[None])[0][0] for o in obs])
        h, ys = None, []
        for o in obs:
            y, h = forward_batch(spec, params, o[None], h)
            ys.append(y[0])
        return np.stack(ys)

    eps = 1e-6
    grad = np.zeros((spec.n_params, spec.act_dim))
    for j in range(spec.n_params):
        e = np.zeros(spec.n_params)
        e[j] = eps
        grad[j] = (outputs(w + e).mean(0) - outputs(w - e).mean(0)) / (2 * eps)
    expected = np.maximum(np.sqrt((grad ** 2).sum(1)), 1e-3)
    s = ops.sm_g_sum_sensitivity(spec, w, obs, floor=1e-3)
    np.testing.assert_allclose(s, expected, rtol=1e-5, atol=1e-8)
