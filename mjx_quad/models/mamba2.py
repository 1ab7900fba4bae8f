"""Mamba2 layer (Flax linen), following mamba_ssm's `Mamba2` block with ngroups = 1.

    in_proj -> (z, xBC, dt) ; xBC -> causal depthwise conv (width d_conv) -> SiLU -> (x, B, C)
    dt = softplus(dt_raw + dt_bias), A = -exp(A_log) ; y = SSD(x, dt, A, B, C) + D x
    out_proj(RMSNorm(y * silu(z)))

Convention: inputs are batched, u (batch, L, d_model). Streaming uses `step` with a `Mamba2Cache`.
"""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp

from mjx_quad.models.config import SCAN_IMPLS
from mjx_quad.models.ssd import ssd_chunked, ssd_scan, ssd_step


class Mamba2Cache(NamedTuple):
    """Streaming state: conv_state (batch, d_conv - 1, conv_dim) holds the last xBC inputs,
    ssm_state (batch, H, P, N) the SSD state."""

    conv_state: jax.Array
    ssm_state: jax.Array


def dt_bias_init(dt_min: float = 1e-3, dt_max: float = 1e-1, dt_floor: float = 1e-4):
    """Initialiser of dt_bias (H,) such that softplus(dt_bias) is log-uniform in [dt_min, dt_max]."""

    def init(key: jax.Array, shape: tuple[int, ...], dtype=jnp.float32) -> jax.Array:
        log_dt = jax.random.uniform(key, shape, dtype, math.log(dt_min), math.log(dt_max))
        dt = jnp.maximum(jnp.exp(log_dt), dt_floor)
        return dt + jnp.log(-jnp.expm1(-dt))  # inverse of softplus

    return init


def a_log_init(a_min: float = 1.0, a_max: float = 16.0):
    """Initialiser of A_log (H,) with A = exp(A_log) uniform in [a_min, a_max]."""

    def init(key: jax.Array, shape: tuple[int, ...], dtype=jnp.float32) -> jax.Array:
        return jnp.log(jax.random.uniform(key, shape, dtype, a_min, a_max))

    return init


class Mamba2Params(NamedTuple):
    """in_proj (d_model, 2 d_inner + 2 N + H), conv_weight (d_conv, conv_dim), conv_bias (conv_dim,),
    dt_bias, A_log, D (H,), norm_scale (d_inner,), out_proj (d_inner, d_model); conv_dim = d_inner + 2 N."""

    in_proj: jax.Array
    conv_weight: jax.Array
    conv_bias: jax.Array
    dt_bias: jax.Array
    A_log: jax.Array
    D: jax.Array
    norm_scale: jax.Array
    out_proj: jax.Array


def _project(p: Mamba2Params, u: jax.Array, d_state: int, dtype) -> tuple[jax.Array, jax.Array, jax.Array]:
    """u (..., d_model) -> z (..., d_inner), xBC (..., conv_dim), dt_raw (..., H), in dtype."""
    d_inner = p.norm_scale.shape[0]
    return jnp.split(u.astype(dtype) @ p.in_proj.astype(dtype), [d_inner, 2 * d_inner + 2 * d_state], axis=-1)


def _selective_inputs(p: Mamba2Params, xbc: jax.Array, dt_raw: jax.Array, head_dim: int, d_state: int):
    """Conv output xBC (..., conv_dim), dt_raw (..., H) -> x (..., H, P), dt (..., H), B, C (..., N)."""
    d_inner = p.norm_scale.shape[0]
    x, B, C = jnp.split(jax.nn.silu(xbc), [d_inner, d_inner + d_state], axis=-1)
    dt = jax.nn.softplus(dt_raw.astype(jnp.float32) + p.dt_bias)  # step sizes stay float32
    return x.reshape(*x.shape[:-1], d_inner // head_dim, head_dim), dt, B, C


def _gated_output(p: Mamba2Params, y: jax.Array, x: jax.Array, z: jax.Array) -> tuple[jax.Array, jax.Array]:
    """SSD output y (..., H, P) + D x -> RMSNorm(y * silu(z)) -> out_proj: ((..., d_model), gate).
    The sum and the norm are float32; out_proj runs in z's dtype."""
    y = y + p.D[:, None] * x
    gate = jax.nn.silu(z)
    y = y.reshape(*y.shape[:-2], -1) * gate
    y = y * jax.lax.rsqrt(jnp.mean(jnp.square(y), axis=-1, keepdims=True) + 1e-5) * p.norm_scale
    return y.astype(z.dtype) @ p.out_proj.astype(z.dtype), gate


# Jitted on their own so that eager use (Flax init outside jit, notebooks) compiles one program
# instead of dispatching dozens of small ops; under an outer jit they are inlined.
@functools.partial(jax.jit, static_argnames=("head_dim", "d_state", "scan_impl", "chunk_size", "dtype"))
def mamba2_forward(
    p: Mamba2Params, u: jax.Array, head_dim: int, d_state: int, scan_impl: str, chunk_size: int,
    cache: Mamba2Cache | None = None, reset: jax.Array | None = None, dtype=jnp.float32,
) -> tuple[jax.Array, dict[str, jax.Array], Mamba2Cache]:  # fmt: skip
    """u (batch, L, d_model) -> (out (batch, L, d_model), {dt (batch, L, H), B, C (batch, L, N),
    gate (batch, L, d_inner)}, final cache).

    cache: state left by the previous tokens (None = zeros, a fresh sequence). reset (batch, L)
    bool: a new sequence starts at that token; neither the conv nor the SSD state carries across it.
    dtype: of the projections, the conv and the output; dt, the SSD recurrence and the norm are
    float32 either way.
    """
    z, xbc, dt_raw = _project(p, u, d_state, dtype)
    conv_weight, conv_bias = p.conv_weight.astype(dtype), p.conv_bias.astype(dtype)
    d_conv, L = p.conv_weight.shape[0], u.shape[1]
    batch, conv_dim = xbc.shape[0], xbc.shape[-1]
    history = cache.conv_state if cache is not None else jnp.zeros((batch, d_conv - 1, conv_dim), xbc.dtype)
    padded = jnp.concatenate([history, xbc], axis=1)  # (batch, d_conv - 1 + L, conv_dim)
    if reset is None:
        # Causal depthwise conv: token t sees inputs t - d_conv + 1 .. t (the cache before the start).
        conv = sum(padded[:, k : k + L] * conv_weight[k] for k in range(d_conv))
    else:
        # Segment ids: a token only sees inputs of its own sequence (history belongs to segment 0).
        segment = jnp.concatenate([jnp.zeros((batch, d_conv - 1), jnp.int32), jnp.cumsum(reset, axis=1, dtype=jnp.int32)], 1)
        conv = sum(
            padded[:, k : k + L] * conv_weight[k] * (segment[:, k : k + L] == segment[:, d_conv - 1 :])[..., None]
            for k in range(d_conv)
        )
    x, dt, B, C = _selective_inputs(p, (conv + conv_bias).astype(dtype), dt_raw, head_dim, d_state)
    ssd = functools.partial(ssd_chunked, chunk_size=chunk_size) if scan_impl == "chunked" else ssd_scan
    A = -jnp.exp(p.A_log)

    def one_sequence(x, dt, B, C, initial_state, reset):
        return ssd(x, dt, A, B, C, initial_state=initial_state, reset=reset)

    initial = cache.ssm_state if cache is not None else None
    y, final_state = jax.vmap(one_sequence)(x, dt, B, C, initial, reset)
    out, gate = _gated_output(p, y, x, z)
    # The conv window after the last token; a reset inside its span means older inputs are dead.
    tail = padded[:, -(d_conv - 1) :] if d_conv > 1 else padded[:, :0]
    if reset is not None and d_conv > 1:
        seg_tail = segment[:, -(d_conv - 1) :]
        tail = tail * (seg_tail == segment[:, -1:])[..., None]
    return out, {"dt": dt, "B": B, "C": C, "gate": gate}, Mamba2Cache(conv_state=tail, ssm_state=final_state)


@functools.partial(jax.jit, static_argnames=("head_dim", "d_state", "dtype"))
def mamba2_step(
    p: Mamba2Params, u: jax.Array, cache: Mamba2Cache, head_dim: int, d_state: int, dtype=jnp.float32
) -> tuple[jax.Array, Mamba2Cache]:
    """One token u (batch, d_model) -> (out (batch, d_model), new cache)."""
    z, xbc, dt_raw = _project(p, u, d_state, dtype)
    window = jnp.concatenate([cache.conv_state, xbc[:, None].astype(cache.conv_state.dtype)], axis=1)  # (batch, d_conv, conv_dim)
    xbc = (jnp.einsum("bkc,kc->bc", window.astype(dtype), p.conv_weight.astype(dtype)) + p.conv_bias.astype(dtype))
    x, dt, B, C = _selective_inputs(p, xbc, dt_raw, head_dim, d_state)
    step = jax.vmap(ssd_step, in_axes=(0, 0, 0, None, 0, 0))
    y, ssm_state = step(cache.ssm_state, x, dt, -jnp.exp(p.A_log), B, C)
    out, _ = _gated_output(p, y, x, z)
    return out, Mamba2Cache(conv_state=window[:, 1:], ssm_state=ssm_state)


def _conv_init(fan_in: int):
    # PyTorch's Conv1d default (kaiming_uniform a=sqrt(5)) for weights and bias: U(+-1/sqrt(fan_in)).
    bound = 1.0 / math.sqrt(fan_in)
    return lambda key, shape, dtype=jnp.float32: jax.random.uniform(key, shape, dtype, -bound, bound)


class Mamba2(nn.Module):
    """One Mamba2 mixer holding its parameters; the maths is `mamba2_forward` / `mamba2_step`.

    __call__: u (batch, L, d_model) -> (batch, L, d_model). Sows into 'intermediates' (get them
    with `apply(..., mutable=['intermediates'])`; each entry is a 1-tuple): dt (batch, L, H)
    selectivity step sizes, B (batch, L, N) input selectivity, C (batch, L, N) output selectivity,
    gate (batch, L, d_inner) = silu(z).
    """

    d_model: int
    d_state: int = 16
    expand: int = 2
    head_dim: int = 32
    d_conv: int = 4
    chunk_size: int = 64
    scan_impl: str = "chunked"
    dtype: Any = jnp.float32  # computation dtype of projections and conv (see mamba2_forward)

    @property
    def d_inner(self) -> int:
        return self.expand * self.d_model

    @property
    def num_heads(self) -> int:
        return self.d_inner // self.head_dim

    @property
    def conv_dim(self) -> int:
        return self.d_inner + 2 * self.d_state

    def setup(self):
        if self.scan_impl not in SCAN_IMPLS:
            raise ValueError(f"unknown scan_impl {self.scan_impl!r}; valid: {', '.join(SCAN_IMPLS)}")
        if self.d_inner % self.head_dim:
            raise ValueError(
                f"head_dim {self.head_dim} must divide d_inner = expand * d_model = {self.d_inner}"
            )
        if self.d_conv < 1:
            raise ValueError(f"d_conv must be >= 1; got {self.d_conv}")
        H, lecun = self.num_heads, nn.initializers.lecun_normal()  # lecun: nn.Dense's default
        self.weights = Mamba2Params(
            in_proj=self.param("in_proj", lecun, (self.d_model, self.d_inner + self.conv_dim + H)),
            conv_weight=self.param("conv_weight", _conv_init(self.d_conv), (self.d_conv, self.conv_dim)),
            conv_bias=self.param("conv_bias", _conv_init(self.d_conv), (self.conv_dim,)),
            dt_bias=self.param("dt_bias", dt_bias_init(), (H,)),
            A_log=self.param("A_log", a_log_init(), (H,)),
            D=self.param("D", nn.initializers.ones, (H,)),
            norm_scale=self.param("norm_scale", nn.initializers.ones, (self.d_inner,)),
            out_proj=self.param("out_proj", lecun, (self.d_inner, self.d_model)),
        )

    def __call__(self, u: jax.Array) -> jax.Array:
        """u (batch, L, d_model) -> (batch, L, d_model)."""
        if u.ndim != 3 or u.shape[-1] != self.d_model:
            raise ValueError(f"Mamba2 input must be (batch, L, d_model={self.d_model}); got {u.shape}")
        out, intermediates, _ = mamba2_forward(
            self.weights, u, self.head_dim, self.d_state, self.scan_impl, self.chunk_size, dtype=self.dtype
        )
        for name, value in intermediates.items():
            self.sow("intermediates", name, value)
        return out

    def continue_sequence(
        self, u: jax.Array, cache: Mamba2Cache, reset: jax.Array | None = None
    ) -> tuple[jax.Array, Mamba2Cache]:
        """Tokens u (batch, L, d_model) continuing from `cache`, with optional per-token resets
        (batch, L) -> (output (batch, L, d_model), cache after the last token)."""
        out, intermediates, cache = mamba2_forward(
            self.weights, u, self.head_dim, self.d_state, self.scan_impl, self.chunk_size, cache, reset, self.dtype
        )
        for name, value in intermediates.items():
            self.sow("intermediates", name, value)
        return out, cache

    def initial_cache(self, batch_size: int) -> Mamba2Cache:
        """Zero cache, equivalent to the zero padding before the first token of __call__."""
        return Mamba2Cache(
            conv_state=jnp.zeros((batch_size, self.d_conv - 1, self.conv_dim), jnp.float32),
            ssm_state=jnp.zeros((batch_size, self.num_heads, self.head_dim, self.d_state), jnp.float32),
        )

    def step(self, u: jax.Array, cache: Mamba2Cache) -> tuple[jax.Array, Mamba2Cache]:
        """One token: u (batch, d_model), cache -> (output (batch, d_model), new cache)."""
        if u.ndim != 2 or u.shape[-1] != self.d_model:
            raise ValueError(f"Mamba2.step input must be (batch, d_model={self.d_model}); got {u.shape}")
        return mamba2_step(self.weights, u, cache, self.head_dim, self.d_state, self.dtype)
