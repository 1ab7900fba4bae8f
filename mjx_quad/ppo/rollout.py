"""Collecting experience: a `lax.scan` of policy + environment steps over all environments."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from mjx_quad.envs.quadruped_env import EnvState


class Transition(NamedTuple):
    """One rollout, time-major: every leaf is (T, B, ...)."""

    obs: dict  # raw observations the actions were chosen from
    action: jax.Array  # (T, B, A) sampled (unclipped) actions
    log_prob: jax.Array  # (T, B)
    value: jax.Array  # (T, B) V(s_t)
    # (T, B) V of the true next observation: V(s_{t+1}), or V(final observation) where the episode
    # hit its time limit. Where an episode terminated it is unused (GAE multiplies it by 0), and
    # feed-forward rollouts leave V(reset observation) there.
    next_value: jax.Array
    reward: jax.Array  # (T, B)
    done: jax.Array  # (T, B)
    truncated: jax.Array  # (T, B)
    metrics: dict  # (T, B) per-episode totals, valid where done
    start: Any  # (T, B) bool, s_t is an episode's first observation (recurrent policies); None otherwise


def values_where(value: Callable[[dict], jax.Array], obs: dict, mask: jax.Array, group: int) -> jax.Array:
    """V(obs) at the rows where `mask` (B,) is set and 0 elsewhere, evaluating `value` on `group`
    rows at a time (as many groups as set rows need), not on all B rows.

    A time limit truncates about B / episode_length environments per step, so the bootstrap value of
    their final observations costs one small group instead of a network pass over the whole batch.
    """
    batch = mask.shape[0]
    group = min(group, batch)

    def body(carry):
        remaining, out = carry
        rows = jnp.nonzero(remaining, size=group, fill_value=batch)[0]  # (group,), batch = no row
        picked = jax.tree.map(lambda x: jnp.take(x, rows, axis=0, mode="clip"), obs)
        out = out.at[rows].set(value(picked), mode="drop")
        return remaining.at[rows].set(False, mode="drop"), out

    _, out = jax.lax.while_loop(lambda c: jnp.any(c[0]), body, (mask > 0, jnp.zeros(batch, jnp.float32)))
    return out


def rollout(
    env_step: Callable[[EnvState, jax.Array], EnvState],
    act: Callable,
    value: Callable,
    env_state: EnvState,
    agent: Any,
    rng: jax.Array,
    unroll_length: int,
    bootstrap_group: int | None = None,
) -> tuple[tuple[EnvState, Any], Transition]:
    """Runs `unroll_length` batched steps over B environments.

    `act(obs, rng, agent) -> (action, log_prob, value, carry)` and `value(obs, carry) -> (B,)`.
    `agent` is None for feed-forward policies, or {"carry": recurrent state, "start": (B,) bool}
    for recurrent ones: the carry after s_t is handed on, and `start` becomes the step's `done`.

    Recurrent policies evaluate `value` on every step's true next observation (its value depends on
    the carry). Feed-forward ones reuse V(s_{t+1}) from the next step's `act` and evaluate `value`
    only on the final observations of time-limited episodes, `bootstrap_group` rows at a time
    (default: the whole batch), plus once on the observations after the last step.
    """
    feed_forward = agent is None
    group = bootstrap_group or env_state.truncated.shape[0]

    def one_step(carry, key):
        state, agent = carry
        action, log_prob, v, recurrent = act(state.obs, key, agent)
        next_state = env_step(state, action)
        if feed_forward:
            next_value = values_where(lambda o: value(o, None), next_state.final_obs, next_state.truncated, group)
        else:
            next_value = value(next_state.final_obs, recurrent)
        transition = Transition(
            obs=state.obs, action=action, log_prob=log_prob, value=v, next_value=next_value,
            reward=next_state.reward, done=next_state.done, truncated=next_state.truncated,
            metrics=next_state.metrics, start=None if feed_forward else agent["start"],
        )  # fmt: skip
        next_agent = None if feed_forward else {"carry": recurrent, "start": next_state.done > 0}
        return (next_state, next_agent), transition

    keys = jax.random.split(rng, unroll_length)
    (env_state, agent), traj = jax.lax.scan(one_step, (env_state, agent), keys)
    if feed_forward:
        # V(s_{t+1}) is the next step's V(s_t); after the last step it takes one more evaluation.
        following = jnp.concatenate([traj.value[1:], value(env_state.obs, None)[None]], axis=0)
        traj = traj._replace(next_value=jnp.where(traj.truncated > 0, traj.next_value, following))
    return (env_state, agent), traj
