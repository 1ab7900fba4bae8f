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

from mjx_quad.config import PPOConfig
from mjx_quad.models import BACKBONES, ModelConfig, make_policy
from mjx_quad.ppo.losses import Minibatch, ppo_loss

VARIANTS = {"apart": {}, "fused": {"fused_actor_critic": True}, "shared": {"shared_trunk": True}}


def probe(backbone: str, variant: str, minibatch: int) -> dict:
    ac = make_policy(ModelConfig(backbone=backbone, **VARIANTS[variant]), 93, (4, 64, 64), 12)
    params = jax.eval_shape(ac.init, jax.random.key(0))

    def spec(*shape):
        return jax.ShapeDtypeStruct((minibatch, *shape), jnp.float32)

    batch = Minibatch(obs={"proprio": spec(93), "depth": spec(4, 64, 64)}, action=spec(12),
                      log_prob=spec(), advantage=spec(), target=spec())  # fmt: skip
    grad = jax.grad(lambda p, b: ppo_loss(p, b, ac.policy_value_apply, PPOConfig())[0])
    t0 = time.perf_counter()
    compiled = jax.jit(grad).lower(params, batch).compile()
    entry = compiled.as_text().split("ENTRY", 1)[1]
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    return {"variant": variant, "gflop": cost["flops"] / 1e9,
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
