"""Mamba2 layer: a hand-written NumPy forward, scan vs chunked, streaming step, init, intermediates."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad.models.mamba2 import Mamba2

D_MODEL, L, BATCH = 32, 13, 2
LAYER = dict(d_model=D_MODEL, d_state=8, expand=2, head_dim=16, d_conv=4, chunk_size=5)  # 4 heads


@pytest.fixture(scope="module")
def layer_and_inputs():
    layer = Mamba2(**LAYER)
    u = jax.random.normal(jax.random.key(0), (BATCH, L, D_MODEL))
    variables = layer.init(jax.random.key(1), u)
    # Randomise the parameters initialised to constants (D, norm scale) so the reference checks them.
    params = dict(variables["params"])
    params["D"] = params["D"] + jax.random.normal(jax.random.key(2), params["D"].shape)
    params["norm_scale"] = params["norm_scale"] + 0.3 * jax.random.normal(
        jax.random.key(3), params["norm_scale"].shape
    )
    return layer, {"params": params}, u


def numpy_mamba2(params, u, d_state, head_dim, d_conv):
    """Mamba2 forward for one sequence u (L, d_model) in float64, token by token."""
    p = jax.tree.map(lambda a: np.asarray(a, np.float64), params)
    silu = lambda v: v / (1 + np.exp(-v))
    d_inner = p["norm_scale"].shape[0]
    H = d_inner // head_dim
    proj = u @ p["in_proj"]
    z, xbc, dt_raw = proj[:, :d_inner], proj[:, d_inner : 2 * d_inner + 2 * d_state], proj[:, -H:]
    conv = np.zeros_like(xbc)
    for t in range(len(u)):
        for k in range(d_conv):
            src = t - (d_conv - 1) + k
            if src >= 0:
                conv[t] += p["conv_weight"][k] * xbc[src]
    xbc = silu(conv + p["conv_bias"])
    x, B, C = xbc[:, :d_inner].reshape(-1, H, head_dim), xbc[:, d_inner:-d_state], xbc[:, -d_state:]
    dt = np.log1p(np.exp(dt_raw + p["dt_bias"]))
    A = -np.exp(p["A_log"])
    state = np.zeros((H, head_dim, d_state))
    y = np.zeros_like(x)
    for t in range(len(u)):
        state = np.exp(dt[t] * A)[:, None, None] * state + dt[t][:, None, None] * x[t][:, :, None] * B[t]
        y[t] = state @ C[t] + p["D"][:, None] * x[t]
    y = y.reshape(len(u), d_inner) * silu(z)
    y = y / np.sqrt(np.mean(y**2, axis=-1, keepdims=True) + 1e-5) * p["norm_scale"]
    return y @ p["out_proj"]


@pytest.mark.parametrize("scan_impl", ["chunked", "scan"])
def test_forward_matches_numpy_reference(layer_and_inputs, scan_impl):
    layer, variables, u = layer_and_inputs
    out = Mamba2(**LAYER, scan_impl=scan_impl).apply(variables, u)
    assert out.shape == (BATCH, L, D_MODEL) and out.dtype == jnp.float32
    for b in range(BATCH):
        expected = numpy_mamba2(variables["params"], np.asarray(u[b], np.float64), 8, 16, 4)
        np.testing.assert_allclose(out[b], expected, atol=1e-4, rtol=1e-4)


def test_scan_and_chunked_layers_agree(layer_and_inputs):
    _, variables, u = layer_and_inputs
    chunked = Mamba2(**LAYER, scan_impl="chunked").apply(variables, u)
    scanned = Mamba2(**LAYER, scan_impl="scan").apply(variables, u)
    np.testing.assert_allclose(chunked, scanned, atol=1e-4)


def test_step_path_equals_full_forward(layer_and_inputs):
    layer, variables, u = layer_and_inputs
    full = layer.apply(variables, u)
    step = jax.jit(lambda v, u_t, cache: layer.apply(v, u_t, cache, method=Mamba2.step))
    cache = layer.initial_cache(BATCH)
    assert cache.conv_state.shape == (BATCH, 3, 2 * D_MODEL + 2 * 8)
    assert cache.ssm_state.shape == (BATCH, 4, 16, 8)
    for t in range(L):
        out_t, cache = step(variables, u[:, t], cache)
        np.testing.assert_allclose(out_t, full[:, t], atol=1e-4, rtol=1e-4)


def test_initialisation_ranges():
    layer = Mamba2(d_model=256, d_state=4, expand=2, head_dim=1)  # 512 heads: many init samples
    params = layer.init(jax.random.key(0), jnp.zeros((1, 3, 256)))["params"]
    dt = np.asarray(jax.nn.softplus(params["dt_bias"]))
    assert dt.min() >= 1e-3 * (1 - 1e-4) and dt.max() <= 1e-1 * (1 + 1e-4)
    # Log-uniform: log10(dt) uniform on [-3, -1], mean -2 and about a quarter of samples per half-decade.
    assert abs(np.log10(dt).mean() + 2.0) < 0.1
    assert 0.15 < np.mean(dt < 10**-2.5) < 0.35
    A = np.exp(np.asarray(params["A_log"]))
    assert A.min() >= 1.0 and A.max() <= 16.0 and A.max() - A.min() > 10.0
    np.testing.assert_array_equal(params["D"], 1.0)


def test_intermediates_have_documented_shapes(layer_and_inputs):
    layer, variables, u = layer_and_inputs
    out, state = layer.apply(variables, u, mutable=["intermediates"])
    inter = state["intermediates"]
    shapes = {name: inter[name][0].shape for name in ("dt", "B", "C", "gate")}
    assert shapes == {
        "dt": (BATCH, L, 4),
        "B": (BATCH, L, 8),
        "C": (BATCH, L, 8),
        "gate": (BATCH, L, 2 * D_MODEL),
    }
    assert np.all(np.asarray(inter["dt"][0]) > 0)
    gate = np.asarray(inter["gate"][0])
    assert gate.min() >= -0.2785  # silu's minimum


def test_bad_scan_impl_and_shapes_raise():
    u = jnp.zeros((1, 4, D_MODEL))
    with pytest.raises(ValueError, match="unknown scan_impl 'fft'; valid: chunked, scan"):
        Mamba2(**LAYER, scan_impl="fft").init(jax.random.key(0), u)
    with pytest.raises(ValueError, match="head_dim 7 must divide"):
        Mamba2(d_model=D_MODEL, head_dim=7).init(jax.random.key(0), u)
    with pytest.raises(ValueError, match=r"must be \(batch, L, d_model=32\)"):
        Mamba2(**LAYER).init(jax.random.key(0), jnp.zeros((4, D_MODEL)))


def test_continue_sequence_with_cache_and_resets_matches_token_by_token_steps():
    """The temporal form (a sequence continuing from a cache, with sequence starts inside it) equals
    the streaming step path run token by token with the cache zeroed at every start."""
    layer = Mamba2(d_model=16, d_state=4, expand=2, head_dim=8, d_conv=4, chunk_size=4)
    rng = np.random.default_rng(5)
    params = layer.init(jax.random.PRNGKey(0), jnp.zeros((2, 5, 16)))
    u = jnp.asarray(rng.normal(size=(3, 11, 16)), jnp.float32)
    reset = jnp.asarray(rng.random((3, 11)) < 0.2).at[1, 0].set(True).at[2, 6].set(True)
    zero = layer.apply(params, 3, method=Mamba2.initial_cache)
    cache0 = jax.tree.map(lambda z: jnp.asarray(rng.normal(size=z.shape), jnp.float32), zero)
    out, final = layer.apply(params, u, cache0, reset, method=Mamba2.continue_sequence)
    cache, steps = cache0, []
    for t in range(u.shape[1]):
        cache = jax.tree.map(lambda c, z, t=t: jnp.where(reset[:, t].reshape((-1,) + (1,) * (c.ndim - 1)), z, c), cache, zero)
        y, cache = layer.apply(params, u[:, t], cache, method=Mamba2.step)
        steps.append(y)
    np.testing.assert_allclose(np.asarray(out), np.stack(steps, 1), atol=1e-4, rtol=1e-4)
    for a, b in zip(jax.tree.leaves(final), jax.tree.leaves(cache)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-4, rtol=1e-4)
