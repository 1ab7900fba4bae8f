#!/usr/bin/env bash
# Proprio-Only on `thin` at the paper's whole budget (24.6 M steps), for the equal-budget comparison
# with the SSD-Mamba2 run of session8.sh; exported and evaluated on thin (64 episodes).
#   run: bash experiments/gpu/session13.sh        carry: [".whl"]
source experiments/gpu/setup.sh
export XLA_FLAGS="--xla_gpu_experimental_enable_fusion_autotuner=false"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee $OUT/gpu.txt
F() { grep -v -i -E "warp|^WARNING|absl|^\s*$"; }
T="train.log_every=32 train.checkpoint_every=256 train.iterations_per_call=16"
timeout ${LIMIT:-330} python3 -m mjx_quad.train --env thin --model proprio_only --run-dir /tmp/proprio --time-limit $((${LIMIT:-330} - 80)) $T 2>&1 | F | tee $OUT/train_proprio.log | grep -E "compiled|done|limit|error"
python3 -m mjx_quad.checkpoint export /tmp/proprio $OUT/proprio_run.tar.gz 2>&1 | F | tail -1
timeout 60 python3 -m mjx_quad.evaluate --checkpoint /tmp/proprio --env thin --episodes 64 --json $OUT/eval_proprio_thin.json 2>&1 | F | tail -8
echo "elapsed ${SECONDS}s"
