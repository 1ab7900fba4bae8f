"""Policy and value networks: SSD core, Mamba2 layer, encoders, transformer baseline, make_policy."""

from mjx_quad.models.config import BACKBONES, SCAN_IMPLS, ModelConfig
from mjx_quad.models.mamba2 import Mamba2, Mamba2Cache, Mamba2Params, mamba2_forward, mamba2_step
from mjx_quad.models.policies import ActorCritic, Obs, Params, make_policy, uses_depth, uses_proprio
from mjx_quad.models.ssd import segsum, ssd_chunked, ssd_scan, ssd_step
from mjx_quad.models.transformer import TransformerLayer

__all__ = [
    "BACKBONES",
    "SCAN_IMPLS",
    "ActorCritic",
    "Mamba2",
    "Mamba2Cache",
    "Mamba2Params",
    "ModelConfig",
    "Obs",
    "Params",
    "TransformerLayer",
    "make_policy",
    "mamba2_forward",
    "mamba2_step",
    "segsum",
    "ssd_chunked",
    "ssd_scan",
    "ssd_step",
    "uses_depth",
    "uses_proprio",
]
