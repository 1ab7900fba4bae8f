"""Obstacle layouts: both forms of the dart throwing (sequential scan, parallel rounds) against a
plain one-candidate-at-a-time loop."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad.envs.scenes import dart_throwing_rounds, dart_throwing_sequential, poisson_disc


def sequential_dart_throwing(candidates: np.ndarray, n: int, min_spacing: float) -> np.ndarray:
    """The textbook pass: take candidates in order, keep one if it is min_spacing from every kept
    point, stop at n. Returns the kept points (k, 2), k <= n."""
    kept = []
    for c in candidates:
        if len(kept) < n and all(float(np.sum((p - c) ** 2)) >= min_spacing**2 for p in kept):
            kept.append(c)
    return np.asarray(kept, np.float32).reshape(-1, 2)


@pytest.mark.parametrize("form", ["poisson_disc", "sequential", "rounds"])
@pytest.mark.parametrize(
    "n, lo, hi, spacing, tries",
    [
        (50, (2.5, -3.0), (28.5, 3.0), 1.0, 160),  # the default scene: all 50 placed, the cap binds
        (12, (0.0, 0.0), (3.0, 3.0), 1.0, 40),  # crowded: far fewer than n fit
        (6, (0.0, 0.0), (50.0, 50.0), 0.5, 5),  # sparse: fewer candidates than slots
    ],
)
def test_dart_throwing_matches_a_plain_loop(form, n, lo, hi, spacing, tries):
    keys = jax.random.split(jax.random.PRNGKey(7), 64)
    # The same candidates as poisson_disc draws (its documented first step).
    all_candidates = jax.vmap(lambda k: jax.random.uniform(k, (tries, 2), minval=jnp.asarray(lo), maxval=jnp.asarray(hi)))(keys)
    if form == "poisson_disc":  # on this CPU it takes the sequential form; a GPU takes the rounds
        points, placed = jax.jit(jax.vmap(lambda k: poisson_disc(k, n, lo, hi, spacing, tries)))(keys)
    else:
        throw = dart_throwing_sequential if form == "sequential" else dart_throwing_rounds
        points, placed = jax.jit(jax.vmap(lambda c: throw(c, n, spacing)))(all_candidates)
    points, placed = np.asarray(points), np.asarray(placed)
    assert points.shape == (64, n, 2) and placed.shape == (64, n)
    for candidates, pts, ok in zip(np.asarray(all_candidates), points, placed):
        expected = sequential_dart_throwing(candidates, n, spacing)
        k = len(expected)
        assert ok.tolist() == [True] * k + [False] * (n - k)  # placed points fill a prefix of the slots
        np.testing.assert_array_equal(pts[:k], expected)
        np.testing.assert_array_equal(pts[k:], np.full((n - k, 2), 1e6, np.float32))
        gaps = np.sum((pts[:k, None] - pts[None, :k]) ** 2, axis=-1) + np.eye(k) * 1e9
        assert k == 0 or gaps.min() >= spacing**2
