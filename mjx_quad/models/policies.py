"""The five actor-critic backbones of the paper behind one factory, `make_policy`.

    proprio (B, D_p) -> MLP -> linear -> 1 token ┐
    depth (B, F, H, W) -> CNN -> 1x1 conv -> N tokens ┴> [prop; vis] -> L_m fusion layers
        -> [y_prop; mean(y_vis)] -> head MLP -> output

ssd_mamba2 fuses with Mamba2 layers (H = LN(Mamba2(H) + H)), transformer with post-norm
self-attention layers; *_vision drop the proprio token (output mean(y_vis)); proprio_only feeds the
proprio MLP features straight to the head. Policy and value are separate networks of the same
architecture, as Brax PPO and the reference code; with `shared_trunk` they are one trunk (encoders
and fusion layers) feeding a policy head and a value head, as the paper's Algorithm 1 writes it
(h_t = f_fuse(o_t) feeds both pi_theta(.|h_t) and V_phi(h_t)).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp

from mjx_quad.models.config import BACKBONES, ModelConfig
from mjx_quad.models.encoders import DepthPatchifier, Head, ProprioEncoder, cnn_token_grid
from mjx_quad.models.mamba2 import Mamba2, Mamba2Cache
from mjx_quad.models.transformer import LAYER_NORM_EPS, TransformerLayer

__all__ = ["BACKBONES", "ActorCritic", "make_policy", "uses_depth", "uses_proprio"]

Params = Any  # {"policy": policy params pytree, "value": value params pytree}
Obs = dict[str, jax.Array]  # {"proprio": (B, D_p), "depth": (B, F, H, W)}

MAMBA_BACKBONES = ("ssd_mamba2", "mamba2_vision")
TRANSFORMER_BACKBONES = ("transformer", "transformer_vision")


def uses_proprio(backbone: str) -> bool:
    return backbone in ("ssd_mamba2", "transformer", "proprio_only")


def uses_depth(backbone: str) -> bool:
    return backbone != "proprio_only"


class Mamba2FusionLayer(nn.Module):
    """H = LN(Mamba2(H) + H). tokens (B, L, d) -> (B, L, d); with a cache (temporal mode) the
    tokens continue the sequence the cache ended, and the new cache is returned too."""

    config: ModelConfig

    @nn.compact
    def __call__(self, tokens: jax.Array, cache: Mamba2Cache | None = None, reset: jax.Array | None = None):
        c = self.config
        dtype = jnp.dtype(c.compute_dtype)
        mixer = Mamba2(
            d_model=tokens.shape[-1],
            d_state=c.d_state,
            expand=c.expand,
            head_dim=c.head_dim,
            d_conv=c.d_conv,
            chunk_size=c.chunk_size,
            scan_impl=c.scan_impl,
            dtype=dtype,
            name="mixer",
        )
        norm = nn.LayerNorm(epsilon=LAYER_NORM_EPS, dtype=dtype, name="norm")
        if cache is None:
            return norm(mixer(tokens) + tokens)
        mixed, cache = mixer.continue_sequence(tokens, cache, reset)
        return norm(mixed + tokens), cache


class BackboneNetwork(nn.Module):
    """One network of the configured backbone. obs -> (B, output_size)."""

    config: ModelConfig
    output_size: int
    final_scale: float
    hidden_only: bool = False  # stop before the head's output layer: (B, head_hidden[-1])
    features_only: bool = False  # stop before the head: the fused features (B, F); no head parameters

    @nn.compact
    def __call__(self, obs: Obs, carry: tuple | None = None, start: jax.Array | None = None):
        """obs leaves (B, ...) -> (B, output_size). Temporal mode (carry given): obs leaves
        (B, T, ...) are T consecutive control steps, start (B, T) marks episode starts, and the SSM
        and conv states flow from each step's last token into the next step's first; returns
        ((B, T, output_size), carry after the last step)."""
        c = self.config
        if carry is not None:
            return self._temporal(obs, carry, start)
        dtype = jnp.dtype(c.compute_dtype)
        if c.backbone == "proprio_only":
            features = ProprioEncoder(c.proprio_hidden, None, dtype, name="proprio")(obs["proprio"])
        else:
            tokens = DepthPatchifier(c.cnn_layers, c.token_width, dtype, name="depth")(obs["depth"])  # (B, N, d)
            if uses_proprio(c.backbone):
                proprio_token = ProprioEncoder(c.proprio_hidden, c.token_width, dtype, name="proprio")(
                    obs["proprio"]
                )
                tokens = jnp.concatenate([proprio_token[:, None], tokens], axis=1)  # (B, 1 + N, d)
            for index in range(c.num_layers):
                if c.backbone in MAMBA_BACKBONES:
                    tokens = Mamba2FusionLayer(c, name=f"fusion_{index}")(tokens)
                else:
                    tokens = TransformerLayer(c.num_heads, c.mlp_dim, dtype, name=f"fusion_{index}")(tokens)
            if uses_proprio(c.backbone):
                features = jnp.concatenate([tokens[:, 0], tokens[:, 1:].mean(axis=1)], axis=-1)  # (B, 2d)
            else:
                features = tokens.mean(axis=1)  # (B, d)
        if self.features_only:
            return features
        head = Head(c.head_hidden, self.output_size, self.final_scale, dtype, self.hidden_only, name="head")
        return head(features)

    def _temporal(self, obs: Obs, carry: tuple, start: jax.Array):
        c = self.config
        b, t = obs["proprio"].shape[:2]
        dtype = jnp.dtype(c.compute_dtype)
        flat = {k: v.reshape((b * t,) + v.shape[2:]) for k, v in obs.items()}
        tokens = DepthPatchifier(c.cnn_layers, c.token_width, dtype, name="depth")(flat["depth"])
        proprio_token = ProprioEncoder(c.proprio_hidden, c.token_width, dtype, name="proprio")(flat["proprio"])
        tokens = jnp.concatenate([proprio_token[:, None], tokens], axis=1)  # (B T, 1 + N, d)
        n = tokens.shape[1]
        tokens = tokens.reshape(b, t * n, -1)  # one sequence per environment across its T steps
        reset = jnp.zeros((b, t, n), bool).at[:, :, 0].set(start).reshape(b, t * n)
        new_carry = []
        for index in range(c.num_layers):
            tokens, layer_cache = Mamba2FusionLayer(c, name=f"fusion_{index}")(tokens, carry[index], reset)
            new_carry.append(layer_cache)
        tokens = tokens.reshape(b * t, n, -1)
        features = jnp.concatenate([tokens[:, 0], tokens[:, 1:].mean(axis=1)], axis=-1)
        out = Head(c.head_hidden, self.output_size, self.final_scale, dtype, name="head")(features)
        return out.reshape(b, t, -1), tuple(new_carry)


class GaussianPolicy(nn.Module):
    """obs -> (mean (B, action_size), log_std (action_size,)), log_std state-independent."""

    config: ModelConfig
    action_size: int

    @nn.compact
    def __call__(self, obs: Obs, carry: tuple | None = None, start: jax.Array | None = None):
        out = BackboneNetwork(self.config, self.action_size, self.config.policy_init_scale, name="network")(
            obs, carry, start
        )
        log_std = self.param(
            "log_std", nn.initializers.constant(self.config.init_log_std), (self.action_size,), jnp.float32
        )
        if carry is None:
            return out, log_std
        mean, carry = out
        return mean, log_std, carry


class ValueNetwork(nn.Module):
    """obs -> value (B,)."""

    config: ModelConfig

    @nn.compact
    def __call__(self, obs: Obs, carry: tuple | None = None, start: jax.Array | None = None):
        out = BackboneNetwork(self.config, 1, 1.0, name="network")(obs, carry, start)
        if carry is None:
            return out[:, 0]
        value, carry = out
        return value[..., 0], carry


class ActorCritic(NamedTuple):
    """Pure functions of (params, obs); params = init(rng) = {"policy": ..., "value": ...}.
    With config.shared_trunk, "value" holds only the value head: {"network": {"head": ...}}."""

    init: Callable[[jax.Array], Params]
    policy_apply: Callable[[Params, Obs], tuple[jax.Array, jax.Array]]  # -> mean (B, A), log_std (A,)
    value_apply: Callable[[Params, Obs], jax.Array]  # -> value (B,)
    # Both at once -> (mean (B, A), log_std (A,), value (B,)); one trunk evaluation feeding both
    # heads when config.shared_trunk, one vmapped trunk for both networks when
    # config.fused_actor_critic, else the two networks one after the other.
    policy_value_apply: Callable[[Params, Obs], tuple[jax.Array, jax.Array, jax.Array]]
    # Policy network's Mamba2 activations: {"layer_i": {"dt": (B, L, H), "B": (B, L, N),
    # "C": (B, L, N), "gate": (B, L, d_inner)}}; {} for backbones without Mamba2 layers.
    intermediates: Callable[[Params, Obs], dict]
    # Temporal mode (config.temporal, ssd_mamba2 only; None otherwise). Carry: per network, one
    # Mamba2Cache per fusion layer, batch-leading. Sequences: obs leaves (B, T, ...), start (B, T).
    initial_carry: Callable[[int], Any] | None = None  # batch -> {"policy": carry, "value": carry}
    policy_sequence: Callable | None = None  # (params, obs, carry, start) -> (mean (B, T, A), log_std, carry)
    value_sequence: Callable | None = None  # (params, obs, carry, start) -> (value (B, T), carry)


def make_policy(
    config: ModelConfig, proprio_size: int, depth_shape: tuple[int, int, int], action_size: int
) -> ActorCritic:
    """Actor and critic of `config.backbone` for proprio (B, proprio_size), depth (B, *depth_shape)
    = (B, F, H, W) observations and `action_size` actions."""
    config.validate()
    for name, value in (("proprio_size", proprio_size), ("action_size", action_size)):
        if not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be a positive int; got {value!r}")
    depth_shape = tuple(depth_shape)
    if len(depth_shape) != 3 or not all(isinstance(v, int) and v > 0 for v in depth_shape):
        raise ValueError(f"depth_shape must be (frames, H, W) of positive ints; got {depth_shape!r}")
    if uses_depth(config.backbone):
        cnn_token_grid(depth_shape[1:], config.cnn_layers)
    policy = GaussianPolicy(config, action_size)
    value = ValueNetwork(config)
    trunk = BackboneNetwork(config, 1, 1.0, hidden_only=True)  # either network up to its output layer
    # Shared trunk: the policy's own network, minus its head, gives the features both heads read;
    # the policy head is the one GaussianPolicy's network builds, applied on its own.
    shared_trunk = BackboneNetwork(config, 1, 1.0, features_only=True)
    dtype = jnp.dtype(config.compute_dtype)
    policy_head = Head(config.head_hidden, action_size, config.policy_init_scale, dtype)
    value_head = Head(config.head_hidden, 1, 1.0, dtype)

    def at_precision(fn: Callable) -> Callable:
        # The precision is recorded in each matmul/conv when traced, so backward passes inherit it.
        if config.matmul_precision == "default":
            return fn

        @functools.wraps(fn)
        def wrapped(*args):
            with jax.default_matmul_precision(config.matmul_precision):
                return fn(*args)

        return wrapped

    def check(obs: Obs) -> Obs:
        # Shapes are static under jit, so these checks cost nothing at run time.
        needed = [
            k for k, used in (("proprio", uses_proprio), ("depth", uses_depth)) if used(config.backbone)
        ]
        missing = [k for k in needed if k not in obs]
        if missing:
            raise ValueError(
                f"obs lacks {missing} needed by backbone {config.backbone!r}; got keys {sorted(obs)}"
            )
        checked = {}
        if uses_proprio(config.backbone):
            proprio = obs["proprio"]
            if proprio.ndim != 2 or proprio.shape[1] != proprio_size:
                raise ValueError(f"obs['proprio'] must be (batch, {proprio_size}); got {proprio.shape}")
            checked["proprio"] = proprio.astype(jnp.float32)
        if uses_depth(config.backbone):
            depth = obs["depth"]
            if depth.ndim != 4 or depth.shape[1:] != depth_shape:
                raise ValueError(
                    f"obs['depth'] must be (batch, {', '.join(map(str, depth_shape))}); got {depth.shape}"
                )
            checked["depth"] = depth.astype(jnp.float32)
        return checked

    def init(rng: jax.Array) -> Params:
        dummy = check({"proprio": jnp.zeros((1, proprio_size)), "depth": jnp.zeros((1, *depth_shape))})
        policy_rng, value_rng = jax.random.split(rng)
        policy_params = policy.init(policy_rng, dummy)["params"]
        if not config.shared_trunk:
            return {"policy": policy_params, "value": value.init(value_rng, dummy)["params"]}
        # The value network is its head alone; the trunk it reads lives in the policy's parameters,
        # so a policy export stays whole and the policy optimiser (and its clip) owns the trunk.
        head_input = shared_features(policy_params, dummy)
        return {"policy": policy_params, "value": {"network": {"head": value_head.init(value_rng, head_input)["params"]}}}

    def shared_features(policy_params, checked: Obs) -> jax.Array:  # obs -> fused features (B, F)
        trunk_params = {k: v for k, v in policy_params["network"].items() if k != "head"}
        return shared_trunk.apply({"params": trunk_params}, checked)

    def shared_value(params: Params, fused: jax.Array) -> jax.Array:  # features (B, F) -> value (B,)
        return value_head.apply({"params": params["value"]["network"]["head"]}, fused)[:, 0]

    def policy_apply(params: Params, obs: Obs) -> tuple[jax.Array, jax.Array]:
        return policy.apply({"params": params["policy"]}, check(obs))

    def value_apply(params: Params, obs: Obs) -> jax.Array:
        if config.shared_trunk:
            return shared_value(params, shared_features(params["policy"], check(obs)))
        return value.apply({"params": params["value"]}, check(obs))

    def policy_value_apply(params: Params, obs: Obs) -> tuple[jax.Array, jax.Array, jax.Array]:
        checked = check(obs)
        if config.shared_trunk:
            fused = shared_features(params["policy"], checked)  # (B, F), once for both heads
            mean = policy_head.apply({"params": params["policy"]["network"]["head"]}, fused)
            return mean, params["policy"]["log_std"], shared_value(params, fused)
        if not config.fused_actor_critic or config.temporal:
            mean, log_std = policy.apply({"params": params["policy"]}, checked)
            return mean, log_std, value.apply({"params": params["value"]}, checked)
        nets = (params["policy"]["network"], params["value"]["network"])
        # The output layers differ in width (A vs 1), so they stay outside the stacked trunk.
        trunks = [dict(net, head={k: v for k, v in net["head"].items() if k != "out"}) for net in nets]
        stacked = jax.tree.map(lambda a, b: jnp.stack([a, b]), *trunks)
        hidden = jax.vmap(lambda p: trunk.apply({"params": p}, checked))(stacked)  # (2, B, head_hidden[-1])

        def output_layer(x: jax.Array, net) -> jax.Array:  # Head's own output Dense, float32
            out = net["head"]["out"]
            return nn.Dense(out["bias"].shape[0]).apply({"params": out}, x.astype(jnp.float32))

        return output_layer(hidden[0], nets[0]), params["policy"]["log_std"], output_layer(hidden[1], nets[1])[:, 0]

    def intermediates(params: Params, obs: Obs) -> dict:
        _, state = policy.apply({"params": params["policy"]}, check(obs), mutable=["intermediates"])
        sown = state.get("intermediates", {}).get("network", {})
        return {
            f"layer_{index}": {
                name: values[0].astype(jnp.float32) for name, values in sown[f"fusion_{index}"]["mixer"].items()
            }
            for index in range(config.num_layers)
            if f"fusion_{index}" in sown
        }

    policy_apply, value_apply, policy_value_apply, intermediates = map(
        at_precision, (policy_apply, value_apply, policy_value_apply, intermediates)
    )
    if not config.temporal:
        return ActorCritic(init, policy_apply, value_apply, policy_value_apply, intermediates)

    d_inner = config.expand * config.token_width

    def initial_carry(batch: int):
        zero = Mamba2Cache(
            conv_state=jnp.zeros((batch, config.d_conv - 1, d_inner + 2 * config.d_state), jnp.float32),
            ssm_state=jnp.zeros((batch, d_inner // config.head_dim, config.head_dim, config.d_state), jnp.float32),
        )
        layers = tuple(zero for _ in range(config.num_layers))
        return {"policy": layers, "value": layers}

    def sequence_obs(obs: Obs) -> Obs:
        b, t = obs["proprio"].shape[:2]
        flat = check({k: obs[k].reshape((b * t,) + obs[k].shape[2:]) for k in ("proprio", "depth")})
        return {k: v.reshape((b, t) + v.shape[1:]) for k, v in flat.items()}

    def policy_sequence(params: Params, obs: Obs, carry, start: jax.Array):
        return policy.apply({"params": params["policy"]}, sequence_obs(obs), carry, start)

    def value_sequence(params: Params, obs: Obs, carry, start: jax.Array):
        return value.apply({"params": params["value"]}, sequence_obs(obs), carry, start)

    policy_sequence, value_sequence = at_precision(policy_sequence), at_precision(value_sequence)
    return ActorCritic(
        init, policy_apply, value_apply, policy_value_apply, intermediates, initial_carry, policy_sequence, value_sequence
    )
