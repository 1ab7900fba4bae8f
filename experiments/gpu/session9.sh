#!/usr/bin/env bash
# Planned: the levers on the training loop that session 6/7 could not measure, each in the same
# call as the fp32 baseline (compare only within one call): bf16 activations, 4 seeds in one
# program, minibatch 4096 (is an SGD step bound by kernel count?), and the other backbones.
# Every `bench train` gets >= 100 s: it compiles init and the chunk before timing.
source experiments/gpu/setup.sh
export XLA_FLAGS="--xla_gpu_experimental_enable_fusion_autotuner=false"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee $OUT/gpu.txt
F() { grep -v -i -E "warp|^WARNING|absl|^\s*$"; }
left() { [ $SECONDS -lt $((580 - $1)) ]; }
BT() { local out=$1; shift; left 100 && timeout 100 python3 -m mjx_quad.bench train --no-breakdown --out $OUT/$out "$@" 2>&1 | F | grep train/ | grep -v '^{'; }
BT bench.jsonl --backbones ssd_mamba2
BT bench_bf16.jsonl --backbones ssd_mamba2 model.compute_dtype=bfloat16
BT bench_seeds4.jsonl --backbones ssd_mamba2 train.num_seeds=4
BT bench_mb4096.jsonl --backbones ssd_mamba2 ppo.minibatch_size=4096
BT bench.jsonl --backbones transformer
BT bench.jsonl --backbones mamba2_vision
echo "elapsed ${SECONDS}s"
