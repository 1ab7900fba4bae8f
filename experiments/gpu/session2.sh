#!/usr/bin/env bash
# A short GPU lease: physics and depth throughput on `thin`, then the training loop's throughput.
source experiments/gpu/setup.sh
B="python3 -m mjx_quad.bench"
F() { grep -v -i -E "warp|^WARNING|absl"; }
nvidia-smi --query-gpu=name,memory.total --format=csv | tee $OUT/gpu.txt
timeout 80 $B env --scenes thin --envs 4096 --steps 20 --out $OUT/bench.jsonl 2>&1 | F | tail -3
timeout 70 $B depth --scenes thin --envs 4096 --out $OUT/bench.jsonl 2>&1 | F | tail -3
timeout 150 $B train --backbones ssd_mamba2 --no-breakdown --out $OUT/bench.jsonl 2>&1 | F | tail -3
timeout 60 $B depth --scenes rugged --envs 4096 --no-baseline --out $OUT/bench.jsonl 2>&1 | F | tail -2
cat $OUT/bench.jsonl
