"""Encoders and heads shared by every backbone, so backbone comparisons differ only in the fusion."""

from __future__ import annotations

from collections.abc import Sequence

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

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for size in self.hidden:
            x = nn.relu(nn.Dense(size)(x))
        return x


class ProprioEncoder(nn.Module):
    """Proprioception MLP, then a linear map to one token (none when token_width is None).

    proprio (B, D_p) -> token (B, token_width), or the MLP features (B, hidden[-1]).
    """

    hidden: tuple[int, ...]
    token_width: int | None

    @nn.compact
    def __call__(self, proprio: jax.Array) -> jax.Array:
        features = MLP(self.hidden, name="mlp")(proprio)
        if self.token_width is None:
            return features
        return nn.Dense(self.token_width, name="to_token")(features)


class DepthPatchifier(nn.Module):
    """CNN over the depth frame stack (frames as channels), then a 1x1 conv to the token width.

    depth (B, F, H, W) -> tokens (B, h * w, token_width), one token per cell of the final grid,
    row-major, no positional embedding (as the reference).
    """

    cnn_layers: tuple[tuple[int, int, int], ...]
    token_width: int

    @nn.compact
    def __call__(self, depth: jax.Array) -> jax.Array:
        if depth.ndim != 4:
            raise ValueError(f"depth must be (batch, frames, H, W); got shape {depth.shape}")
        cnn_token_grid(depth.shape[-2:], self.cnn_layers)
        x = jnp.transpose(depth, (0, 2, 3, 1))  # NHWC for Flax convs
        for features, kernel, stride in self.cnn_layers:
            x = nn.relu(nn.Conv(features, (kernel, kernel), (stride, stride), padding="VALID")(x))
        x = nn.Dense(self.token_width, name="to_tokens")(x)  # a 1x1 conv
        return x.reshape(x.shape[0], -1, self.token_width)


class Head(nn.Module):
    """MLP (ReLU) then a linear output whose orthogonal init is scaled by final_scale.

    features (B, in) -> (B, output_size).
    """

    hidden: tuple[int, ...]
    output_size: int
    final_scale: float = 1.0

    @nn.compact
    def __call__(self, features: jax.Array) -> jax.Array:
        x = MLP(self.hidden, name="mlp")(features)
        return nn.Dense(
            self.output_size, kernel_init=nn.initializers.orthogonal(self.final_scale), name="out"
        )(x)
