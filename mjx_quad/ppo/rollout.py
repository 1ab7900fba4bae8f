"""Collecting experience: a `lax.scan` of policy + environment steps over all environments."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax

from mjx_quad.envs.quadruped_env import EnvState


class Transition(NamedTuple):
    """One rollout, time-major: every leaf is (T, B, ...)."""

    obs: dict  # raw observations the actions were chosen from
    action: jax.Array  # (T, B, A) sampled (unclipped) actions
    log_prob: jax.Array  # (T, B)
    value: jax.Array  # (T, B) V(s_t)
    next_value: jax.Array  # (T, B) V of the true next observation (the final one where an episode ended)
    reward: jax.Array  # (T, B)
    done: jax.Array  # (T, B)
    truncated: jax.Array  # (T, B)
    metrics: dict  # (T, B) per-episode totals, valid where done


def rollout(
    env_step: Callable[[EnvState, jax.Array], EnvState],
    act: Callable[[dict, jax.Array], tuple[jax.Array, jax.Array, jax.Array]],
    value: Callable[[dict], jax.Array],
    env_state: EnvState,
    rng: jax.Array,
    unroll_length: int,
) -> tuple[EnvState, Transition]:
    """Runs `unroll_length` batched steps. `act(obs, rng) -> (action, log_prob, value)` and
    `env_step` work on the whole batch (B environments)."""

    def one_step(carry, key):
        state = carry
        action, log_prob, v = act(state.obs, key)
        next_state = env_step(state, action)
        transition = Transition(
            obs=state.obs, action=action, log_prob=log_prob, value=v, next_value=value(next_state.final_obs),
            reward=next_state.reward, done=next_state.done, truncated=next_state.truncated,
            metrics=next_state.metrics,
        )  # fmt: skip
        return next_state, transition

    keys = jax.random.split(rng, unroll_length)
    return jax.lax.scan(one_step, env_state, keys)
