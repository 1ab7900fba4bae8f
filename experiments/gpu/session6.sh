#!/usr/bin/env bash
# Next lease (planned, ~8 min): where the update's time goes and what moves it. Kernel profile of
# one iteration; the train loop at 1/4/10 seeds (the paper's 10-seed protocol is one program);
# the 16-step rugged caster; the model and latency suites.
source experiments/gpu/setup.sh
export XLA_FLAGS="--xla_gpu_experimental_enable_fusion_autotuner=false"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee $OUT/gpu.txt
F() { grep -v -i -E "warp|^WARNING|absl|^\s*$"; }
B="python3 -m mjx_quad.bench"
timeout 150 python3 experiments/gpu/profile_probe.py ssd_mamba2 2>&1 | F | tee $OUT/profile.txt | cut -c1-250
timeout 40 $B depth --scenes rugged --envs 1024,4096,8192 --no-baseline --out $OUT/bench.jsonl 2>&1 | F | grep rugged | grep -v '^{'
for s in 4 10; do timeout 120 $B train --backbones ssd_mamba2 --no-breakdown --out $OUT/bench.jsonl train.num_seeds=$s 2>&1 | F | grep train/ | grep -v '^{'; done
timeout 30 $B latency --out $OUT/bench.jsonl 2>&1 | F | grep -v '^{'
JAX_PLATFORMS=cpu timeout 40 $B latency --out $OUT/bench.jsonl 2>&1 | F | grep -v '^{'
[ $SECONDS -lt 420 ] && timeout $((560 - SECONDS)) $B model --out $OUT/bench.jsonl 2>&1 | F | grep -v '^{'
echo "elapsed ${SECONDS}s"
