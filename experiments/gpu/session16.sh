#!/usr/bin/env bash
# A re-entrant queue over as many calls as the session allows (each call: TOTAL seconds, default 585).
#  1. `bench train` of SSD-Mamba2 (same call, same card): the fused two-network loop (baseline), the
#     shared trunk, the shared trunk with bf16 activations, and the shared trunk with 4 vmapped seeds.
#     Skipped when runs/g16/bench.done exists (a warm machine keeps runs/) or SKIP_BENCH=1; the
#     same holds for BENCH=levers and BENCH=pair below, each with its own MODE.done marker.
#  2. Training runs on `thin` at the paper's 24.6 M steps, in order; each is resumed where the last
#     call left it (runs/g16/NAME on a warm machine, else a carried unpacked export runs/carry/NAME):
#       shared       SSD-Mamba2 with the shared trunk (does it learn as well as two networks?)
#       transformer  Transformer Proprio-Vision, fused networks (experiment 1's missing baseline)
#       bf16         SSD-Mamba2, shared trunk + bf16 activations (the fastest loop: does it still learn?)
#       fast         the same at 4,096 envs x 4 steps (the first loop past 100k env steps/s: does it learn?)
#       tvision      Transformer Vision-Only, fused networks (experiment 1's next missing baseline)
#       mvision      Mamba2 Vision-Only, fused networks (experiment 1's last missing baseline)
#       seeds_bf16   shared trunk + bf16, seeds 1-2 in one program (49 M env steps; 451 s on an H200)
#       nowalls      two networks (fused) on `thin` without its side walls (381 s on an H200; the walls probe)
#       paper_s1     two networks (fused), seed 1 alone (~6.5 min on an H200: one call)
#       paper_s2     the same, seed 2: with seed 0, 3 seeds of the paper setting, as seed groups
#                    (experiments/common.seed_groups pools them)
#       frames8      the paper setting (fused) with 8 stacked depth frames (experiment 3, seed 0)
#       frames16     the same with 16 frames
#       frames8_s1   8 frames, seed 1 (and frames8_s2, seed 2): seeds beside frames8's seed 0
#       emptystart   the paper setting (fused) with the curriculum starting from empty layouts
#                    (env.curriculum.start_density=0; the walls probe's second remedy)
#       transformer_s1  Transformer Proprio-Vision (fused), seed 1 (and transformer_s2, seed 2):
#                    seeds beside its seed 0, for experiment 1's SSD-Mamba2 vs Transformer ranking
#       emptystart_s1  emptystart at seed 1
#  BENCH=levers replaces step 1: the fastest configuration with its time breakdown before and after
#     the parallel dart throwing, then 4,096 envs x 4 steps, once per machine (runs/g16/levers.done);
#     carry runs/base_src too (see below).
#  BENCH=frames replaces step 1: the fused paper setting at 4, 8 and 16 stacked depth frames,
#     headline figures only (~260 s), once per machine (runs/g16/frames.done): experiment 3's cost.
#  BENCH=pair replaces step 1: the fastest configuration at 4,096 x 4 and at 2,048 x 8, headline
#     figures only (~200 s), once per machine (runs/g16/pair.done): the 100k target on this card.
#     Every run is exported when its call ends: $OUT/NAME.tar.gz while unfinished, $OUT/NAME_policy.tar.gz (actor only) once finished.
#   run: SKIP_BENCH=1 QUEUE="transformer_s2 emptystart_s1" EVAL=thin TOTAL=585 bash
#        experiments/gpu/session16.sh, then again on the warm machine (one run per call)
#   short budget: BENCH=pair QUEUE=none TOTAL=260 (4,096 x 4 and 2,048 x 8 only; TOTAL=170: 4,096 x 4)
#   experiment 3's cost: BENCH=frames QUEUE=none TOTAL=330 (done in session 46, one H100)
#   (levers, done in session 29: BENCH=levers LEVERS_FAST=1 QUEUE=none TOTAL=330, before / after / 4,096 x 4)
#   EVAL="thin rugged sphere flat": evaluate each finished run on these scenes too (see eval_finished)
#   carry: [".whl"] (plus "runs/base_src" for BENCH=levers, "runs/carry" to resume an exported run)
MODE=${BENCH:-bench}  # the step-1 benches; each runs once per machine (runs/g16/MODE.done)
case $MODE in bench|levers|pair|frames) ;; *) echo "error: unknown BENCH '$BENCH'; valid: levers, pair, frames (or unset)"; exit 2 ;; esac
source experiments/gpu/setup.sh
export XLA_FLAGS="--xla_gpu_experimental_enable_fusion_autotuner=false"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee $OUT/gpu.txt
F() { grep -v -i -E "warp|^WARNING|absl|^\s*$"; }
TOTAL=${TOTAL:-585}
left() { [ $SECONDS -lt $((TOTAL - $1)) ]; }
mkdir -p runs/g16
bench_train() {  # LIMIT_S ARGS...: one `bench train` of SSD-Mamba2 if LIMIT_S + 10 s are left
  local limit=$1; shift
  left $((limit + 10)) && timeout $limit python3 -m mjx_quad.bench train --backbones ssd_mamba2 "$@" 2>&1 | F | grep train/ | grep -v '^{'
}
quick_bench() { bench_train 100 --no-breakdown "$@"; }  # the headline figure only
BT() { quick_bench --out $OUT/bench.jsonl "$@"; }
BEST="model.shared_trunk=True model.compute_dtype=bfloat16"
FAST="$BEST ppo.num_envs=4096 ppo.unroll_length=4"  # the same 16,384 samples per iteration
if [ "${SKIP_BENCH:-0}" != 1 ] && [ ! -f runs/g16/$MODE.done ]; then
 case $MODE in
 levers)
  # The fastest configuration with its time breakdown (physics / depth / rollout networks / update),
  # before and after the parallel dart throwing (scenes.poisson_disc), in the same call: "before" is
  # the package of the commit before it, carried as runs/base_src (git archive 297a7ba mjx_quad
  # assets), run from inside that folder so its mjx_quad is the one imported. Then 4,096 envs x 4
  # steps (the same 16,384 samples; physics runs better at the larger batch).
  # LEVERS_FAST=1 (a call on a short budget): the headline figures only, no breakdown (~100 s each).
  if [ "${LEVERS_FAST:-0}" = 1 ]; then BB() { quick_bench "$@"; }
  else BB() { bench_train 190 "$@"; }  # with the breakdown
  fi
  out=$(realpath $OUT); [ -d runs/base_src/mjx_quad ] && (cd runs/base_src && BB --out $out/bench_before_poisson.jsonl $BEST)
  BB --out $OUT/bench.jsonl $BEST
  BT $FAST
  cat $OUT/bench_before_poisson.jsonl $OUT/bench.jsonl 2>/dev/null | python3 -c "
import json, sys
for line in sys.stdin:
    r = json.loads(line); b = r.get('breakdown_s_per_iteration') or {}
    print(r['name'], r.get('overrides'), round(r['figure']), {k: round(1000 * v, 1) for k, v in b.items()})"
  ;;
 pair)
  # 4,096 x 4 first: it is the figure the 100k target needs; 2,048 x 8 follows if time is left.
  BT $FAST
  BT $BEST
  ;;
 frames)
  # Experiment 3's cost: the paper setting (fused) with 4, 8 and 16 stacked depth frames, in one
  # call so the three compare (~80 s each: TOTAL=330).
  for frames in 4 8 16; do BT model.fused_actor_critic=True env.depth.frames=$frames; done
  ;;
 bench)
  BT model.fused_actor_critic=True
  BT model.shared_trunk=True
  BT $BEST
  BT model.shared_trunk=True train.num_seeds=4
  ;;
 esac
 touch runs/g16/$MODE.done
fi
T="train.log_every=16 train.checkpoint_every=256 train.iterations_per_call=12"
finished() { python3 -c "import json,sys; s=json.load(open('$1/summary.json')); sys.exit(0 if s['env_steps'] >= s['config']['ppo']['total_env_steps'] else 1)" 2>/dev/null; }
# EVAL="thin rugged sphere flat" (opt-in; default none): each finished run is evaluated here, where
# its checkpoint is, on each named scene not yet done while 60 s are left (30-50 s a scene on an
# H200; 64 episodes on thin, 32 elsewhere). The JSONs come back as one file, $OUT/eval_NAME.tar.gz,
# since a call returns at most 8 files: with BENCH, two runs per call fill them. A later call on
# the warm machine goes on with the scenes left. GPU and CPU evaluations of one policy agree on
# flat but differed by up to ~2.5 standard errors on thin (experiments/results/thin_training_24m,
# session 33): compare runs within one backend.
eval_finished() {  # NAME
  local dir=runs/g16/$1 scene episodes
  for scene in ${EVAL:-}; do
    [ -f $dir/eval_${scene}_gpu.json ] && continue
    left 60 || break
    episodes=32; [ $scene = thin ] && episodes=64
    timeout $((TOTAL - SECONDS - 10)) python3 -m mjx_quad.evaluate --checkpoint $dir --env $scene --episodes $episodes \
      --json $dir/eval_${scene}_gpu.json 2>&1 | F | grep -E "Distance|rror"
  done
  local done_=$(cd $dir && ls eval_*_gpu.json 2>/dev/null)
  [ -n "$done_" ] && tar -czf $OUT/eval_$1.tar.gz -C $dir $done_
  return 0
}
export_run() {  # [--actor-only] RUN OUT.tar.gz: `checkpoint export`, its last line shown, its exit status kept
  python3 -m mjx_quad.checkpoint export "$@" > /tmp/export.log 2>&1; local rc=$?
  F < /tmp/export.log | tail -1; return $rc
}
queue() {  # NAME ARGS...
  local name=$1; shift; local dir=runs/g16/$name
  [ ! -d $dir ] && [ -d runs/carry/$name/checkpoints ] && cp -r runs/carry/$name $dir
  finished $dir && { eval_finished $name; return 0; }
  left 200 || return 1
  local limit=$((TOTAL - SECONDS - 90))  # leave compile (~60 s) and export (~25 s)
  if [ -d $dir/checkpoints ]; then
    timeout $((limit + 80)) python3 -m mjx_quad.train --run-dir $dir --resume --time-limit $limit 2>&1 | F | tee -a $OUT/train_$name.log | grep -E "resumed|compiled|done|limit|rror"
  else
    timeout $((limit + 80)) python3 -m mjx_quad.train --env thin --run-dir $dir --time-limit $limit $T "$@" 2>&1 | F | tee -a $OUT/train_$name.log | grep -E "compiled|done|limit|rror"
  fi
  # A finished run goes back as its actor only (~2.3 MB: it is evaluated, never resumed from an
  # export, which with its learner does not fit the carry limit; a warm machine still holds the
  # whole run), written here, so it restores from a GPU's topology as the tests' fixture does. An
  # unfinished one goes back whole (~12.5 MB), with its learner, as does a finished one whose
  # actor-only export failed, so that a finished run never comes back empty.
  finished $dir && export_run --actor-only $dir $OUT/${name}_policy.tar.gz || export_run $dir $OUT/$name.tar.gz
  finished $dir && { eval_finished $name; return 0; }
}
# QUEUE picks the runs. The default is the unfinished ones: shared, transformer and bf16 finished
# in sessions 11 and 29, fast, tvision and mvision in session 32, seeds_bf16 and nowalls in session
# 33, paper_s1, paper_s2 and frames8 in session 47, frames16 and frames8_s1 in session 48,
# frames8_s2 and emptystart in session 50, and on
# a fresh machine with nothing carried, naming them would retrain them. Each left fits one call
# (frames16, ~513 s of training on an H100, fitted one on an H200: 456 s).
for name in ${QUEUE:-transformer_s2 emptystart_s1}; do
  case $name in
    shared) queue shared --model ssd_mamba2 model.shared_trunk=True || break ;;
    transformer) queue transformer --model transformer model.fused_actor_critic=True || break ;;
    bf16) queue bf16 --model ssd_mamba2 $BEST || break ;;
    fast) queue fast --model ssd_mamba2 $FAST || break ;;
    tvision) queue tvision --model transformer_vision model.fused_actor_critic=True || break ;;
    mvision) queue mvision --model mamba2_vision model.fused_actor_critic=True || break ;;
    # Seeds 1-2 beside the seed-0 runs already done (3 per setting), for the shared trunk vs two
    # networks question. A run must finish within one session, since an export with its learner
    # is too big to carry to a fresh machine (done: seeds_bf16, session 33). The paper setting's
    # seeds run one per program: config.validate refuses vmapped seeds of the fused pair (they
    # crash XLA:CPU), one seed fused is the faster loop, and each fits one call.
    # tests/test_gpu_queue.py resolves every entry's arguments, so none can spend a call on a refusal.
    seeds_bf16) queue seeds_bf16 --model ssd_mamba2 $BEST --seed 1 --num-seeds 2 || break ;;
    paper_s1) queue paper_s1 --model ssd_mamba2 model.fused_actor_critic=True --seed 1 || break ;;
    paper_s2) queue paper_s2 --model ssd_mamba2 model.fused_actor_critic=True --seed 2 || break ;;
    # Experiment 3's longer stacks, one seed each beside the 4-frame seed 0 (evaluate on thin,
    # rugged and sphere: EVAL="thin rugged sphere").
    frames8) queue frames8 --model ssd_mamba2 model.fused_actor_critic=True --frames 8 || break ;;
    frames16) queue frames16 --model ssd_mamba2 model.fused_actor_critic=True --frames 16 || break ;;
    # Seeds 1-2 at 8 frames (session 47: seed 0 walked 20.1 m on thin against 13.3 +/- 1.8 m for
    # the three 4-frame seeds; one seed cannot show it).
    frames8_s1) queue frames8_s1 --model ssd_mamba2 model.fused_actor_critic=True --frames 8 --seed 1 || break ;;
    frames8_s2) queue frames8_s2 --model ssd_mamba2 model.fused_actor_critic=True --frames 8 --seed 2 || break ;;
    # `thin` without its side walls: on `flat` the thin-trained SSD-Mamba2 policies stop or walk
    # backwards, and put the walls back and they walk forward (session 32). Does a policy trained
    # without them walk forward by itself, and still as far on `thin`?
    nowalls) queue nowalls --model ssd_mamba2 model.fused_actor_critic=True env.scene.wall_y=0.0 || break ;;
    # The second remedy (session 33: trained without walls, it walks forward on flat but only 8.4 m
    # on thin): keep the walls, start the curriculum with no pillars (the default starts at 0.2).
    emptystart) queue emptystart --model ssd_mamba2 model.fused_actor_critic=True env.curriculum.start_density=0.0 || break ;;
    # Seeds 1-2 of the Transformer Proprio-Vision baseline (fused, as its seed 0): its one seed
    # leads every SSD-Mamba2 seed in training (18.3 m over the last 3 M steps against 10.8-13.8 m),
    # experiment 1's headline comparison, and one seed cannot rank the two (~6 min each on an H200).
    transformer_s1) queue transformer_s1 --model transformer model.fused_actor_critic=True --seed 1 || break ;;
    transformer_s2) queue transformer_s2 --model transformer model.fused_actor_critic=True --seed 2 || break ;;
    # Seed 1 of the curriculum from empty layouts (session 50: seed 0 walked 19 m on thin's first
    # layout set, the paper setting's seed 0 15.5 m).
    emptystart_s1) queue emptystart_s1 --model ssd_mamba2 model.fused_actor_critic=True env.curriculum.start_density=0.0 --seed 1 || break ;;
    none) ;;
    *) echo "error: unknown QUEUE entry '$name'; valid: shared, transformer, bf16, fast, tvision, mvision, seeds_bf16, nowalls, paper_s1, paper_s2, frames8, frames16, frames8_s1, frames8_s2, emptystart, transformer_s1, transformer_s2, emptystart_s1, none"; break ;;
  esac
done
ls -la $OUT; echo "elapsed ${SECONDS}s"
