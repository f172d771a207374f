"""numpy / torch policy agreement, RNN memory, flat layout, batch-row independence."""
import numpy as np
import pytest
import torch

from algorithms.policies import NetworkPolicy, PolicySpec, forward_batch, make_torch_policy


@pytest.mark.parametrize("layers", [(6, 32, 16, 1), (21, 64, 32, 32, 6)])
def test_numpy_and_torch_ffnn_agree(layers):
    spec = PolicySpec.make(layers, "ffnn")
    rng = np.random.default_rng(0)
    flat = spec.xavier(rng)
    obs = rng.normal(size=(50, spec.obs_dim))
    a_np, _ = forward_batch(spec, spec.unflatten(np.repeat(flat[None], 50, 0)), obs)
    net32 = make_torch_policy(spec, flat)
    with torch.no_grad():
        a32 = net32(torch.as_tensor(obs, dtype=torch.float32)).numpy()
        a64 = make_torch_policy(spec, flat, dtype=torch.float64)(torch.as_tensor(obs)).numpy()
    np.testing.assert_allclose(a32, a_np, rtol=0, atol=1e-6)
    np.testing.assert_allclose(a64, a_np, rtol=0, atol=1e-12)
    np.testing.assert_allclose(net32.get_flat(), flat, atol=1e-7)


def test_numpy_and_torch_rnn_agree_over_a_sequence():
    spec = PolicySpec.make((6, 32, 16, 1), "rnn", rnn_units=16)
    rng = np.random.default_rng(1)
    flat = spec.xavier(rng)
    T, B = 30, 4
    obs = rng.normal(size=(T, B, 6))
    params = spec.unflatten(np.repeat(flat[None], B, 0))
    h, ys = None, []
    for t in range(T):
        y, h = forward_batch(spec, params, obs[t], h)
        ys.append(y)
    ys = np.stack(ys)
    with torch.no_grad():
        y32, h32 = make_torch_policy(spec, flat)(torch.as_tensor(obs, dtype=torch.float32))
        y64, _ = make_torch_policy(spec, flat, dtype=torch.float64)(torch.as_tensor(obs))
    np.testing.assert_allclose(y32.numpy(), ys, rtol=0, atol=1e-6)
    np.testing.assert_allclose(h32.numpy(), h, rtol=0, atol=1e-6)
    np.testing.assert_allclose(y64.numpy(), ys, rtol=0, atol=1e-12)


def test_rnn_output_depends_on_history():
    spec = PolicySpec.make((3, 8, 2), "rnn", rnn_units=16)
    pol = NetworkPolicy(spec, spec.xavier(np.random.default_rng(2)) * 3)
    x0a, x0b, x1 = np.array([1.0, -1.0, 0.5]), np.array([-1.0, 1.0, -0.5]), np.array([0.2, 0.2, 0.2])
    _, ha = pol.act(x0a, pol.initial_state())
    _, hb = pol.act(x0b, pol.initial_state())
    ya, _ = pol.act(x1, ha)
    yb, _ = pol.act(x1, hb)
    assert np.abs(ya - yb).max() > 1e-3
    ff = NetworkPolicy(PolicySpec.make((3, 8, 2), "ffnn"), PolicySpec.make((3, 8, 2)).xavier(np.random.default_rng(2)))
    assert np.array_equal(ff.act(x1, None)[0], ff.act(x1, ff.act(x0a, None)[1])[0])


@pytest.mark.parametrize("dtype", ["float64", "float32"])
@pytest.mark.parametrize("kind", ["ffnn", "rnn"])
def test_forward_batch_rows_are_independent_of_the_batch(kind, dtype):
    """The EA needs bitwise identical actions whatever the batch (workers, compaction, NetworkPolicy)."""
    spec = PolicySpec.make((21, 64, 32, 32, 6), kind, dtype=dtype)
    rng = np.random.default_rng(3)
    flat = spec.xavier(rng, 97)
    obs = rng.normal(size=(97, 21))
    full, _ = forward_batch(spec, spec.unflatten(flat.astype(dtype)), obs.astype(dtype))
    assert full.dtype == np.dtype(dtype)
    for sub in (np.arange(1), np.arange(3, 40), np.arange(0, 97, 2), np.array([90, 5, 13])):
        part, _ = forward_batch(spec, spec.unflatten(flat[sub].astype(dtype)), obs[sub].astype(dtype))
        assert np.array_equal(part, full[sub])
    single = NetworkPolicy(spec, flat[17]).act(obs[17], NetworkPolicy(spec, flat[17]).initial_state())[0]
    assert np.array_equal(single, full[17])


def test_flat_layout_and_xavier_bounds():
    spec = PolicySpec.make((6, 32, 16, 1), "rnn", rnn_units=16)
    assert spec.n_params == 16 * 6 + 16 * 16 + 16 + 32 * 16 + 32 + 16 * 32 + 16 + 16 + 1
    flat = spec.xavier(np.random.default_rng(0))
    blocks = spec.unflatten(flat)
    assert np.abs(blocks["l0.W"]).max() <= np.sqrt(6 / (16 + 32))
    assert np.all(blocks["l0.b"] == 0)


@pytest.mark.parametrize("kind", ["ffnn", "rnn"])
def test_float32_inference_is_close_to_float64_and_round_trips(kind):
    spec64 = PolicySpec.make((21, 64, 32, 32, 6), kind)
    spec32 = PolicySpec.make((21, 64, 32, 32, 6), kind, dtype="float32")
    rng = np.random.default_rng(8)
    flat = spec64.xavier(rng, 40)
    obs = rng.normal(size=(40, 21))
    a64, _ = forward_batch(spec64, spec64.unflatten(flat), obs)
    a32, _ = forward_batch(spec32, spec32.unflatten(flat.astype(np.float32)), obs.astype(np.float32))
    assert a32.dtype == np.float32 and 0 < np.abs(a32 - a64).max() < 1e-5  # rounding only
    # out= receives the same actions, cast exactly to float64 (the batch's control buffer)
    out = np.full((40, 6), np.nan)
    a_out, _ = forward_batch(spec32, spec32.unflatten(flat.astype(np.float32)), obs.astype(np.float32), out=out)
    assert a_out is out and np.array_equal(out, a32.astype(np.float64))
    # a NetworkPolicy keeps its float64 genome and acts in float32; saved and loaded it still does
    pol = NetworkPolicy(spec32, flat[5])
    assert pol.flat.dtype == np.float64 and np.array_equal(pol.flat, flat[5])
    h = pol.initial_state()
    assert h is None or h.dtype == np.float32
    assert np.array_equal(pol.act(obs[5], h)[0], a32[5])
    back = NetworkPolicy.from_arrays(pol.to_arrays())
    assert back.spec == spec32 and np.array_equal(back.act(obs[5], h)[0], a32[5])
    # arrays written before dtype_bits existed load as float64
    old = {k: v for k, v in NetworkPolicy(spec64, flat[5]).to_arrays().items() if k != "dtype_bits"}
    assert NetworkPolicy.from_arrays(old).spec == spec64


def test_unknown_dtype_names_the_allowed_values():
    with pytest.raises(ValueError, match=r"'dtype'='float16'.*\['float64', 'float32'\]"):
        PolicySpec.make((3, 4, 1), dtype="float16")
