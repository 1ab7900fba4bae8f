#!/usr/bin/env bash
# One GPU lease: throughput of the training loop, a short real training run sized to a wall-clock
# budget, its evaluation, then the env and depth benchmarks. Everything lands in $OUT.
source experiments/gpu/setup.sh
B="python3 -m mjx_quad.bench"
F() { grep -v -i -E "warp|^WARNING|absl"; }
nvidia-smi --query-gpu=name,memory.total,clocks.sm --format=csv | tee $OUT/gpu.txt
TRAIN_SECONDS=${TRAIN_SECONDS:-200}
timeout 200 $B train --backbones ssd_mamba2 --no-breakdown --out $OUT/bench.jsonl 2>&1 | F | tail -3
SPS=$(python3 -c "import json; r=[json.loads(l) for l in open('$OUT/bench.jsonl')]; print(int(r[-1]['figure']))" 2>/dev/null || echo 20000)
TOTAL=$(( SPS * TRAIN_SECONDS / 16384 * 16384 ))
echo "training ssd_mamba2 on thin for $TOTAL env steps (measured $SPS steps/s)"
timeout $(( TRAIN_SECONDS + 150 )) python3 -m mjx_quad.train --env thin --total-steps $TOTAL --run-dir /tmp/run_ssd \
  train.log_every=20 train.checkpoint_every=100000 train.iterations_per_call=10 2>&1 | F | tee $OUT/train_ssd.log | tail -25
cp /tmp/run_ssd/metrics.jsonl $OUT/metrics_ssd.jsonl; cp /tmp/run_ssd/summary.json $OUT/summary_ssd.json
timeout 120 python3 -m mjx_quad.evaluate --checkpoint /tmp/run_ssd --env thin --episodes 128 --json $OUT/eval_ssd_thin.json 2>&1 | F | tail -9
timeout 90 $B env --scenes thin --envs 4096 --steps 20 --out $OUT/bench.jsonl 2>&1 | F | tail -4
timeout 120 $B depth --scenes thin,rugged --envs 4096 --out $OUT/bench.jsonl 2>&1 | F | tail -6
cat $OUT/bench.jsonl
