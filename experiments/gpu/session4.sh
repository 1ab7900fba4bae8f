#!/usr/bin/env bash
# Where the training iteration's time goes (profile), the model and latency suites, and the
# rugged caster's cost against its walk length.
source experiments/gpu/setup.sh
export XLA_FLAGS="--xla_gpu_experimental_enable_fusion_autotuner=false"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee $OUT/gpu.txt
F() { grep -v -i -E "warp|^WARNING|absl|^\s*$"; }
B="python3 -m mjx_quad.bench"
timeout 120 python3 experiments/gpu/profile_probe.py ssd_mamba2 2>&1 | F | tee $OUT/profile.txt | cut -c1-250
for s in 16 24; do timeout 40 $B depth --scenes rugged --envs 4096 --no-baseline --out $OUT/bench.jsonl env.depth.hfield_steps=$s 2>&1 | F | grep rugged | grep -v '^{'; done
timeout 150 $B model --out $OUT/bench.jsonl 2>&1 | F | grep -v '^{'
timeout 60 $B latency --out $OUT/bench.jsonl 2>&1 | F | grep -v '^{'
JAX_PLATFORMS=cpu timeout 60 $B latency --out $OUT/bench.jsonl 2>&1 | F | grep -v '^{'
