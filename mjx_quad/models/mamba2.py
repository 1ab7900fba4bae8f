"""Mamba2 layer (Flax linen), following mamba_ssm's `Mamba2` block with ngroups = 1.

    in_proj -> (z, xBC, dt) ; xBC -> causal depthwise conv (width d_conv) -> SiLU -> (x, B, C)
    dt = softplus(dt_raw + dt_bias), A = -exp(A_log) ; y = SSD(x, dt, A, B, C) + D x
    out_proj(RMSNorm(y * silu(z)))

Convention: inputs are batched, u (batch, L, d_model). Streaming uses `step` with a `Mamba2Cache`.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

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


@functools.partial(jax.jit, static_argnames=("scan_impl", "chunk_size"))
def batched_ssd(
    x: jax.Array, dt: jax.Array, A: jax.Array, B: jax.Array, C: jax.Array, scan_impl: str, chunk_size: int
) -> jax.Array:
    """SSD over a batch: x (batch, L, H, P), dt (batch, L, H), A (H,), B, C (batch, L, N) -> y like x.

    Jitted on its own so that eager use (e.g. Flax init outside jit) compiles it once instead of
    dispatching dozens of small ops; under an outer jit it is simply inlined.
    """
    if scan_impl == "chunked":
        ssd = functools.partial(ssd_chunked, chunk_size=chunk_size)
    else:
        ssd = ssd_scan
    return jax.vmap(ssd, in_axes=(0, 0, None, 0, 0))(x, dt, A, B, C)[0]


def _conv_init(fan_in: int):
    # PyTorch's Conv1d default (kaiming_uniform a=sqrt(5)) for weights and bias: U(+-1/sqrt(fan_in)).
    bound = 1.0 / math.sqrt(fan_in)
    return lambda key, shape, dtype=jnp.float32: jax.random.uniform(key, shape, dtype, -bound, bound)


class Mamba2(nn.Module):
    """One Mamba2 mixer. __call__: u (batch, L, d_model) -> (batch, L, d_model).

    Sows into 'intermediates' (get them with `apply(..., mutable=['intermediates'])`; each entry is
    a 1-tuple): dt (batch, L, H) selectivity step sizes, B (batch, L, N) input selectivity,
    C (batch, L, N) output selectivity, gate (batch, L, d_inner) = silu(z).
    """

    d_model: int
    d_state: int = 16
    expand: int = 2
    head_dim: int = 16
    d_conv: int = 4
    chunk_size: int = 64
    scan_impl: str = "chunked"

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
        H = self.num_heads
        self.in_proj = nn.Dense(2 * self.d_inner + 2 * self.d_state + H, use_bias=False, name="in_proj")
        self.conv_weight = self.param("conv_weight", _conv_init(self.d_conv), (self.d_conv, self.conv_dim))
        self.conv_bias = self.param("conv_bias", _conv_init(self.d_conv), (self.conv_dim,))
        self.dt_bias = self.param("dt_bias", dt_bias_init(), (H,))
        self.A_log = self.param("A_log", a_log_init(), (H,))
        self.D = self.param("D", nn.initializers.ones, (H,))
        self.norm_scale = self.param("norm_scale", nn.initializers.ones, (self.d_inner,))
        self.out_proj = nn.Dense(self.d_model, use_bias=False, name="out_proj")

    def _split_projection(self, zxbcdt: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        """(..., 2 d_inner + 2 N + H) -> z (..., d_inner), xBC (..., conv_dim), dt_raw (..., H)."""
        return jnp.split(zxbcdt, [self.d_inner, self.d_inner + self.conv_dim], axis=-1)

    def _split_xbc(self, xbc: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        """(..., conv_dim) -> x (..., H, P), B (..., N), C (..., N)."""
        x, B, C = jnp.split(xbc, [self.d_inner, self.d_inner + self.d_state], axis=-1)
        return x.reshape(*x.shape[:-1], self.num_heads, self.head_dim), B, C

    def _gated_output(self, y: jax.Array, x: jax.Array, z: jax.Array) -> tuple[jax.Array, jax.Array]:
        """SSD output y (..., H, P) plus D skip, gated RMSNorm, out_proj -> ((..., d_model), gate)."""
        y = y + self.D[:, None] * x
        gate = nn.silu(z)
        y = y.reshape(*y.shape[:-2], self.d_inner) * gate
        y = y * jax.lax.rsqrt(jnp.mean(jnp.square(y), axis=-1, keepdims=True) + 1e-5) * self.norm_scale
        return self.out_proj(y), gate

    def __call__(self, u: jax.Array) -> jax.Array:
        """u (batch, L, d_model) -> (batch, L, d_model)."""
        if u.ndim != 3 or u.shape[-1] != self.d_model:
            raise ValueError(f"Mamba2 input must be (batch, L, d_model={self.d_model}); got {u.shape}")
        z, xbc, dt_raw = self._split_projection(self.in_proj(u))
        # Causal depthwise conv: token t sees inputs t - d_conv + 1 .. t, zeros before the start.
        L = u.shape[1]
        padded = jnp.pad(xbc, ((0, 0), (self.d_conv - 1, 0), (0, 0)))
        xbc = sum(padded[:, k : k + L] * self.conv_weight[k] for k in range(self.d_conv)) + self.conv_bias
        x, B, C = self._split_xbc(nn.silu(xbc))
        dt = jax.nn.softplus(dt_raw + self.dt_bias)  # (batch, L, H)
        A = -jnp.exp(self.A_log)
        y = batched_ssd(x, dt, A, B, C, scan_impl=self.scan_impl, chunk_size=self.chunk_size)
        out, gate = self._gated_output(y, x, z)
        self.sow("intermediates", "dt", dt)
        self.sow("intermediates", "B", B)
        self.sow("intermediates", "C", C)
        self.sow("intermediates", "gate", gate)
        return out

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
        z, xbc, dt_raw = self._split_projection(self.in_proj(u))
        window = jnp.concatenate([cache.conv_state, xbc[:, None]], axis=1)  # (batch, d_conv, conv_dim)
        xbc = jnp.einsum("bkc,kc->bc", window, self.conv_weight) + self.conv_bias
        x, B, C = self._split_xbc(nn.silu(xbc))
        dt = jax.nn.softplus(dt_raw + self.dt_bias)
        A = -jnp.exp(self.A_log)
        y, ssm_state = jax.vmap(ssd_step, in_axes=(0, 0, 0, None, 0, 0))(cache.ssm_state, x, dt, A, B, C)
        out, _ = self._gated_output(y, x, z)
        return out, Mamba2Cache(conv_state=window[:, 1:], ssm_state=ssm_state)
