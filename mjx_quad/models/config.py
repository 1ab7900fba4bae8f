"""Network configuration shared by every backbone (the paper's architecture table)."""

from __future__ import annotations

import dataclasses
import math

BACKBONES = ("ssd_mamba2", "transformer", "transformer_vision", "mamba2_vision", "proprio_only")
SCAN_IMPLS = ("chunked", "scan")
# jax.default_matmul_precision values: precision of every matmul and conv in both networks.
MATMUL_PRECISIONS = ("default", "float32", "tensorfloat32", "bfloat16")
COMPUTE_DTYPES = ("float32", "bfloat16")


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """Sizes of the policy and value networks; both networks use the same config.

    cnn_layers: (features, kernel, stride) per VALID conv over the depth frame stack; the default
    is the Nature CNN of the reference code, 64 -> 15 -> 6 -> 4, i.e. 16 visual tokens.
    Mamba2 inner width is expand * token_width, split into heads of head_dim channels. The paper's
    parameter counts are reproduced exactly at the reference code's width 64 with d_state 16,
    expand 2, head_dim 16 (8 heads) and mlp_dim 256 (84-D proprio, 6-D action); at the paper's
    stated width 128 the default head_dim 32 keeps those 8 heads.
    """

    backbone: str = "ssd_mamba2"
    token_width: int = 128
    proprio_hidden: tuple[int, ...] = (256, 256)
    head_hidden: tuple[int, ...] = (256, 256)
    cnn_layers: tuple[tuple[int, int, int], ...] = ((32, 8, 4), (64, 4, 2), (64, 3, 1))
    num_layers: int = 2
    # Mamba2 fusion layers.
    d_state: int = 16
    expand: int = 2
    head_dim: int = 32
    d_conv: int = 4
    chunk_size: int = 64
    scan_impl: str = "chunked"
    # Transformer fusion layers (post-norm, LocoTransformer style).
    num_heads: int = 4
    mlp_dim: int = 256
    # Gaussian policy: state-independent log std, and a small final layer so initial actions ~ 0.
    init_log_std: float = math.log(0.125)
    policy_init_scale: float = 0.01
    # Temporal mode (beyond the paper): the SSM and conv states flow across control steps, so the
    # policy is recurrent over an episode; reset at episode starts. Rollouts advance one control step
    # (1 + N tokens) at a time from the carried state; training runs the chunked form over each
    # environment's whole unroll from the state stored at its start.
    temporal: bool = False
    # Precision of matmuls and convs, as jax.default_matmul_precision: "default" leaves the choice
    # to the backend (XLA:GPU may use TF32 passes for float32), "float32" forces full precision,
    # "tensorfloat32" allows TF32; "bfloat16" is JAX's fastest setting (lowered as "default").
    # Parameters, activations and the SSD recurrence stay float32 either way.
    matmul_precision: str = "default"
    # Dtype of activations in the encoders, fusion layers and hidden head layers: "bfloat16" halves
    # the bytes the update moves (it is memory-bound, see experiments/results/bench). Parameters,
    # optimiser state, LayerNorm/RMSNorm statistics, Mamba2 step sizes and SSD recurrence, and the
    # output layers (action mean, value) stay float32.
    compute_dtype: str = "float32"
    # Train the policy and value networks as one: their identical trunks (everything up to the
    # output layers) run vmapped over stacked parameters, so each kernel does both networks' work.
    # The same maths; parameters and checkpoints are unchanged. It made the training loop 7.7 %
    # faster on an H100 (experiments/results/bench). Off by default: with train.num_seeds > 1 the
    # compiled step segfaults on XLA:CPU (jax 0.10.2), so RunConfig refuses that combination.
    # Temporal mode runs the two networks apart whatever this says.
    fused_actor_critic: bool = False
    # One trunk (encoders and fusion layers) for both: its features feed a policy head and a value
    # head, as the paper's Algorithm 1 (h_t = f_fuse(o_t) for pi_theta and V_phi) and its loss
    # J(theta, phi) have it, so the value loss (times ppo.value_cost) trains the trunk too. Half the
    # trunk work of two networks. Off by default: the reference code trains two networks.
    shared_trunk: bool = False

    def validate(self) -> ModelConfig:
        """Raises ValueError (one line naming the field) on an invalid config; returns self."""
        if self.backbone not in BACKBONES:
            raise ValueError(f"unknown backbone {self.backbone!r}; valid: {', '.join(BACKBONES)}")
        if self.matmul_precision not in MATMUL_PRECISIONS:
            raise ValueError(
                f"unknown matmul_precision {self.matmul_precision!r}; valid: {', '.join(MATMUL_PRECISIONS)}"
            )
        if self.compute_dtype not in COMPUTE_DTYPES:
            raise ValueError(f"unknown compute_dtype {self.compute_dtype!r}; valid: {', '.join(COMPUTE_DTYPES)}")
        if self.scan_impl not in SCAN_IMPLS:
            raise ValueError(f"unknown scan_impl {self.scan_impl!r}; valid: {', '.join(SCAN_IMPLS)}")
        positive = dict(
            token_width=self.token_width,
            num_layers=self.num_layers,
            d_state=self.d_state,
            expand=self.expand,
            head_dim=self.head_dim,
            d_conv=self.d_conv,
            chunk_size=self.chunk_size,
            num_heads=self.num_heads,
            mlp_dim=self.mlp_dim,
        )
        for name, value in positive.items():
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be a positive int; got {value!r}")
        for name in ("proprio_hidden", "head_hidden"):
            sizes = getattr(self, name)
            if not isinstance(sizes, tuple) or not all(isinstance(s, int) and s > 0 for s in sizes):
                raise ValueError(f"{name} must be a tuple of positive ints; got {sizes!r}")
        if (
            not isinstance(self.cnn_layers, tuple)
            or not self.cnn_layers
            or not all(
                isinstance(layer, tuple)
                and len(layer) == 3
                and all(isinstance(v, int) and v > 0 for v in layer)
                for layer in self.cnn_layers
            )
        ):
            raise ValueError(
                f"cnn_layers must be a non-empty tuple of (features, kernel, stride) positive ints; "
                f"got {self.cnn_layers!r}"
            )
        if (self.expand * self.token_width) % self.head_dim:
            raise ValueError(
                f"head_dim {self.head_dim} must divide the Mamba2 inner width "
                f"expand * token_width = {self.expand * self.token_width}"
            )
        if self.token_width % self.num_heads:
            raise ValueError(f"num_heads {self.num_heads} must divide token_width {self.token_width}")
        if not math.isfinite(self.init_log_std):
            raise ValueError(f"init_log_std must be finite; got {self.init_log_std!r}")
        if not self.policy_init_scale > 0:
            raise ValueError(f"policy_init_scale must be > 0; got {self.policy_init_scale!r}")
        if self.temporal and self.backbone != "ssd_mamba2":
            raise ValueError(
                f"temporal=True carries SSM state across control steps for ssd_mamba2 only; backbone is {self.backbone!r}"
            )
        if self.shared_trunk and self.fused_actor_critic:
            raise ValueError(
                "shared_trunk=True and fused_actor_critic=True: fusing stacks two trunks, a shared trunk has one; pick one"
            )
        if self.shared_trunk and self.temporal:
            raise ValueError("shared_trunk=True with temporal=True: temporal policies keep two networks; pick one")
        return self
