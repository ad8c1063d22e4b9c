#!/usr/bin/env bash
# What each augmentation of the any-body recipe buys (issue 33): one short fine-tune per arm,
# every arm from the same seed file with the same budget, then the same tables.
#   none    the training clips as they are (the paper's corruption only): the fine-tune alone;
#   body    a random body in 75 % of the copies (--p-body 0.75);
#   mirror  mirror images in 50 % (--p-mirror 0.5);
#   speed   other speeds in 50 % (--p-speed 0.5);
#   all     the three together (--augment, the shipped recipe's material).
# Each arm's material comes from the held-out-style split (weights/splits/bandai-youthful.json,
# so the style set still measures it) with the seed's mean pose. The arms train only the
# diffusion stage (E_B, the denoiser and D, E_S frozen) from the seed's weights, on the seed's
# autoencoder; the shipped file also fine-tuned the autoencoder first. Resumable: rerun it
# after a stop and each arm goes on from its checkpoint; finished tables are kept.
#
#   tools/train/ablate_any_body.sh SEED.safetensors.gz WORK [DATA]
#   (ARMS="none body mirror speed all", STEPS=1000 per arm, LR=3e-4, SAMPLES=5; writes
#   WORK/ARM/model.safetensors and WORK/eval/ARM/{split,style,bodies}; then
#   python3 tools/train/summarize_generalization.py WORK/eval/ARM ... prints the tables)
set -euo pipefail
seed=$1; work=$2; data=${3:-../shared/data}
bin=${HUMANFLOW_BIN:-target/release/humanflow}
steps=${STEPS:-1000}
lr=${LR:-3e-4}
rooms=(--room "$data/scenes/room_scan1.pcd" --room "$data/scenes/room_scan2.pcd")
mkdir -p "$work"
# The seed's run folders (its autoencoder and diffusion checkpoints), once.
if [ ! -e "$work/seed/diffusion.pt" ]; then
  mkdir -p "$work/seed"
  python3 - "$seed" "$work/seed" <<'PY'
import gzip, json, os, sys, tempfile
sys.path.insert(0, os.path.join("tools", "train"))
from safetensors import safe_open
import train
seed, run = sys.argv[1:]
raw = gzip.open(seed).read() if seed.endswith(".gz") else open(seed, "rb").read()
tmp = tempfile.NamedTemporaryFile(suffix=".safetensors", delete=False); tmp.write(raw); tmp.close()
with safe_open(tmp.name, "pt") as f:
    cfg = json.loads(f.metadata()["config"])
json.dump(cfg, open(os.path.join(run, "config.json"), "w"), indent=1)
train.seed_run_from_export(tmp.name, run, cfg)
PY
fi
if [ ! -e "$work/val-bodies/.done" ]; then
  "$bin" make-train-data --data "$data" --split weights/splits/bandai.json --part val --p-body 1 --stride 4 \
    --variants 2 --seed 7 "${rooms[@]}" --weights "$seed" -o "$work/val-bodies"
  touch "$work/val-bodies/.done"
fi
for arm in ${ARMS:-none body mirror speed all}; do
  case $arm in
    none) aug=() ;;
    body) aug=(--p-body 0.75) ;;
    mirror) aug=(--p-mirror 0.5) ;;
    speed) aug=(--p-speed 0.5) ;;
    all) aug=(--augment) ;;
    *) echo "unknown arm $arm (none, body, mirror, speed or all)" >&2; exit 2 ;;
  esac
  echo "== arm $arm: ${aug[*]:-no augmentation}"
  if [ ! -e "$work/$arm/data/.done" ]; then
    "$bin" make-train-data --data "$data" --split weights/splits/bandai-youthful.json "${aug[@]}" --stride 4 \
      --variants 4 "${rooms[@]}" --weights "$seed" -o "$work/$arm/data"
    touch "$work/$arm/data/.done"
  fi
  run="$work/$arm/diffusion"
  mkdir -p "$run"
  [ -e "$run/config.json" ] || cp "$work/seed/config.json" "$run/config.json"
  [ -e "$run/ae.pt" ] || cp "$work/seed/ae.pt" "$run/ae.pt"
  python3 tools/train/train.py --stage diffusion --data "$work/$arm/data" --val-data "$work/val-bodies" \
    --run "$run" --init-diffusion-from "$work/seed/diffusion.pt" --train-decoder --scene-batch 16 \
    --freeze scene_encoder --steps "$steps" --lr "$lr" --warmup 100 --lambda-acc 10 --strength-floor 1 \
    --ckpt-minutes 4 --val-every 500 --export "$work/$arm/model.safetensors"
  for set in split style bodies; do
    for table in occ-10 occ-l; do
      done_file="$work/eval/$arm/$set-$table.done"
      [ -e "$done_file" ] && continue
      SETS=$set TABLES="$table:3" SAMPLES=${SAMPLES:-5} \
        bash tools/train/eval_generalization.sh "$work/$arm/model.safetensors" "$work/eval/$arm" "$data"
      touch "$done_file"
    done
  done
done
