"""PPO pieces against hand-computed numbers."""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad.config import PPOConfig
from mjx_quad.ppo.gae import compute_gae
from mjx_quad.ppo.losses import Minibatch, gaussian_entropy, gaussian_log_prob, ppo_loss
from mjx_quad.ppo.rollout import rollout, values_where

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


def test_values_where_evaluates_only_masked_rows_in_groups():
    obs = {"x": jnp.arange(10.0)[:, None] * jnp.ones((10, 3))}
    mask = jnp.array([1, 0, 1, 1, 0, 1, 1, 0, 1, 1], jnp.float32)  # 7 rows: three groups of 3
    seen = []

    def value(o):
        seen.append(o["x"].shape[0])  # traced once: the group size
        return jnp.sum(o["x"], axis=1) + 1.0

    got = jax.jit(lambda o, m: values_where(value, o, m, 3))(obs, mask)
    np.testing.assert_allclose(got, np.where(np.asarray(mask) > 0, 3 * np.arange(10.0) + 1.0, 0.0))
    assert seen == [3]
    np.testing.assert_allclose(values_where(value, obs, jnp.zeros(10), 4), np.zeros(10))


class _Toy(NamedTuple):  # the fields of EnvState that a rollout reads
    obs: dict
    final_obs: dict
    reward: jax.Array
    done: jax.Array
    truncated: jax.Array
    metrics: dict
    clock: jax.Array


def test_feed_forward_rollout_bootstraps_like_a_value_pass_on_every_final_observation():
    # A toy env whose episodes hit a time limit (4 steps) or terminate (x > 2.5): the rollout must
    # give each transition the value of its true next observation, as a direct V(final_obs) does,
    # with more truncations in one step than one bootstrap group holds.
    batch, limit = 6, 4

    def env_step(s, action):
        x = s.obs["x"] + action
        clock = s.clock + 1
        terminated, truncated = x[:, 0] > 2.5, (clock >= limit) & ~(x[:, 0] > 2.5)
        done = terminated | truncated
        reset = {"x": jnp.zeros_like(x)}
        obs = {"x": jnp.where(done[:, None], reset["x"], x)}
        return _Toy(obs, {"x": x}, x[:, 0], done.astype(jnp.float32), truncated.astype(jnp.float32), {},
                    jnp.where(done, 0, clock))  # fmt: skip

    def value(obs, carry):
        return jnp.tanh(obs["x"][:, 0]) * 3.0 + 0.5

    def act(obs, key, agent):
        action = jax.random.uniform(key, (obs["x"].shape[0], 1), maxval=1.0)
        return action, jnp.zeros(obs["x"].shape[0]), value(obs, None), None

    start = _Toy({"x": jnp.zeros((batch, 1))}, {"x": jnp.zeros((batch, 1))}, jnp.zeros(batch), jnp.zeros(batch),
                 jnp.zeros(batch), {}, jnp.zeros(batch, jnp.int32))  # fmt: skip
    (_, _), traj = jax.jit(lambda s, k: rollout(env_step, act, value, s, None, k, 9, bootstrap_group=2))(
        start, jax.random.key(0)
    )
    # Reference: replay the same actions and take V(final_obs) of every step directly.
    s, want = start, []
    for t in range(9):
        s = env_step(s, traj.action[t])
        want.append(value(s.final_obs, None))
    want = np.stack(want)
    terminated = np.asarray(traj.done) * (1 - np.asarray(traj.truncated))
    assert np.asarray(traj.truncated).sum(axis=1).max() > 2  # a step that needs several groups
    assert terminated.sum() > 0
    np.testing.assert_allclose(np.where(terminated > 0, 0.0, traj.next_value), np.where(terminated > 0, 0.0, want),
                               rtol=1e-6)  # fmt: skip
