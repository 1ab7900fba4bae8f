#!/usr/bin/env bash
# Every seed-pooled table and figure of this folder, remade from the saved evaluations
# (RUN/eval_*.json) and training metrics (RUN/metrics.jsonl.gz); no training, no evaluation.
#   bash experiments/results/thin_training_24m/regenerate.sh   (from any folder; it runs at the repository root)
# Each seed pool is named once here. A pool's runs must be one setting and evaluated alike
# (experiments/common.seed_groups checks that), so a pool joins a table only where all its runs
# have that table's evaluations: the one-layout-set tables of thin, rugged, sphere and flat are the
# only ones the two-seed shared-trunk program was evaluated on.
set -euo pipefail
cd "$(dirname "$0")/../../.."
PY=${PY:-.venv/bin/python}
[ -x "$PY" ] || PY=python3
DIR=experiments/results/thin_training_24m

SSD="--pool ssd_mamba2_9_seeds=ssd_mamba2,ssd_mamba2_seed1,ssd_mamba2_seed2,ssd_mamba2_seed3,ssd_mamba2_seed4,ssd_mamba2_seed5,ssd_mamba2_seed6,ssd_mamba2_seed7,ssd_mamba2_seed8"
FRAMES8="--pool ssd_mamba2_frames8_3_seeds=ssd_mamba2_frames8,ssd_mamba2_frames8_seed1,ssd_mamba2_frames8_seed2"
TRANSFORMER="--pool transformer_6_seeds=transformer,transformer_seed1,transformer_seed2,transformer_seed3,transformer_seed4,transformer_seed5"
EMPTY="--pool ssd_mamba2_emptystart_2_seeds=ssd_mamba2_emptystart,ssd_mamba2_emptystart_seed1"  # thin, rugged, sphere, flat, no walls only
BF16="--pool ssd_mamba2_shared_bf16_3_seeds=ssd_mamba2_shared_bf16,ssd_mamba2_shared_bf16_seeds1-2"
PROPRIO="--pool proprio_only_3_seeds=proprio_only,proprio_only_seed1,proprio_only_seed2"  # the blind control
POOLS="$FRAMES8 $TRANSFORMER"  # after $SSD (and $BF16 where it fits), in this order
# Welch's t tests over seed means (TABLE_compare.md): SSD-Mamba2 against the Transformer
# (experiment 1) and against 8 depth frames (experiment 3).
label() { local spec=${1#--pool }; echo "${spec%%=*}"; }
members() { local spec=${1#--pool }; echo "${spec#*=}"; }
against() { echo "--compare $(label "$1"),$(label "$2") --compare $(label "$1"),$(label "$3")"; }  # SSD TRANSFORMER FRAMES8
COMPARE=$(against "$SSD" "$TRANSFORMER" "$FRAMES8")
as_group() { echo "--group $(label "$1")=$(members "$1")"; }  # a pool as paired_change.py's --group

three() { echo "$1+$1_layouts1+$1_layouts2"; }  # one policy's episodes over the three layout sets
table() { "$PY" experiments/results_table.py "$DIR" "$@" > /dev/null; echo "  ${*:1:2}"; }

echo "64-episode tables (one layout set):"
table --eval thin_cpu,thin --name thin_cpu --plot $SSD $BF16 $POOLS $EMPTY $PROPRIO
for scene in rugged sphere flat; do table --eval ${scene}_cpu --plot $SSD $BF16 $POOLS $EMPTY $PROPRIO; done
table --eval flat_walls_cpu --plot $SSD $POOLS $PROPRIO
table --eval moving_cpu --plot $SSD $POOLS $PROPRIO $COMPARE
table --eval thin_dr_cpu --plot $SSD $POOLS $PROPRIO $COMPARE
table --eval thin_no_walls_cpu --plot $SSD $POOLS $EMPTY $PROPRIO $COMPARE  # the walls probe: the empty-start seeds have it

echo "three layout sets pooled:"
for eval in thin_cpu rugged_cpu sphere_cpu; do
  table --eval "$(three $eval)" --name ${eval}_3_layouts --plot $SSD $POOLS $EMPTY $PROPRIO $COMPARE
done
table --eval "$(three moving_cpu)" --name moving_cpu_3_layouts --plot $SSD $POOLS $PROPRIO $COMPARE
for eval in thin_dr_cpu thin_lat_cpu rugged_dr_cpu; do
  table --eval "$(three $eval)" --name ${eval}_3_layouts --plot $SSD $POOLS $PROPRIO $COMPARE
done
for eval in rugged_lat_cpu sphere_lat_cpu; do table --eval "$(three $eval)" --name ${eval}_3_layouts $SSD $POOLS $PROPRIO $COMPARE; done

echo "nominal against latency, per run:"
for scene in thin rugged sphere; do
  plot=""; [ $scene = thin ] && plot=--plot
  "$PY" experiments/factor_probe.py "$DIR" --name ${scene}_latency_vs_nominal_cpu $plot \
    --condition "nominal=$(three ${scene}_cpu)" --condition "latency=$(three ${scene}_lat_cpu)" > /dev/null
  echo "  ${scene}_latency_vs_nominal_cpu"
done

echo "latency (lat) and full randomisation (dr) against nominal, per group (one-sample t test of the change):"
change() {  # NAME FROM TO: the per-run change from one evaluation (three layout sets) to another
  "$PY" experiments/paired_change.py "$DIR" --name $1_change_cpu --plot --from "$(three $2)" --to "$(three $3)" \
    $(as_group "$SSD") $(as_group "$TRANSFORMER") $(as_group "$FRAMES8") \
    --group "all_three_groups=$(members "$SSD"),$(members "$TRANSFORMER"),$(members "$FRAMES8")" \
    $(as_group "$PROPRIO") > /dev/null  # the blind control last, outside the seeing pool
  echo "  $1_change_cpu (.md, .csv, .png)"
}
change thin_lat thin_cpu thin_lat_cpu
change thin_dr thin_cpu thin_dr_cpu
change thin_lat_to_dr thin_lat_cpu thin_dr_cpu  # what the factors other than latency do
change sphere_lat sphere_cpu sphere_lat_cpu
change rugged_lat rugged_cpu rugged_lat_cpu
change rugged_dr_per_group rugged_cpu rugged_dr_cpu  # per run: rugged_dr_change_cpu below
change rugged_lat_to_dr rugged_lat_cpu rugged_dr_cpu

echo "nominal against full randomisation on rugged, per run:"
"$PY" experiments/factor_probe.py "$DIR" --name rugged_dr_change_cpu --plot \
  --condition "nominal=$(three rugged_cpu)" --condition "all=$(three rugged_dr_cpu)" > /dev/null
echo "  rugged_dr_change_cpu"

echo "the walls probe, per run and group (one-sample t test of the change):"
"$PY" experiments/paired_change.py "$DIR" --name thin_no_walls_change_cpu --plot --from thin_cpu --to thin_no_walls_cpu \
  $(as_group "$SSD") $(as_group "$TRANSFORMER") \
  --group "two_network_ssd_mamba2_with_walls=$(members "$SSD"),$(members "$FRAMES8"),ssd_mamba2_frames16,$(members "$EMPTY")" \
  $(as_group "$PROPRIO") > /dev/null
echo "  thin_no_walls_change_cpu"

echo "learning curves and steps to threshold:"
"$PY" experiments/sample_efficiency.py --runs "$DIR" --out "$DIR" $SSD $BF16 $POOLS $EMPTY $PROPRIO > /dev/null
echo "  {return,distance,collisions}_vs_steps.png, steps_to_threshold.md"
