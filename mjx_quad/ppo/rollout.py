"""Collecting experience: a `lax.scan` of policy + environment steps over all environments."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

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
    start: Any  # (T, B) bool, s_t is an episode's first observation (recurrent policies); None otherwise


def rollout(
    env_step: Callable[[EnvState, jax.Array], EnvState],
    act: Callable,
    value: Callable,
    env_state: EnvState,
    agent: Any,
    rng: jax.Array,
    unroll_length: int,
) -> tuple[tuple[EnvState, Any], Transition]:
    """Runs `unroll_length` batched steps over B environments.

    `act(obs, rng, agent) -> (action, log_prob, value, carry)` and `value(obs, carry) -> (B,)`.
    `agent` is None for feed-forward policies, or {"carry": recurrent state, "start": (B,) bool}
    for recurrent ones: the carry after s_t is handed on, and `start` becomes the step's `done`.
    """

    def one_step(carry, key):
        state, agent = carry
        action, log_prob, v, recurrent = act(state.obs, key, agent)
        next_state = env_step(state, action)
        transition = Transition(
            obs=state.obs, action=action, log_prob=log_prob, value=v,
            next_value=value(next_state.final_obs, recurrent), reward=next_state.reward, done=next_state.done,
            truncated=next_state.truncated, metrics=next_state.metrics,
            start=None if agent is None else agent["start"],
        )  # fmt: skip
        next_agent = None if agent is None else {"carry": recurrent, "start": next_state.done > 0}
        return (next_state, next_agent), transition

    keys = jax.random.split(rng, unroll_length)
    return jax.lax.scan(one_step, (env_state, agent), keys)
