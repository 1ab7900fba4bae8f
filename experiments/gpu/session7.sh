#!/usr/bin/env bash
# The paper's setting on `thin` for as long as one call allows (LIMIT seconds of training, STEPS the
# schedule's budget, EXTRA more overrides), then the policy evaluated on `thin` and zero-shot on
# `rugged` and `sphere` (64 episodes each), and exported (policy + metrics) for CPU-side figures.
source experiments/gpu/setup.sh
export XLA_FLAGS="--xla_gpu_experimental_enable_fusion_autotuner=false"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee $OUT/gpu.txt
F() { grep -v -i -E "warp|^WARNING|absl|^\s*$"; }
LIMIT=${LIMIT:-300}; STEPS=${STEPS:-24576000}; MODEL=${MODEL:-ssd_mamba2}
timeout $((LIMIT + 150)) python3 -m mjx_quad.train --env thin --model $MODEL --total-steps $STEPS --time-limit $LIMIT \
  --run-dir /tmp/run train.log_every=32 train.checkpoint_every=256 train.iterations_per_call=16 $EXTRA 2>&1 | F | tee $OUT/train.log | tail -8
python3 -m mjx_quad.checkpoint export /tmp/run $OUT/run_$MODEL.tar.gz 2>&1 | F
for scene in thin rugged sphere; do
  [ $SECONDS -lt 540 ] && timeout $((590 - SECONDS)) python3 -m mjx_quad.evaluate --checkpoint /tmp/run --env $scene --episodes 64 \
    --json $OUT/eval_${MODEL}_$scene.json 2>&1 | F | tail -7
done
echo "elapsed ${SECONDS}s"
