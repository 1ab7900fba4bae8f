#!/usr/bin/env bash
# Why do some programs compile slowly on the GPU? Phase 1 compiles the suspects in parallel under
# three XLA flag sets; phase 2 runs the depth, env and train benchmarks under the fastest set.
source experiments/gpu/setup.sh
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee $OUT/gpu.txt
F() { grep -v -i -E "warp|^WARNING|absl|^\s*$"; }
P=experiments/gpu/compile_probe.py; mkdir -p /tmp/probe
declare -A FL=([F0]="" [F1]="--xla_gpu_experimental_enable_fusion_autotuner=false"
               [F2]="--xla_gpu_experimental_enable_fusion_autotuner=false --xla_gpu_autotune_level=0")
probe() { local tag=$1 f=$2; shift 2; ( t0=$(date +%s); XLA_PYTHON_CLIENT_PREALLOCATE=false XLA_FLAGS="${FL[$f]}" timeout 140 python3 $P "$@" >/tmp/probe/$tag.$f.log 2>&1; echo "EXIT $tag $f rc=$? wall=$(( $(date +%s)-t0 ))s" >>/tmp/probe/$tag.$f.log ) & }
probe env F0 env_depth thin 4096; probe env F1 env_depth thin 4096; probe env F2 env_depth thin 4096
probe render F0 render thin 4096; probe noise F0 noise thin 4096; probe train F1 train thin
wait
for f in /tmp/probe/*.log; do echo "== $f"; F <$f | grep -i -E "PROBE|EXIT|slow|took|error" | cut -c1-300; done | tee $OUT/probes.log
best=F2; bc=1e9
for f in F1 F0 F2; do c=$(grep -o "PROBE env_depth thin compile_s=[0-9.]*" /tmp/probe/env.$f.log | cut -d= -f2)
  [ -n "$c" ] && awk "BEGIN{exit !($c < $bc)}" && best=$f && bc=$c; done
export XLA_FLAGS="${FL[$best]}"; echo "phase 2 flags: $best '$XLA_FLAGS'" | tee -a $OUT/probes.log
B="python3 -m mjx_quad.bench"
timeout 80 $B depth --scenes thin,sphere,rugged --envs 1024,4096,8192 --no-baseline --out $OUT/bench.jsonl 2>&1 | F | grep -v '^{' 
timeout 70 $B depth --scenes thin --envs 4096 --out $OUT/bench.jsonl 2>&1 | F | grep -v '^{'
timeout 180 $B train --backbones ssd_mamba2 --out $OUT/bench.jsonl 2>&1 | F | grep -v '^{'
timeout 60 $B env --scenes thin --envs 4096 --out $OUT/bench.jsonl 2>&1 | F | grep -v '^{'
echo; cat $OUT/bench.jsonl | cut -c1-400
