"""Encoders and heads shared by every backbone, so backbone comparisons differ only in the fusion."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp


def cnn_token_grid(image_hw: tuple[int, int], cnn_layers: Sequence[tuple[int, int, int]]) -> tuple[int, int]:
    """Spatial grid (h, w) left by VALID convs of (features, kernel, stride) on an image (H, W).

    Raises ValueError when a layer's kernel no longer fits, i.e. the CNN would yield no tokens.
    """
    h, w = image_hw
    for index, (_, kernel, stride) in enumerate(cnn_layers):
        if h < kernel or w < kernel:
            raise ValueError(
                f"cnn_layers[{index}] kernel {kernel} does not fit its {h}x{w} input (depth {image_hw[0]}x"
                f"{image_hw[1]}, cnn_layers {tuple(cnn_layers)}): no visual tokens; use a smaller CNN"
            )
        h, w = (h - kernel) // stride + 1, (w - kernel) // stride + 1
    return h, w


class MLP(nn.Module):
    """Dense + ReLU per hidden size. x (..., in) -> (..., hidden[-1])."""

    hidden: tuple[int, ...]
    dtype: Any = jnp.float32  # computation dtype; parameters stay float32

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for size in self.hidden:
            x = nn.relu(nn.Dense(size, dtype=self.dtype)(x))
        return x


class ProprioEncoder(nn.Module):
    """Proprioception MLP, then a linear map to one token (none when token_width is None).

    proprio (B, D_p) -> token (B, token_width), or the MLP features (B, hidden[-1]).
    """

    hidden: tuple[int, ...]
    token_width: int | None
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, proprio: jax.Array) -> jax.Array:
        features = MLP(self.hidden, self.dtype, name="mlp")(proprio)
        if self.token_width is None:
            return features
        return nn.Dense(self.token_width, dtype=self.dtype, name="to_token")(features)


def space_to_depth(x: jax.Array, block: int) -> jax.Array:
    """(B, H, W, C) with H, W multiples of block -> (B, H / block, W / block, block * block * C),
    channels ordered (row in block, column in block, C)."""
    b, h, w, c = x.shape
    x = x.reshape(b, h // block, block, w // block, block, c).transpose(0, 1, 3, 2, 4, 5)
    return x.reshape(b, h // block, w // block, block * block * c)


def conv_valid(x: jax.Array, kernel: jax.Array, bias: jax.Array, stride: int) -> jax.Array:
    """VALID conv, NHWC: x (B, H, W, C), kernel (k, k, C, F), bias (F,) -> (B, h, w, F).

    A strided conv whose kernel is a multiple of the stride is the same sum as a stride-1 conv of
    kernel k / stride over the space-to-depth image: the reference CNN's first layer (8x8 stride 4
    over 4 channels) becomes 2x2 over 64 channels, which GPU conv kernels run far better than few
    input channels at a large stride, forward and in the weight gradient.
    """
    k, channels, features = kernel.shape[0], kernel.shape[2], kernel.shape[3]
    if stride > 1 and k % stride == 0:
        out_h, out_w = (x.shape[1] - k) // stride + 1, (x.shape[2] - k) // stride + 1
        x = space_to_depth(x[:, : (out_h - 1) * stride + k, : (out_w - 1) * stride + k], stride)
        kernel = kernel.reshape(k // stride, stride, k // stride, stride, channels, features)
        kernel = kernel.transpose(0, 2, 1, 3, 4, 5).reshape(k // stride, k // stride, stride * stride * channels, features)
        stride = 1
    out = jax.lax.conv_general_dilated(x, kernel, (stride, stride), "VALID", dimension_numbers=("NHWC", "HWIO", "NHWC"))
    return out + bias


class ValidConv(nn.Module):
    """nn.Conv(features, (k, k), (stride, stride), padding="VALID") with the same parameters
    (kernel (k, k, C, F) lecun-normal, bias zeros), evaluated by `conv_valid`."""

    features: int
    kernel_size: int
    stride: int
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        kernel = self.param(
            "kernel", nn.initializers.lecun_normal(), (self.kernel_size, self.kernel_size, x.shape[-1], self.features)
        )
        bias = self.param("bias", nn.initializers.zeros_init(), (self.features,))
        return conv_valid(x.astype(self.dtype), kernel.astype(self.dtype), bias.astype(self.dtype), self.stride)


class DepthPatchifier(nn.Module):
    """CNN over the depth frame stack (frames as channels), then a 1x1 conv to the token width.

    depth (B, F, H, W) -> tokens (B, h * w, token_width), one token per cell of the final grid,
    row-major, no positional embedding (as the reference).
    """

    cnn_layers: tuple[tuple[int, int, int], ...]
    token_width: int
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, depth: jax.Array) -> jax.Array:
        if depth.ndim != 4:
            raise ValueError(f"depth must be (batch, frames, H, W); got shape {depth.shape}")
        cnn_token_grid(depth.shape[-2:], self.cnn_layers)
        x = jnp.transpose(depth.astype(self.dtype), (0, 2, 3, 1))  # NHWC for Flax convs
        for index, (features, kernel, stride) in enumerate(self.cnn_layers):
            # Named as nn.Conv's auto-names, so parameter trees and checkpoints are unchanged.
            x = nn.relu(ValidConv(features, kernel, stride, self.dtype, name=f"Conv_{index}")(x))
        x = nn.Dense(self.token_width, dtype=self.dtype, name="to_tokens")(x)  # a 1x1 conv
        return x.reshape(x.shape[0], -1, self.token_width)


class Head(nn.Module):
    """MLP (ReLU) then a linear output whose orthogonal init is scaled by final_scale.

    features (B, in) -> (B, output_size).
    """

    hidden: tuple[int, ...]
    output_size: int
    final_scale: float = 1.0
    dtype: Any = jnp.float32  # of the hidden layers; the output layer always computes in float32
    hidden_only: bool = False  # return the last hidden layer (B, hidden[-1]) and skip the output

    @nn.compact
    def __call__(self, features: jax.Array) -> jax.Array:
        x = MLP(self.hidden, self.dtype, name="mlp")(features)
        if self.hidden_only:
            return x
        return nn.Dense(
            self.output_size, kernel_init=nn.initializers.orthogonal(self.final_scale), name="out"
        )(x.astype(jnp.float32))
