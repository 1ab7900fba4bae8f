#!/usr/bin/env bash
# One call (H100, 2026-12-16, 543 s): the fused actor-critic beside the paper baseline (`bench
# train`, same call; the baseline with its default written out, model.fused_actor_critic=False), then a
# 4x batch (8,192 envs, minibatch 4,096, Adam 3e-4: the "fast" preset it was written for, removed
# after this run learned worse) on `thin` towards the paper's 24.6 M steps, fused if the bench found
# it faster; exported and evaluated on thin (64 episodes; here it ran out of time first).
#   run: bash experiments/gpu/session12.sh        carry: [".whl"]
source experiments/gpu/setup.sh
export XLA_FLAGS="--xla_gpu_experimental_enable_fusion_autotuner=false"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee $OUT/gpu.txt
F() { grep -v -i -E "warp|^WARNING|absl|^\s*$"; }
left() { [ $SECONDS -lt $((585 - $1)) ]; }
BT() { left 100 && timeout 100 python3 -m mjx_quad.bench train --no-breakdown --backbones ssd_mamba2 --out $OUT/bench.jsonl "$@" 2>&1 | F | grep train/ | grep -v '^{'; }
BT model.fused_actor_critic=False
BT model.fused_actor_critic=True
FUSED=$(python3 -c "
import json; r = [json.loads(l) for l in open('$OUT/bench.jsonl')]
print('model.fused_actor_critic=True' if len(r) == 2 and r[1]['figure'] > r[0]['figure'] else '')" 2>/dev/null)
echo "fast run with: ${FUSED:-networks apart}"
T="train.log_every=16 train.checkpoint_every=128 train.iterations_per_call=8"
LIMIT=$((585 - SECONDS - 60 - 70))  # leave compile (~60 s), export and evaluation (~70 s)
timeout $((LIMIT + 90)) python3 -m mjx_quad.train --env thin ppo.num_envs=8192 ppo.minibatch_size=4096 ppo.policy_learning_rate=3e-4 ppo.value_learning_rate=3e-4 --run-dir /tmp/fast --time-limit $LIMIT $T $FUSED 2>&1 | F | tee $OUT/train_fast.log | grep -E "compiled|done|limit|error"
python3 -m mjx_quad.checkpoint export /tmp/fast $OUT/fast_run.tar.gz 2>&1 | F | tail -1
left 45 && timeout $((580 - SECONDS)) python3 -m mjx_quad.evaluate --checkpoint /tmp/fast --env thin --episodes 64 --json $OUT/eval_fast_thin.json 2>&1 | F | tail -8
echo "elapsed ${SECONDS}s"
