#!/usr/bin/env bash
# One short call (what was left of a session whose machine starts kept failing): `bench train` of
# SSD-Mamba2 with the shared trunk beside the fused two-network loop, in the same call, then the
# shared trunk with bf16 activations if time remains. TOTAL: seconds this call may use.
#   run: TOTAL=330 bash experiments/gpu/session15.sh        carry: [".whl"]
source experiments/gpu/setup.sh
export XLA_FLAGS="--xla_gpu_experimental_enable_fusion_autotuner=false"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee $OUT/gpu.txt
F() { grep -v -i -E "warp|^WARNING|absl|^\s*$"; }
TOTAL=${TOTAL:-330}
left() { [ $SECONDS -lt $((TOTAL - $1)) ]; }
BT() { left 100 && timeout 100 python3 -m mjx_quad.bench train --no-breakdown --backbones ssd_mamba2 --out $OUT/bench.jsonl "$@" 2>&1 | F | grep train/ | grep -v '^{'; }
BT model.shared_trunk=True
BT model.fused_actor_critic=True
BT model.shared_trunk=True model.compute_dtype=bfloat16
echo "elapsed ${SECONDS}s"
