#!/usr/bin/env bash
# Last lease of the session (~520 s): bfloat16 activations in the training loop; then SSD-Mamba2 and
# proprio_only on `thin` at one equal budget (STEPS, default 9.96 M = 608 iterations), each exported
# (policy + metrics, for CPU-side zero-shot, selectivity and video) and evaluated on 64 episodes;
# zero-shot on rugged and sphere only if time is left.
source experiments/gpu/setup.sh
export XLA_FLAGS="--xla_gpu_experimental_enable_fusion_autotuner=false"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee $OUT/gpu.txt
F() { grep -v -i -E "warp|^WARNING|absl|^\s*$"; }
left() { [ $SECONDS -lt $((575 - $1)) ]; }  # is there room for a step of up to $1 seconds?
STEPS=${STEPS:-9961472}
timeout 70 python3 -m mjx_quad.bench train --backbones ssd_mamba2 --no-breakdown --out $OUT/bench.jsonl model.compute_dtype=bfloat16 2>&1 | F | grep train/ | grep -v '^{'
run() { local model=$1 limit=$2
  timeout $((limit + 110)) python3 -m mjx_quad.train --env thin --model $model --total-steps $STEPS --time-limit $limit \
    --run-dir /tmp/run_$model train.log_every=32 train.checkpoint_every=256 train.iterations_per_call=16 2>&1 | F | tee -a $OUT/train.log | grep -E "compiled|done|limit" 
  python3 -m mjx_quad.checkpoint export /tmp/run_$model $OUT/run_$model.tar.gz 2>&1 | F | tail -1
  left 60 && timeout 60 python3 -m mjx_quad.evaluate --checkpoint /tmp/run_$model --env thin --episodes 64 --json $OUT/eval_${model}_thin.json 2>&1 | F | tail -8; }
run ssd_mamba2 210
left 130 && run proprio_only 60
for scene in rugged sphere; do
  left 55 && timeout 55 python3 -m mjx_quad.evaluate --checkpoint /tmp/run_ssd_mamba2 --env $scene --episodes 32 --json $OUT/eval_ssd_mamba2_$scene.json 2>&1 | F | tail -8
done
echo "elapsed ${SECONDS}s"
