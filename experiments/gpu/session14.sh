#!/usr/bin/env bash
# One call: the shared trunk (model.shared_trunk: one encoder + fusion trunk feeding the policy and
# value heads, the paper's Algorithm 1) beside the fastest two-network loop (fused), `bench train`
# in the same call; then SSD-Mamba2 with the shared trunk on `thin` for the paper's 24.6 M steps,
# exported (evaluated on the CPU from the export). If time runs out first (TOTAL seconds, default
# 585), the export carries the learner, so `train --resume` continues it.
#   run: bash experiments/gpu/session14.sh        carry: [".whl"]
source experiments/gpu/setup.sh
export XLA_FLAGS="--xla_gpu_experimental_enable_fusion_autotuner=false"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee $OUT/gpu.txt
F() { grep -v -i -E "warp|^WARNING|absl|^\s*$"; }
TOTAL=${TOTAL:-585}  # seconds this call may use
left() { [ $SECONDS -lt $((TOTAL - $1)) ]; }
BT() { left 100 && timeout 100 python3 -m mjx_quad.bench train --no-breakdown --backbones ssd_mamba2 --out $OUT/bench.jsonl "$@" 2>&1 | F | grep train/ | grep -v '^{'; }
BT model.fused_actor_critic=True
BT model.shared_trunk=True
T="train.log_every=16 train.checkpoint_every=256 train.iterations_per_call=12"
LIMIT=$((TOTAL - SECONDS - 60 - 25))  # leave compile (~60 s) and export (~25 s)
timeout $((LIMIT + 75)) python3 -m mjx_quad.train --env thin model.shared_trunk=True --run-dir /tmp/shared --time-limit $LIMIT $T 2>&1 | F | tee $OUT/train_shared.log | grep -E "compiled|done|limit|error|Error"
python3 -m mjx_quad.checkpoint export /tmp/shared $OUT/shared_run.tar.gz 2>&1 | F | tail -1
ls -la $OUT; echo "elapsed ${SECONDS}s"
