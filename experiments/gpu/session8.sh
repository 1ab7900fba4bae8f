#!/usr/bin/env bash
# The paper's full budget (24.6 M steps) for SSD-Mamba2 on `thin`, split over two calls by
# the export/resume path. First call: no runs/carry yet -> train with a time limit, export.
# Second call: carry runs/carry (the unpacked export of the first, ~13 MB) -> resume to the end,
# export, evaluate on thin/rugged/sphere.
#   run: bash experiments/gpu/session8.sh            carry: [".whl"]               (first)
#   then: mkdir -p runs/carry && tar -xzf <files_at>/run.tar.gz -C runs/carry
#   run: bash experiments/gpu/session8.sh            carry: [".whl", "runs/carry"]  (second)
# Ran 2026-12-16 on an H200: the first call alone trained the whole budget (443 s at 55,658 env steps/s).
source experiments/gpu/setup.sh
export XLA_FLAGS="--xla_gpu_experimental_enable_fusion_autotuner=false"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee $OUT/gpu.txt
F() { grep -v -i -E "warp|^WARNING|absl|^\s*$"; }
T="train.log_every=32 train.checkpoint_every=256 train.iterations_per_call=16"
if [ -d runs/carry/checkpoints ]; then
  timeout 460 python3 -m mjx_quad.train --run-dir runs/carry --resume --time-limit 400 2>&1 | F | tee $OUT/train.log | grep -E "resumed|compiled|done|limit"
  python3 -m mjx_quad.checkpoint export runs/carry $OUT/run.tar.gz 2>&1 | F | tail -1
  for scene in thin rugged sphere; do
    [ $SECONDS -lt 540 ] && timeout $((590 - SECONDS)) python3 -m mjx_quad.evaluate --checkpoint runs/carry --env $scene --episodes 32 \
      --json $OUT/eval_$scene.json 2>&1 | F | tail -8
  done
else
  timeout 560 python3 -m mjx_quad.train --env thin --model ssd_mamba2 --run-dir runs/first --time-limit 470 $T 2>&1 | F | tee $OUT/train.log | grep -E "compiled|done|limit"
  python3 -m mjx_quad.checkpoint export runs/first $OUT/run.tar.gz 2>&1 | F | tail -1
fi
echo "elapsed ${SECONDS}s"
