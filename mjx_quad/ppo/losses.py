"""The PPO objective (clipped surrogate, value regression, entropy bonus) and the Gaussian policy."""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from mjx_quad.config import PPOConfig


def gaussian_log_prob(action: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """(..., A) -> (...,) log density of a diagonal Gaussian."""
    z = (action - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z**2 - log_std - 0.5 * math.log(2 * math.pi), axis=-1)


def gaussian_entropy(log_std: jax.Array) -> jax.Array:
    """(A,) -> () entropy of a diagonal Gaussian (state-independent std)."""
    return jnp.sum(log_std + 0.5 * math.log(2 * math.pi * math.e), axis=-1)


def sample_action(rng: jax.Array, mean: jax.Array, log_std: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(B, A) sampled actions and their (B,) log-probabilities."""
    action = mean + jnp.exp(log_std) * jax.random.normal(rng, mean.shape)
    return action, gaussian_log_prob(action, mean, log_std)


class Minibatch(NamedTuple):
    obs: dict  # {"proprio": (M, 93) normalised, "depth": (M, F, H, W)}
    action: jax.Array  # (M, A)
    log_prob: jax.Array  # (M,) under the policy that collected the data
    advantage: jax.Array  # (M,)
    target: jax.Array  # (M,) value targets (GAE returns)


def ppo_loss(params, batch: Minibatch, policy_value_apply, cfg: PPOConfig) -> tuple[jax.Array, dict]:
    """-L_clip + value_cost * L_V - entropy_cost * H (the paper's J(theta, phi)).

    `policy_value_apply(params, obs) -> (mean (M, A), log_std (A,), value (M,))`.
    `batch.advantage` is used as given: the train step normalises it per minibatch, with statistics
    taken over every device's share of the minibatch."""
    mean, log_std, value = policy_value_apply(params, batch.obs)
    log_prob = gaussian_log_prob(batch.action, mean, log_std)
    advantage = batch.advantage  # normalised by the caller (across devices) when configured
    ratio = jnp.exp(log_prob - batch.log_prob)
    clipped = jnp.clip(ratio, 1.0 - cfg.clip_epsilon, 1.0 + cfg.clip_epsilon)
    policy_loss = -jnp.mean(jnp.minimum(ratio * advantage, clipped * advantage))

    value_loss = 0.5 * jnp.mean((value - batch.target) ** 2)
    entropy = gaussian_entropy(log_std)
    total = policy_loss + cfg.value_cost * value_loss - cfg.entropy_cost * entropy
    stats = {
        "policy_loss": policy_loss, "value_loss": value_loss, "entropy": entropy,
        "approx_kl": jnp.mean((ratio - 1.0) - (log_prob - batch.log_prob)),
        "clip_fraction": jnp.mean(jnp.abs(ratio - 1.0) > cfg.clip_epsilon),
    }  # fmt: skip
    return total, stats
