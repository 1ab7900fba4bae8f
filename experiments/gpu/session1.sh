#!/usr/bin/env bash
# One GPU lease: a real training run on `thin` under a wall-clock limit, its evaluation, then the
# env and depth benchmarks. Everything lands in $OUT.
source experiments/gpu/setup.sh
B="python3 -m mjx_quad.bench"
F() { grep -v -i -E "warp|^WARNING|absl"; }
nvidia-smi --query-gpu=name,memory.total --format=csv | tee $OUT/gpu.txt
timeout 300 python3 -m mjx_quad.train --env thin --total-steps 4915200 --time-limit ${TRAIN_SECONDS:-170} \
  --run-dir /tmp/run_ssd train.log_every=20 train.checkpoint_every=100000 train.iterations_per_call=10 2>&1 | F | tee $OUT/train_ssd.log | tail -22
cp /tmp/run_ssd/metrics.jsonl $OUT/metrics_ssd.jsonl; cp /tmp/run_ssd/summary.json $OUT/summary_ssd.json
timeout 80 python3 -m mjx_quad.evaluate --checkpoint /tmp/run_ssd --env thin --episodes 64 --json $OUT/eval_ssd_thin.json 2>&1 | F | tail -8
timeout 75 $B env --scenes thin --envs 4096 --steps 20 --out $OUT/bench.jsonl 2>&1 | F | tail -3
timeout 70 $B depth --scenes thin --envs 4096 --out $OUT/bench.jsonl 2>&1 | F | tail -3
cat $OUT/bench.jsonl
