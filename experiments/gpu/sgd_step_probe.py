"""What one PPO SGD step costs with the policy and value networks apart, fused, or sharing one
trunk: XLA's FLOP count and the number of fused kernels (fusions + library calls) in the compiled
gradient of the PPO loss, at minibatch M with 64x64x4 depth. Compiles only; runs on any device
(the kernel count is the backend's own, so a CPU count is a proxy for a GPU's).

    python experiments/gpu/sgd_step_probe.py [--minibatch 1024] [--backbone ssd_mamba2]
"""

from __future__ import annotations

import argparse
import re
import time

import jax
import jax.numpy as jnp

from mjx_quad.complexity import PAPER_SIZES, flops_of, obs_spec
from mjx_quad.config import PPOConfig
from mjx_quad.models import BACKBONES, ModelConfig, make_policy
from mjx_quad.ppo.losses import Minibatch, ppo_loss

VARIANTS = {"apart": {}, "fused": {"fused_actor_critic": True}, "shared": {"shared_trunk": True}}


def probe(backbone: str, variant: str, minibatch: int) -> dict:
    proprio, depth, actions = PAPER_SIZES["proprio_size"], PAPER_SIZES["depth_shape"], PAPER_SIZES["action_size"]
    ac = make_policy(ModelConfig(backbone=backbone, **VARIANTS[variant]), proprio, depth, actions)
    params = jax.eval_shape(ac.init, jax.random.key(0))
    per_sample = jax.ShapeDtypeStruct((minibatch,), jnp.float32)
    batch = Minibatch(obs=obs_spec(minibatch, proprio, depth), action=jax.ShapeDtypeStruct((minibatch, actions), jnp.float32),
                      log_prob=per_sample, advantage=per_sample, target=per_sample)  # fmt: skip
    grad = jax.grad(lambda p, b: ppo_loss(p, b, ac.policy_value_apply, PPOConfig())[0])
    t0 = time.perf_counter()
    compiled = jax.jit(grad).lower(params, batch).compile()
    entry = compiled.as_text().split("ENTRY", 1)[1]
    return {"variant": variant, "gflop": flops_of(compiled) / 1e9,
            "kernels": len(re.findall(r"= \S+ fusion\(", entry)) + len(re.findall(r"custom-call\(", entry)),
            "compile_s": time.perf_counter() - t0}  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--minibatch", type=int, default=1024)
    p.add_argument("--backbone", default="ssd_mamba2", choices=BACKBONES)
    args = p.parse_args()
    print(f"{args.backbone}, minibatch {args.minibatch}, {jax.devices()[0].device_kind}")
    print("| networks | GFLOP per SGD step | fused kernels | compile s |\n| --- | --- | --- | --- |")
    for variant in VARIANTS:
        r = probe(args.backbone, variant, args.minibatch)
        print(f"| {variant} | {r['gflop']:.1f} | {r['kernels']} | {r['compile_s']:.0f} |", flush=True)


if __name__ == "__main__":
    main()
