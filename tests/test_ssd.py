"""SSD core against a plain sequential float64 NumPy loop of the recurrence."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad.models.ssd import segsum, ssd_chunked, ssd_scan, ssd_step

H, P, N = 3, 4, 5


def sequential_reference(x, dt, A, B, C, initial_state=None, reset=None):
    """h_t = exp(dt_t A) h_{t-1} + dt_t x_t B_t^T, y_t = h_t C_t, token by token in float64."""
    x, dt, A, B, C = (np.asarray(v, np.float64) for v in (x, dt, A, B, C))
    L = x.shape[0]
    state = np.zeros((H, P, N)) if initial_state is None else np.asarray(initial_state, np.float64)
    ys = np.zeros((L, H, P))
    for t in range(L):
        for h in range(H):
            decay = 0.0 if (reset is not None and reset[t]) else np.exp(dt[t, h] * A[h])
            state[h] = decay * state[h] + dt[t, h] * np.outer(x[t, h], B[t])
            ys[t, h] = state[h] @ C[t]
    return ys, state


def random_inputs(seed, L, dt_range=(1e-3, 1e-1)):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(L, H, P)).astype(np.float32)
    dt = np.exp(rng.uniform(np.log(dt_range[0]), np.log(dt_range[1]), size=(L, H))).astype(np.float32)
    A = -rng.uniform(1.0, 16.0, size=(H,)).astype(np.float32)
    B = rng.normal(size=(L, N)).astype(np.float32)
    C = rng.normal(size=(L, N)).astype(np.float32)
    return x, dt, A, B, C


scan_jit = jax.jit(ssd_scan)
chunked_jit = jax.jit(ssd_chunked, static_argnames="chunk_size")


def run_step_loop(x, dt, A, B, C, initial_state=None, reset=None):
    state = jnp.zeros((H, P, N)) if initial_state is None else jnp.asarray(initial_state)
    step = jax.jit(ssd_step)
    ys = []
    for t in range(x.shape[0]):
        r = None if reset is None else jnp.asarray(reset[t])
        y, state = step(state, x[t], dt[t], A, B[t], C[t], r)
        ys.append(y)
    return jnp.stack(ys), state


def test_segsum_matches_explicit_sums():
    a = np.array([-0.5, -1.0, -0.25, -2.0], np.float32)
    got = np.asarray(segsum(jnp.asarray(a)))
    for i in range(4):
        for j in range(4):
            expected = a[j + 1 : i + 1].sum() if i >= j else -np.inf
            assert got[i, j] == pytest.approx(expected, abs=1e-6)


@pytest.mark.parametrize("L", [1, 5, 17, 64, 100])
@pytest.mark.parametrize("with_state", [False, True])
@pytest.mark.parametrize("with_reset", [False, True])
def test_scan_chunked_step_match_sequential_loop(L, with_state, with_reset):
    x, dt, A, B, C = random_inputs(L, L)
    rng = np.random.default_rng(100 + L)
    initial_state = rng.normal(size=(H, P, N)).astype(np.float32) if with_state else None
    reset = None
    if with_reset:
        reset = rng.random(L) < 0.15
        reset[L // 2] = True  # at least one reset, also for L = 1 (a reset at token 0 drops h_0)
    y_ref, state_ref = sequential_reference(x, dt, A, B, C, initial_state, reset)
    r = None if reset is None else jnp.asarray(reset)
    tol = dict(atol=1e-4, rtol=1e-4)

    y, state = scan_jit(x, dt, A, B, C, initial_state, r)
    np.testing.assert_allclose(y, y_ref, **tol)
    np.testing.assert_allclose(state, state_ref, **tol)
    for chunk_size in (16, 7, 64):  # 16, 7 divide none of 5, 17, 100; 64 makes L <= 64 one chunk (the model)
        y, state = chunked_jit(x, dt, A, B, C, chunk_size=chunk_size, initial_state=initial_state, reset=r)
        np.testing.assert_allclose(y, y_ref, **tol)
        np.testing.assert_allclose(state, state_ref, **tol)
    if L <= 17:  # the per-token Python loop is slow; short sequences exercise it fully
        y, state = run_step_loop(x, dt, A, B, C, initial_state, reset)
        np.testing.assert_allclose(y, y_ref, **tol)
        np.testing.assert_allclose(state, state_ref, **tol)


def test_gradients_of_scan_and_chunked_agree_and_are_finite():
    L = 37
    x, dt, A, B, C = random_inputs(7, L)
    rng = np.random.default_rng(8)
    proj_y = jnp.asarray(rng.normal(size=(L, H, P)), jnp.float32)
    proj_state = jnp.asarray(rng.normal(size=(H, P, N)), jnp.float32)
    reset = jnp.asarray(rng.random(L) < 0.1)

    def loss(fn, x, dt, A, B, C):
        y, state = fn(x, dt, A, B, C)
        return jnp.sum(y * proj_y) + jnp.sum(state * proj_state)

    scan_fn = lambda *a: ssd_scan(*a, reset=reset)
    chunked_fn = lambda *a: ssd_chunked(*a, chunk_size=8, reset=reset)
    argnums = (0, 1, 2, 3, 4)
    g_scan = jax.jit(jax.grad(functools.partial(loss, scan_fn), argnums))(x, dt, A, B, C)
    g_chunked = jax.jit(jax.grad(functools.partial(loss, chunked_fn), argnums))(x, dt, A, B, C)
    for name, a, b in zip("x dt A B C".split(), g_scan, g_chunked, strict=True):
        assert np.all(np.isfinite(a)) and np.all(np.isfinite(b)), name
        np.testing.assert_allclose(a, b, atol=1e-3, rtol=1e-3, err_msg=name)
        assert np.abs(a).max() > 0, name


@pytest.mark.parametrize("dt_value", [1e-6, 1e3])
def test_extreme_dt_is_finite_and_correct(dt_value):
    L = 40
    x, _, A, B, C = random_inputs(3, L)
    dt = np.full((L, H), dt_value, np.float32)
    y_ref, state_ref = sequential_reference(x, dt, A, B, C)
    for y, state in (scan_jit(x, dt, A, B, C), chunked_jit(x, dt, A, B, C, chunk_size=16)):
        assert np.all(np.isfinite(y)) and np.all(np.isfinite(state))
        np.testing.assert_allclose(y, y_ref, atol=1e-4 * max(1.0, dt_value), rtol=1e-4)
        np.testing.assert_allclose(state, state_ref, atol=1e-4 * max(1.0, dt_value), rtol=1e-4)
    grad = jax.jit(jax.grad(lambda d: jnp.sum(ssd_chunked(x, d, A, B, C, chunk_size=16)[0])))(jnp.asarray(dt))
    assert np.all(np.isfinite(grad))


def test_bad_shapes_raise_one_line_errors():
    x, dt, A, B, C = random_inputs(0, 6)
    with pytest.raises(ValueError, match="dt must be"):
        ssd_scan(x, dt[:, :2], A, B, C)
    with pytest.raises(ValueError, match="chunk_size must be a positive int"):
        ssd_chunked(x, dt, A, B, C, chunk_size=0)
