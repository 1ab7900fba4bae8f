#!/usr/bin/env bash
# Does it learn? The paper's setting on `thin` for SSD-Mamba2 and proprio_only at one equal budget,
# each evaluated on 64 episodes; then, if time is left, the iteration profile.
source experiments/gpu/setup.sh
export XLA_FLAGS="--xla_gpu_experimental_enable_fusion_autotuner=false"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee $OUT/gpu.txt
F() { grep -v -i -E "warp|^WARNING|absl|^\s*$"; }
STEPS=${STEPS:-6029312}
run() { local model=$1 limit=$2 tag=$3
  timeout $((limit + 150)) python3 -m mjx_quad.train --env thin --model $model --total-steps $STEPS --time-limit $limit \
    --run-dir /tmp/run_$tag train.log_every=32 train.checkpoint_every=256 train.iterations_per_call=16 2>&1 | F | tee -a $OUT/train.log | tail -6
  python3 -m mjx_quad.checkpoint export /tmp/run_$tag $OUT/run_$tag.tar.gz 2>&1 | F  # policy + metrics, a few MB
  timeout 100 python3 -m mjx_quad.evaluate --checkpoint /tmp/run_$tag --env thin --episodes 64 --json $OUT/eval_${tag}_thin.json 2>&1 | F | tail -7; }
run ssd_mamba2 190 ssd
run proprio_only 50 prop
echo "elapsed ${SECONDS}s"
B="python3 -m mjx_quad.bench"
[ $SECONDS -lt 400 ] && timeout 40 $B depth --scenes rugged --envs 4096 --no-baseline --out $OUT/bench.jsonl 2>&1 | F | grep rugged | grep -v '^{'
[ $SECONDS -lt 420 ] && timeout 30 $B latency --out $OUT/bench.jsonl 2>&1 | F | grep -v '^{'
[ $SECONDS -lt 360 ] && timeout $((450 - SECONDS)) python3 experiments/gpu/profile_probe.py ssd_mamba2 2>&1 | F | tee $OUT/profile.txt | cut -c1-250
echo "elapsed ${SECONDS}s"
