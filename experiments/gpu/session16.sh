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
#       frames8      the paper setting (fused) with 8 stacked depth frames (experiment 3, seed 0)
#       frames16     the same with 16 frames
#       emptystart   the paper setting (fused) with the curriculum starting from empty layouts
#                    (env.curriculum.start_density=0; the walls probe's second remedy)
#       SETTING_sN   seed N (1-9) of a seeded setting, one seed per call (see seeded below):
#                    paper, transformer, tvision, mvision, proprio, frames8, frames16, emptystart,
#                    e.g. paper_s4 or transformer_s3: the seeds experiments 1 and 3 pool
#  BENCH=levers replaces step 1: the fastest configuration with its time breakdown before and after
#     the parallel dart throwing, then 4,096 envs x 4 steps, once per machine (runs/g16/levers.done);
#     carry runs/base_src too (see below).
#  BENCH=frames replaces step 1: the fused paper setting at 4, 8 and 16 stacked depth frames,
#     headline figures only (~260 s), once per machine (runs/g16/frames.done): experiment 3's cost.
#  BENCH=pair replaces step 1: the fastest configuration at 4,096 x 4 and at 2,048 x 8, headline
#     figures only (~200 s), once per machine (runs/g16/pair.done): the 100k target on this card.
#     Every run is exported when its call ends: $OUT/NAME.tar.gz while unfinished, $OUT/NAME_policy.tar.gz (actor only) once finished.
#   run: SKIP_BENCH=1 QUEUE="transformer_s6 paper_s9" EVAL=thin TOTAL=585 bash
#        experiments/gpu/session16.sh, then again on the warm machine (one run per call)
#   short budget: BENCH=pair QUEUE=none TOTAL=260 (4,096 x 4 and 2,048 x 8 only; TOTAL=170: 4,096 x 4)
#   experiment 3's cost: BENCH=frames QUEUE=none TOTAL=330 (done in session 46, one H100)
#   (levers, done in session 29: BENCH=levers LEVERS_FAST=1 QUEUE=none TOTAL=330, before / after / 4,096 x 4)
#   EVAL="thin rugged sphere flat": evaluate each finished run on these scenes too (see eval_finished)
#   carry: [".whl"] (plus "runs/base_src" for BENCH=levers, "runs/carry" to resume an exported run)
MODE=${BENCH:-bench}  # the step-1 benches; each runs once per machine (runs/g16/MODE.done)
case $MODE in bench|levers|pair|frames) ;; *) echo "error: unknown BENCH '$BENCH'; valid: levers, pair, frames (or unset)"; exit 2 ;; esac
BEST="model.shared_trunk=True model.compute_dtype=bfloat16"
FAST="$BEST ppo.num_envs=4096 ppo.unroll_length=4"  # the same 16,384 samples per iteration
# Seeds 1-9 of a setting, queued as SETTING_sN (paper_s3, transformer_s4, frames8_s5, ...): every
# argument but --seed, as that setting's seed 0 was trained, so that experiments/common pools them
# (only train.* and model.fused_actor_critic may differ within a pool). One seed per program:
# config.validate refuses vmapped seeds of the fused pair (they crash XLA:CPU), and one fused seed
# is the faster loop. Each fits one call (~400-460 s of training on an H100), proprio ~3 a call.
#   paper        SSD-Mamba2 Proprio-Vision, two networks (the paper setting; seeds 1-8 done in sessions 47-60)
#   transformer  Transformer Proprio-Vision (seeds 1-5 done in sessions 51-60)
#   tvision / mvision / proprio   the Vision-Only and Proprio-Only baselines of experiment 1 (proprio seeds 1-2 done in 58, 60)
#   frames8 / frames16            experiment 3's longer stacks (frames8 seeds 1-2 done in 48, 50)
#   emptystart   the curriculum from empty layouts (seed 1 done in session 52)
SEEDED="paper, transformer, tvision, mvision, proprio, frames8, frames16, emptystart"
seeded() {  # SETTING: its train arguments without the seed
  case $1 in
    paper) echo "--model ssd_mamba2 model.fused_actor_critic=True" ;;
    transformer) echo "--model transformer model.fused_actor_critic=True" ;;
    tvision) echo "--model transformer_vision model.fused_actor_critic=True" ;;
    mvision) echo "--model mamba2_vision model.fused_actor_critic=True" ;;
    proprio) echo "--model proprio_only model.fused_actor_critic=True" ;;
    frames8) echo "--model ssd_mamba2 model.fused_actor_critic=True --frames 8" ;;
    frames16) echo "--model ssd_mamba2 model.fused_actor_critic=True --frames 16" ;;
    emptystart) echo "--model ssd_mamba2 model.fused_actor_critic=True env.curriculum.start_density=0.0" ;;
    *) return 1 ;;
  esac
}
ENTRIES="shared bf16 fast seeds_bf16 nowalls transformer tvision mvision frames8 frames16 emptystart"
entry_args() {  # NAME: the train arguments of QUEUE entry NAME (none for none); one error line if unknown
  case $1 in
    shared) echo "--model ssd_mamba2 model.shared_trunk=True" ;;
    bf16) echo "--model ssd_mamba2 $BEST" ;;
    fast) echo "--model ssd_mamba2 $FAST" ;;
    # Seeds 1-2 of the shared trunk + bf16 in one program, beside bf16's seed 0 (done in session
    # 33): a run must finish within one session, since an export with its learner is too big to
    # carry to a fresh machine.
    seeds_bf16) echo "--model ssd_mamba2 $BEST --seed 1 --num-seeds 2" ;;
    # `thin` without its side walls: on `flat` the thin-trained SSD-Mamba2 policies stop or walk
    # backwards, and put the walls back and they walk forward (session 32). Does a policy trained
    # without them walk forward by itself, and still as far on `thin`?
    nowalls) echo "--model ssd_mamba2 model.fused_actor_critic=True env.scene.wall_y=0.0" ;;
    transformer|tvision|mvision|frames8|frames16|emptystart) seeded $1 ;;  # a seeded setting's seed 0
    *_s[1-9]) seeded ${1%_s[1-9]} > /dev/null || { echo "error: unknown QUEUE entry '$1': '${1%_s[1-9]}' is not a seeded setting; SETTING_s1 to SETTING_s9 for SETTING in $SEEDED" >&2; return 1; }
      echo "$(seeded ${1%_s[1-9]}) --seed ${1##*_s}" ;;
    none) ;;
    *) echo "error: unknown QUEUE entry '$1'; valid: ${ENTRIES// /, }, none, or SETTING_s1 to SETTING_s9 for SETTING in $SEEDED" >&2; return 1 ;;
  esac
}
# QUEUE picks the runs. The default is the next unfinished seeds; `calls.md` lists what each
# session finished. On a fresh machine with nothing carried, naming a finished run retrains it.
QUEUE=${QUEUE:-transformer_s6 paper_s9}
# DRY_RUN=1: print "NAME: ARGS" for each QUEUE entry and stop, before any setup; DRY_RUN=list: the
# names of every entry there is (each seeded setting's seeds 1-9 included).
if [ "${DRY_RUN:-0}" = list ]; then
  echo $ENTRIES; for setting in ${SEEDED//,/}; do for n in 1 2 3 4 5 6 7 8 9; do echo ${setting}_s$n; done; done; exit 0
fi
for name in $QUEUE; do entry_args $name > /dev/null || exit 2; done  # every entry known before any setup
[ "${DRY_RUN:-0}" = 1 ] && { for name in $QUEUE; do echo "$name: $(entry_args $name)"; done; exit 0; }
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
for name in $QUEUE; do
  args=$(entry_args $name) || break
  [ $name = none ] || queue $name $args || break
done
ls -la $OUT; echo "elapsed ${SECONDS}s"
