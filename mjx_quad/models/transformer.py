"""Post-norm transformer encoder layer, as LocoTransformer and PyTorch's TransformerEncoderLayer."""

from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

# PyTorch's LayerNorm epsilon, as the reference code; Flax's default is 1e-6.
LAYER_NORM_EPS = 1e-5


class TransformerLayer(nn.Module):
    """H = LN(H + SelfAttention(H)); H = LN(H + MLP(H)). x (batch, L, d) -> (batch, L, d).

    Full softmax attention over all L tokens: O(L^2) time and memory.
    """

    num_heads: int
    mlp_dim: int
    dtype: Any = jnp.float32  # computation dtype; LayerNorm statistics are float32 either way

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        if x.ndim != 3:
            raise ValueError(f"TransformerLayer input must be (batch, L, d); got {x.shape}")
        width = x.shape[-1]
        if width % self.num_heads:
            raise ValueError(f"num_heads {self.num_heads} must divide the token width {width}")
        d = self.dtype
        attended = nn.MultiHeadDotProductAttention(num_heads=self.num_heads, dtype=d, name="attention")(x, x)
        x = nn.LayerNorm(epsilon=LAYER_NORM_EPS, dtype=d, name="norm_attention")(x + attended)
        hidden = nn.relu(nn.Dense(self.mlp_dim, dtype=d, name="mlp_in")(x))
        x = nn.LayerNorm(epsilon=LAYER_NORM_EPS, dtype=d, name="norm_mlp")(x + nn.Dense(width, dtype=d, name="mlp_out")(hidden))
        return x
