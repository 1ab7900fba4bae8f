#!/usr/bin/env bash
# One call, most valuable first: the 16-step rugged caster and sphere vs vmap(mjx.ray); the train
# loop with the space-to-depth CNN and with bfloat16 activations (is the
# update bound by bytes?); GPU latency; a kernel profile of one iteration; 4 seeds in one program;
# the model suite. Each step is guarded so the call ends inside the 600 s limit.
source experiments/gpu/setup.sh
export XLA_FLAGS="--xla_gpu_experimental_enable_fusion_autotuner=false"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee $OUT/gpu.txt
F() { grep -v -i -E "warp|^WARNING|absl|^\s*$"; }
B="python3 -m mjx_quad.bench"
T() { grep train/ | grep -v '^{'; }
left() { [ $SECONDS -lt $((580 - $1)) ]; }  # is there room for a step of up to $1 seconds?
timeout 40 $B depth --scenes rugged --envs 1024,4096,8192 --no-baseline --out $OUT/bench.jsonl 2>&1 | F | grep rugged | grep -v '^{'
timeout 50 $B depth --scenes sphere --envs 4096 --out $OUT/bench.jsonl 2>&1 | F | grep sphere | grep -v '^{'
timeout 90 $B train --backbones ssd_mamba2 --no-breakdown --out $OUT/bench.jsonl 2>&1 | F | T
left 80 && timeout 80 $B train --backbones ssd_mamba2 --no-breakdown --out $OUT/bench_bf16.jsonl model.compute_dtype=bfloat16 2>&1 | F | T
left 30 && timeout 30 $B latency --out $OUT/bench.jsonl 2>&1 | F | grep -v '^{'
left 100 && timeout 100 python3 experiments/gpu/profile_probe.py ssd_mamba2 2>&1 | F | tee $OUT/profile.txt | cut -c1-250
left 80 && timeout 80 $B train --backbones ssd_mamba2 --no-breakdown --out $OUT/bench.jsonl train.num_seeds=4 2>&1 | F | T
left 40 && timeout $((575 - SECONDS)) $B model --out $OUT/bench.jsonl 2>&1 | F | grep -v '^{'
echo "elapsed ${SECONDS}s"
