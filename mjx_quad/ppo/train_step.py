"""One PPO iteration as a pure function (the paper's Algorithm 1), and its jitted, multi-seed,
multi-device wrapper.

    rollout (all envs, `unroll_length` steps)  ->  GAE  ->  `num_epochs` x shuffled minibatch SGD
    ->  update the observation normaliser  ->  advance the curriculum (via env_steps)

`make_train_chunk` vmaps the iteration over seeds, shards environments and minibatches over all
devices (those of every process under `jax.distributed`) with `shard_map` (gradients and
statistics averaged across them), fuses `iterations_per_call` iterations in a `lax.scan`, and jits
the lot: one XLA program per call.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from brax.training.acme import running_statistics
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from mjx_quad.config import PPOConfig, RunConfig
from mjx_quad.envs import METRIC_NAMES, QuadrupedEnv
from mjx_quad.envs.curriculum import obstacle_density
from mjx_quad.models.policies import ActorCritic
from mjx_quad.ppo.gae import compute_gae
from mjx_quad.ppo.losses import Minibatch, gaussian_log_prob, ppo_loss
from mjx_quad.ppo.rollout import rollout

AXIS = "data"  # mesh axis over which environments and minibatches are sharded


class TrainState(NamedTuple):
    params: Any  # {"policy": ..., "value": ...}
    opt_state: Any
    normalizer: running_statistics.RunningStatisticsState  # running mean/std of proprio
    env_state: Any  # batched EnvState, (num_envs, ...)
    rng: jax.Array
    env_steps: jax.Array  # int32, environment steps taken so far (drives LR decay and curriculum)
    iteration: jax.Array  # int32
    agent: Any = None  # temporal policies: {"carry": recurrent state per env, "start": (num_envs,) bool}


def make_optimizer(cfg: PPOConfig) -> optax.GradientTransformation:
    """Adam for the policy and for the value network, each with its own global-norm clip, so the
    value loss (returns of hundreds) cannot shrink the policy's gradient through a shared norm."""
    total_updates = cfg.num_iterations * cfg.num_epochs * cfg.num_minibatches

    def adam(lr: float) -> optax.GradientTransformation:
        schedule = optax.linear_schedule(lr, 0.0, total_updates) if cfg.lr_schedule == "linear" else lr
        # One flat vector per network: the same maths, but the clip and Adam run as a handful of
        # kernels instead of several per parameter array (~250 arrays for SSD-Mamba2).
        return optax.flatten(
            optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(schedule, eps=cfg.adam_eps))
        )

    def labels(params):
        return {k: jax.tree.map(lambda _, k=k: k, v) for k, v in params.items()}

    return optax.multi_transform({"policy": adam(cfg.policy_learning_rate), "value": adam(cfg.value_learning_rate)}, labels)


def normalize_obs(normalizer, obs: dict, clip: float | None) -> dict:
    return {"proprio": running_statistics.normalize(obs["proprio"], normalizer, clip), "depth": obs["depth"]}


def init_train_state(env: QuadrupedEnv, ac: ActorCritic, cfg: RunConfig, rng: jax.Array) -> TrainState:
    """Fresh parameters, optimiser, normaliser and a batch of `num_envs` reset environments (with
    `ppo.stagger_episodes`, each part-way through its first episode's time limit)."""
    k_params, k_env, k_next, k_stagger = jax.random.split(rng, 4)
    params = ac.init(k_params)
    density = obstacle_density(cfg.env.curriculum, 0, cfg.ppo.total_env_steps)
    env_state = jax.vmap(lambda k: env.reset(k, density))(jax.random.split(k_env, cfg.ppo.num_envs))
    if cfg.ppo.stagger_episodes:
        limit = cfg.env.termination.episode_length
        elapsed = jax.random.randint(k_stagger, (cfg.ppo.num_envs,), 0, limit, jnp.int32)
        episode = env_state.info.episode.replace(length=elapsed)
        env_state = env_state.replace(info=env_state.info.replace(episode=episode))
    normalizer = running_statistics.init_state(jax.ShapeDtypeStruct(env.observation_shapes["proprio"], jnp.float32))
    agent = None
    if ac.initial_carry is not None:
        agent = {"carry": ac.initial_carry(cfg.ppo.num_envs), "start": jnp.ones(cfg.ppo.num_envs, bool)}
    return TrainState(
        params=params, opt_state=make_optimizer(cfg.ppo).init(params), normalizer=normalizer,
        env_state=env_state, rng=k_next, env_steps=jnp.int32(0), iteration=jnp.int32(0), agent=agent,
    )  # fmt: skip


def make_iteration(env: QuadrupedEnv, ac: ActorCritic, cfg: RunConfig, num_shards: int = 1):
    """`iteration(state) -> (state, metrics)` for one seed. With num_shards > 1 it runs inside
    shard_map on 1/num_shards of the environments and averages over the mesh axis AXIS."""
    ppo = cfg.ppo
    sharded = num_shards > 1
    local_envs = ppo.num_envs // num_shards
    local_minibatch = ppo.minibatch_size // num_shards
    temporal = ac.initial_carry is not None
    if temporal and local_envs % ppo.num_minibatches:
        raise ValueError(
            f"temporal policies train on whole unrolls: ppo.num_envs={ppo.num_envs} (per device {local_envs}) "
            f"must be divisible by the number of minibatches ({ppo.num_minibatches})"
        )
    optimizer = make_optimizer(ppo)
    env_step = jax.vmap(env.step)
    clip = ppo.obs_clip if ppo.normalize_observations else None

    def mean_all(x):  # mean over this shard, then over shards: the global mean of equal-size shards
        x = jnp.mean(x)
        return jax.lax.pmean(x, AXIS) if sharded else x

    def local_slice(x):  # this shard's rows of a (num_envs, ...) array drawn identically on all shards
        if not sharded:
            return x
        return jax.lax.dynamic_slice_in_dim(x, jax.lax.axis_index(AXIS) * local_envs, local_envs)

    def iteration(state: TrainState):
        rng, k_roll, k_sgd = jax.random.split(state.rng, 3)
        density = obstacle_density(cfg.env.curriculum, state.env_steps, ppo.total_env_steps)
        env_state = env.set_density(state.env_state, density)
        params, normalizer = state.params, state.normalizer

        def sample(mean, log_std, key):
            # Noise for all environments from one key, then this shard's rows: any sharding samples
            # the same actions as one device.
            noise = local_slice(jax.random.normal(key, (ppo.num_envs, mean.shape[-1])))
            action = mean + jnp.exp(log_std) * noise
            return action, gaussian_log_prob(action, mean, log_std)

        def one_step(obs):
            return jax.tree.map(lambda x: x[:, None], normalize_obs(normalizer, obs, clip))

        def act(obs, key, agent):
            if not temporal:
                mean, log_std, v = ac.policy_value_apply(params, normalize_obs(normalizer, obs, clip))
                return (*sample(mean, log_std, key), v, None)
            seq, start = one_step(obs), agent["start"][:, None]
            mean, log_std, policy_carry = ac.policy_sequence(params, seq, agent["carry"]["policy"], start)
            v, value_carry = ac.value_sequence(params, seq, agent["carry"]["value"], start)
            return (*sample(mean[:, 0], log_std, key), v[:, 0], {"policy": policy_carry, "value": value_carry})

        def value(obs, carry):
            if not temporal:
                return ac.value_apply(params, normalize_obs(normalizer, obs, clip))
            v, _ = ac.value_sequence(params, one_step(obs), carry["value"], jnp.zeros((local_envs, 1), bool))
            return v[:, 0]

        (env_state, agent), traj = rollout(
            env_step, act, value, env_state, state.agent, k_roll, ppo.unroll_length, ppo.bootstrap_group
        )
        advantage, target = compute_gae(
            traj.reward * ppo.reward_scaling, traj.value, traj.next_value, traj.done, traj.truncated,
            ppo.gamma, ppo.gae_lambda,
        )  # fmt: skip

        n = local_envs * ppo.unroll_length
        if temporal:
            # Whole unrolls per environment, (envs, T, ...), each with the state it started from.
            env_major = lambda x: jnp.swapaxes(x, 0, 1)  # noqa: E731
            seq_obs = jax.tree.map(env_major, normalize_obs(normalizer, traj.obs, clip))
            seq_obs |= {"carry": state.agent["carry"], "start": env_major(traj.start)}
            data = Minibatch(
                obs=seq_obs, action=env_major(traj.action), log_prob=env_major(traj.log_prob),
                advantage=env_major(advantage), target=env_major(target),
            )  # fmt: skip
            rows, per_minibatch = local_envs, local_envs // ppo.num_minibatches
        else:
            flat = lambda x: x.reshape((n,) + x.shape[2:])  # noqa: E731
            data = Minibatch(
                obs=jax.tree.map(flat, normalize_obs(normalizer, traj.obs, clip)), action=flat(traj.action),
                log_prob=flat(traj.log_prob), advantage=flat(advantage), target=flat(target),
            )  # fmt: skip
            rows, per_minibatch = n, local_minibatch

        def sequence_policy_value(params, obs):
            net_obs = {"proprio": obs["proprio"], "depth": obs["depth"]}
            mean, log_std, _ = ac.policy_sequence(params, net_obs, obs["carry"]["policy"], obs["start"])
            v, _ = ac.value_sequence(params, net_obs, obs["carry"]["value"], obs["start"])
            return mean.reshape(-1, mean.shape[-1]), log_std, v.reshape(-1)

        policy_value_fn = sequence_policy_value if temporal else ac.policy_value_apply

        def sgd_step(carry, batch: Minibatch):
            params, opt_state = carry
            if temporal:  # (M, T, ...) sequences: the loss sees (M T) samples
                batch = batch._replace(**{f: getattr(batch, f).reshape((-1,) + getattr(batch, f).shape[2:])
                                          for f in ("action", "log_prob", "advantage", "target")})  # fmt: skip
            adv = batch.advantage
            if ppo.normalize_advantage:
                mu = mean_all(adv)
                sigma = jnp.sqrt(mean_all((adv - mu) ** 2))
                batch = batch._replace(advantage=(adv - mu) / (sigma + 1e-8))
            (_, stats), grads = jax.value_and_grad(ppo_loss, has_aux=True)(params, batch, policy_value_fn, ppo)
            if sharded:
                grads = jax.lax.pmean(grads, AXIS)
                stats = jax.lax.pmean(stats, AXIS)
            updates, opt_state = optimizer.update(grads, opt_state, params)
            return (optax.apply_updates(params, updates), opt_state), stats

        def epoch(carry, key):
            perm = jax.random.permutation(key, rows)
            batches = jax.tree.map(lambda x: x[perm].reshape((ppo.num_minibatches, per_minibatch) + x.shape[1:]), data)
            return jax.lax.scan(sgd_step, carry, batches)

        (new_params, new_opt), stats = jax.lax.scan(
            epoch, (params, state.opt_state), jax.random.split(k_sgd, ppo.num_epochs)
        )
        # NaN guard: a non-finite update is dropped (the state stays the last good one) and reported.
        finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(new_params)]))
        finite &= jnp.all(jnp.isfinite(stats["policy_loss"])) & jnp.all(jnp.isfinite(stats["value_loss"]))
        keep = lambda new, old: jax.tree.map(lambda a, b: jnp.where(finite, a, b), new, old)  # noqa: E731
        new_params, new_opt = keep(new_params, params), keep(new_opt, state.opt_state)

        new_normalizer = running_statistics.update(
            normalizer, traj.obs["proprio"].reshape(n, -1), pmap_axis_name=AXIS if sharded else None
        )

        def total(x):
            x = jnp.sum(x)
            return jax.lax.psum(x, AXIS) if sharded else x

        episodes = total(traj.done)
        metrics = {f"episode/{k}": total(traj.metrics[k] * traj.done) / jnp.maximum(episodes, 1.0) for k in METRIC_NAMES}
        metrics |= {f"loss/{k}": jnp.mean(v) for k, v in stats.items()}
        metrics |= {
            "episodes": episodes, "reward_per_step": mean_all(traj.reward), "density": density,
            "nonfinite": 1.0 - finite.astype(jnp.float32), "log_std": jnp.mean(new_params["policy"]["log_std"])
            if "log_std" in new_params["policy"] else jnp.float32(0.0),
        }  # fmt: skip
        new_state = TrainState(
            params=new_params, opt_state=new_opt, normalizer=new_normalizer, env_state=env_state, rng=rng,
            env_steps=state.env_steps + ppo.samples_per_iteration, iteration=state.iteration + 1, agent=agent,
        )  # fmt: skip
        return new_state, metrics

    return iteration


def state_partition_specs(state: TrainState) -> TrainState:
    """Environments are split over the mesh axis (their axis 1, after the seed axis); the rest is
    replicated."""
    env_specs = jax.tree.map(lambda _: PartitionSpec(None, AXIS), state.env_state)
    rep = lambda tree: jax.tree.map(lambda _: PartitionSpec(), tree)  # noqa: E731
    return state._replace(
        params=rep(state.params), opt_state=rep(state.opt_state), normalizer=rep(state.normalizer),
        env_state=env_specs, rng=rep(state.rng), env_steps=rep(state.env_steps), iteration=rep(state.iteration),
        agent=jax.tree.map(lambda _: PartitionSpec(None, AXIS), state.agent),
    )  # fmt: skip


def make_train_chunk(env: QuadrupedEnv, ac: ActorCritic, cfg: RunConfig, devices: list | None = None):
    """Returns (init_fn, chunk_fn): `init_fn(seed_keys (S, 2)) -> state` and the jitted
    `chunk_fn(state) -> (state, metrics)` running `train.iterations_per_call` iterations of every
    seed. Leaves of `state` have a leading seed axis S; metrics are (iterations, S)."""
    devices = list(devices or jax.devices())  # every process's devices under jax.distributed
    num_shards = len(devices)
    if cfg.ppo.num_envs % num_shards or cfg.ppo.minibatch_size % num_shards:
        raise ValueError(
            f"ppo.num_envs={cfg.ppo.num_envs} and ppo.minibatch_size={cfg.ppo.minibatch_size} must be "
            f"divisible by the number of devices ({num_shards}{' over all processes' if jax.process_count() > 1 else ''})"
        )
    per_seed = jax.vmap(make_iteration(env, ac, cfg, num_shards))

    def chunk(state):
        return jax.lax.scan(lambda s, _: per_seed(s), state, None, length=cfg.train.iterations_per_call)

    init = jax.jit(jax.vmap(lambda k: init_train_state(env, ac, cfg, k)))
    if num_shards == 1:
        return init, jax.jit(chunk, donate_argnums=0)

    mesh = Mesh(np.asarray(devices), (AXIS,))
    abstract = jax.eval_shape(init, jax.random.split(jax.random.PRNGKey(0), cfg.train.num_seeds))
    specs = state_partition_specs(abstract)
    sharded_chunk = jax.shard_map(chunk, mesh=mesh, in_specs=(specs,), out_specs=(specs, PartitionSpec()), check_vma=False)
    shardings = jax.tree.map(lambda s: NamedSharding(mesh, s), specs)
    return jax.jit(init, out_shardings=shardings), jax.jit(sharded_chunk, donate_argnums=0, out_shardings=(shardings, None))
