"""Returns, MC advantages (thesis 2.3.3) and GAE against hand-computed values."""
import numpy as np
import pytest

from algorithms.advantages import discounted_returns, estimate, gae_advantages, mc_advantages

R = np.array([1.0, 2.0, 3.0])
V = np.array([0.5, 1.0, 1.5])
GAMMA, LAM = 0.5, 0.5
ENDS = np.array([False, False, True])
TRUNC_NV = np.array([1.0, 1.5, 4.0])   # time-limit truncation: bootstrap with V(s_T) = 4
TERM_NV = np.array([1.0, 1.5, 0.0])    # termination: no future


def test_returns_truncated_bootstrap():
    # G2 = 3 + .5*4 = 5; G1 = 2 + .5*5 = 4.5; G0 = 1 + .5*4.5 = 3.25
    np.testing.assert_allclose(discounted_returns(R, TRUNC_NV, ENDS, GAMMA), [3.25, 4.5, 5.0])


def test_returns_terminated_no_bootstrap():
    np.testing.assert_allclose(discounted_returns(R, TERM_NV, ENDS, GAMMA), [2.75, 3.5, 3.0])


def test_mc_advantages():
    adv, tgt = mc_advantages(R, V, TRUNC_NV, ENDS, GAMMA)
    np.testing.assert_allclose(adv, [2.75, 3.5, 3.5])
    np.testing.assert_allclose(tgt, [3.25, 4.5, 5.0])
    adv, _ = mc_advantages(R, V, TERM_NV, ENDS, GAMMA)
    np.testing.assert_allclose(adv, [2.25, 2.5, 1.5])


def test_gae_truncated_and_terminated():
    # deltas (trunc) 1.0, 1.75, 3.5 -> A2 = 3.5, A1 = 1.75 + .25*3.5, A0 = 1 + .25*A1
    adv, tgt = gae_advantages(R, V, TRUNC_NV, ENDS, GAMMA, LAM)
    np.testing.assert_allclose(adv, [1.65625, 2.625, 3.5])
    np.testing.assert_allclose(tgt, adv + V)
    adv, _ = gae_advantages(R, V, TERM_NV, ENDS, GAMMA, LAM)
    np.testing.assert_allclose(adv, [1.53125, 2.125, 1.5])


def test_segments_are_independent_and_gae_lambda_one_is_mc():
    r = np.concatenate([R, R]); v = np.concatenate([V, V])
    nv = np.concatenate([TERM_NV, TRUNC_NV]); e = np.concatenate([ENDS, ENDS])
    adv, _ = gae_advantages(r, v, nv, e, GAMMA, LAM)
    np.testing.assert_allclose(adv, [1.53125, 2.125, 1.5, 1.65625, 2.625, 3.5])
    mc, _ = mc_advantages(r, v, nv, e, GAMMA)
    g1, _ = gae_advantages(r, v, nv, e, GAMMA, 1.0)
    np.testing.assert_allclose(g1, mc)


def test_bad_inputs_named():
    with pytest.raises(ValueError, match="ends\\[-1\\]"):
        discounted_returns(R, TRUNC_NV, np.array([False, False, False]), GAMMA)
    with pytest.raises(ValueError, match="advantage"):
        estimate("td", R, V, TRUNC_NV, ENDS, GAMMA, LAM)
