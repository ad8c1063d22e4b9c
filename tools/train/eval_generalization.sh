#!/usr/bin/env bash
# The generalization tables of a motion model's card, beside the baselines: Occ-10 % and Occ-L
# at noise 0 and 3 and the forecast (observe 24) at noise 3, on three validation sets:
#   split   the validation split (weights/splits/bandai.json);
#   style   a style held out of training (weights/splits/bandai-youthful.json: every youthful clip);
#   bodies  the validation split on random bodies of other proportions (`eval --bodies 1`: hips
#           10–16 cm from the pelvis, bone groups ×0.8–1.25, statures 1.5–1.95 m).
# Scenes as in the card (walls, boxes and the room scans placed around the motion).
#
#   tools/train/eval_generalization.sh WEIGHTS OUT [DATA]
#   (SAMPLES=5 samples per window by default; SETS="split style bodies" picks the sets,
#   TABLES="occ-10:0 occ-l:0 occ-10:3 occ-l:3 forecast:3" the tables, and EVAL_ARGS adds
#   arguments to every eval, e.g. "--follow-ablation" or "--follow-prior 0.03")
set -euo pipefail
weights=$1; out=$2; data=${3:-../shared/data}
bin=${HUMANFLOW_BIN:-target/release/humanflow}
rooms=(--room "$data/scenes/room_scan1.pcd" --room "$data/scenes/room_scan2.pcd")
samples=${SAMPLES:-5}
mkdir -p "$out"
for set in ${SETS:-split style bodies}; do
  case $set in
    split) extra=(--split weights/splits/bandai.json) ;;
    style) extra=(--split weights/splits/bandai-youthful.json) ;;
    bodies) extra=(--split weights/splits/bandai.json --bodies 1) ;;
    *) echo "unknown set $set (split, style or bodies)" >&2; exit 2 ;;
  esac
  for run in ${TABLES:-occ-10:0 occ-l:0 occ-10:3 occ-l:3 forecast:3}; do
    set -- ${run/:/ }
    # shellcheck disable=SC2086
    "$bin" eval ${EVAL_ARGS:-} --data "$data" "${extra[@]}" --protocol "$1" --noise "$2" --observed 24 \
      --weights "$weights" --samples "$samples" --scenes synthetic "${rooms[@]}" --out "$out/$set" \
      | tee -a "$out/$set.log"
  done
done
