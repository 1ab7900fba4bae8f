"""Generalised advantage estimation over a (T, B) rollout, with time-limit bootstrapping."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def compute_gae(
    rewards: jax.Array,
    values: jax.Array,
    next_values: jax.Array,
    dones: jax.Array,
    truncations: jax.Array,
    gamma: float,
    gae_lambda: float,
) -> tuple[jax.Array, jax.Array]:
    """Advantages and value targets, both (T, B).

    Args:
      rewards, values: (T, B) r_t and V(s_t).
      next_values: (T, B) V(s'_t) of the true next observation of transition t (for an episode that
        just ended, its final observation, not the reset one).
      dones: (T, B) 1 where transition t ended its episode (terminated or truncated).
      truncations: (T, B) 1 where it ended by the time limit: the future is still worth V(s'_t).

    delta_t = r_t + gamma * (1 - terminated_t) * V(s'_t) - V(s_t)
    A_t     = delta_t + gamma * lambda * (1 - done_t) * A_{t+1}
    """
    terminated = dones * (1.0 - truncations)
    deltas = rewards + gamma * (1.0 - terminated) * next_values - values

    def backward(advantage_next, xs):
        delta, done = xs
        advantage = delta + gamma * gae_lambda * (1.0 - done) * advantage_next
        return advantage, advantage

    _, advantages = jax.lax.scan(backward, jnp.zeros_like(values[0]), (deltas, dones), reverse=True)
    return advantages, advantages + values
