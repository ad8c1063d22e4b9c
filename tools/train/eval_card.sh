#!/usr/bin/env bash
# The evaluation tables of a model card: Occ-10 %, Occ-L and forecast (observe 24) at noise 0,
# 3 and 5 on the validation split, with synthetic scenes (walls, boxes and the room scans placed
# around the motion), and the scene ablation on windows near obstacles.
#
#   tools/train/eval_card.sh WEIGHTS OUT [DATA]      (SAMPLES=10 samples per window by default)
set -euo pipefail
weights=$1; out=$2; data=${3:-../shared/data}
bin=${HUMANFLOW_BIN:-target/release/humanflow}
rooms=(--room "$data/scenes/room_scan1.pcd" --room "$data/scenes/room_scan2.pcd")
samples=${SAMPLES:-10}
mkdir -p "$out"
for protocol in occ-10 occ-l forecast; do
  for noise in 0 3 5; do
    "$bin" eval --data "$data" --split weights/splits/bandai.json --protocol "$protocol" --noise "$noise" \
      --observed 24 --weights "$weights" --samples "$samples" --scenes synthetic "${rooms[@]}" --out "$out" \
      | tee -a "$out/tables.log"
  done
done
# Scene ablation: the same model with the scene and with the grid unknown, on windows whose scene
# comes within 0.5 m of the motion.
"$bin" eval --data "$data" --split weights/splits/bandai.json --protocol forecast --noise 3 --observed 24 \
  --weights "$weights" --samples "$samples" --scenes synthetic "${rooms[@]}" --near-obstacles 0.5 --scene-ablation \
  --stride 24 --out "$out" | tee -a "$out/tables.log"
