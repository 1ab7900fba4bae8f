"""PPO pieces against hand-computed numbers."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad.config import PPOConfig
from mjx_quad.ppo.gae import compute_gae
from mjx_quad.ppo.losses import Minibatch, gaussian_entropy, gaussian_log_prob, ppo_loss

R = jnp.array([[1.0], [2.0], [3.0]])
V = jnp.array([[0.5], [0.6], [0.7]])
NEXT_V = jnp.array([[0.6], [0.7], [0.8]])
G, LAM = 0.9, 0.8  # gamma * lambda = 0.72


@pytest.mark.parametrize(
    "done, truncated, expected",
    [
        # delta = (1.04, 2.03, 3.02); A2 = 3.02, A1 = 2.03 + .72 * 3.02, A0 = 1.04 + .72 * A1
        ([0, 0, 0], [0, 0, 0], [4.067168, 4.2044, 3.02]),
        # terminated at t=1: delta1 = 2 - 0.6 = 1.4 and nothing flows back past it
        ([0, 1, 0], [0, 0, 0], [1.04 + 0.72 * 1.4, 1.4, 3.02]),
        # time limit at t=1: delta1 keeps the bootstrap 0.9 * 0.7, but A2 still does not flow back
        ([0, 1, 0], [0, 1, 0], [1.04 + 0.72 * 2.03, 2.03, 3.02]),
    ],
)
def test_gae_matches_hand_computation(done, truncated, expected):
    d = jnp.asarray(done, jnp.float32)[:, None]
    t = jnp.asarray(truncated, jnp.float32)[:, None]
    adv, ret = compute_gae(R, V, NEXT_V, d, t, G, LAM)
    np.testing.assert_allclose(np.asarray(adv[:, 0]), expected, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(ret[:, 0]), np.asarray(expected) + np.asarray(V[:, 0]), rtol=1e-6)


def test_gae_batches_independently():
    rng = np.random.default_rng(0)
    r, v, nv = (jnp.asarray(rng.normal(size=(5, 4)), jnp.float32) for _ in range(3))
    d = jnp.asarray(rng.random((5, 4)) < 0.3, jnp.float32)
    adv, _ = compute_gae(r, v, nv, d, jnp.zeros_like(d), 0.99, 0.95)
    for b in range(4):
        adv_b, _ = compute_gae(r[:, b:b + 1], v[:, b:b + 1], nv[:, b:b + 1], d[:, b:b + 1], jnp.zeros((5, 1)), 0.99, 0.95)
        np.testing.assert_allclose(np.asarray(adv[:, b]), np.asarray(adv_b[:, 0]), rtol=1e-6)


def test_gaussian_log_prob_and_entropy():
    mean, log_std = jnp.array([0.5, -1.0]), jnp.log(jnp.array([0.5, 2.0]))
    a = jnp.array([1.0, 0.0])
    # Sum of two normal log-densities written out.
    expected = sum(-0.5 * ((x - m) / s) ** 2 - math.log(s) - 0.5 * math.log(2 * math.pi)
                   for x, m, s in ((1.0, 0.5, 0.5), (0.0, -1.0, 2.0)))  # fmt: skip
    assert float(gaussian_log_prob(a, mean, log_std)) == pytest.approx(expected, rel=1e-6)
    expected_h = sum(0.5 * math.log(2 * math.pi * math.e * s * s) for s in (0.5, 2.0))
    assert float(gaussian_entropy(log_std)) == pytest.approx(expected_h, rel=1e-6)


def test_ppo_loss_clips_the_ratio():
    cfg = PPOConfig(clip_epsilon=0.2, value_cost=0.5, entropy_cost=0.0)
    log_std = jnp.zeros(1)

    def policy_value_apply(params, obs):
        return params["mean"] * jnp.ones((2, 1)), log_std, jnp.zeros(2)

    action = jnp.zeros((2, 1))
    old = gaussian_log_prob(action, jnp.zeros((2, 1)), log_std)
    batch = Minibatch(obs={}, action=action, log_prob=old, advantage=jnp.array([1.0, -1.0]), target=jnp.array([1.0, 3.0]))
    # mean = 1: ratio = exp(-0.5) = 0.607 for both samples.
    loss, stats = ppo_loss({"mean": jnp.float32(1.0)}, batch, policy_value_apply, cfg)
    ratio = math.exp(-0.5)
    # A=+1: min(0.607, clip=0.8) = 0.607; A=-1: min(-0.607, -0.8) = -0.8  -> mean -(0.607-0.8)/2
    expected_policy = -((ratio * 1.0) + (-0.8)) / 2
    assert float(stats["policy_loss"]) == pytest.approx(expected_policy, rel=1e-5)
    assert float(stats["value_loss"]) == pytest.approx(0.5 * (1 + 9) / 2)
    assert float(loss) == pytest.approx(expected_policy + 0.5 * 2.5, rel=1e-5)
    # The clipped sample passes no gradient: d loss / d mean comes from the A=+1 sample only.
    g = jax.grad(lambda m: ppo_loss({"mean": m}, batch, policy_value_apply, cfg)[0])(jnp.float32(1.0))
    # d/dm [-(exp(-m^2/2) * 1) / 2] = m exp(-m^2/2) / 2
    assert float(g) == pytest.approx(ratio / 2, rel=1e-5)
