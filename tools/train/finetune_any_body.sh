#!/usr/bin/env bash
# The default's "any body" fine-tune (issue 33), resumable: rerun it after a stop and each stage
# goes on from its checkpoint.
#   1. training material from the held-out-style split with the augmentations (random bodies,
#      mirror images, speeds; `make-train-data --augment`), the observations built with the seed
#      file's mean pose; validation material on other bodies (`--p-body 1`);
#   2. the autoencoder (E, D, their path modules) fine-tuned from the seed file on it;
#   3. the diffusion stage in a second run folder on that autoencoder, its E_B, E_S and denoiser
#      starting from the seed file's (`--init-diffusion-from`), E_S frozen (the scene encoder
#      does not see the body), exporting to OUT every checkpoint.
#
#   tools/train/finetune_any_body.sh SEED.safetensors.gz WORK OUT.safetensors [DATA]
#   (AE_STEPS, AE_LR, DIFF_STEPS, DIFF_MINUTES, DIFF_LR override the lengths and rates)
set -euo pipefail
seed=$1; work=$2; out=$3; data=${4:-../shared/data}
bin=${HUMANFLOW_BIN:-target/release/humanflow}
ae_steps=${AE_STEPS:-10000}         # the seed's autoencoder is at step 6,000
ae_lr=${AE_LR:-3e-3}
diff_steps=${DIFF_STEPS:-6000}
diff_lr=${DIFF_LR:-3e-4}
rooms=(--room "$data/scenes/room_scan1.pcd" --room "$data/scenes/room_scan2.pcd")
mkdir -p "$work/ae" "$work/diffusion"
"$bin" make-train-data --data "$data" --split weights/splits/bandai-youthful.json --augment --stride 2 \
  --variants 4 "${rooms[@]}" --weights "$seed" -o "$work/train-data"
"$bin" make-train-data --data "$data" --split weights/splits/bandai.json --part val --p-body 1 --stride 4 \
  --variants 2 --seed 7 "${rooms[@]}" --weights "$seed" -o "$work/val-bodies"
# Both run folders take the seed file's config (checked by --resume-from-export).
python3 - "$seed" "$work" <<'PY'
import gzip, json, os, sys, tempfile
from safetensors import safe_open
seed, work = sys.argv[1:]
raw = gzip.open(seed).read() if seed.endswith(".gz") else open(seed, "rb").read()
tmp = tempfile.NamedTemporaryFile(suffix=".safetensors", delete=False); tmp.write(raw); tmp.close()
with safe_open(tmp.name, "pt") as f:
    cfg = json.loads(f.metadata()["config"])
for run in ("ae", "diffusion"):
    p = os.path.join(work, run, "config.json")
    if not os.path.exists(p):
        json.dump(cfg, open(p, "w"), indent=1)
PY
python3 tools/train/train.py --stage ae --data "$work/train-data" --val-data "$work/val-bodies" \
  --run "$work/ae" --resume-from-export "$seed" --steps "$ae_steps" --lr "$ae_lr" --warmup 100 \
  --lambda-acc 10 --strength-floor 1 --ckpt-minutes 4 --val-every 250
if [ ! -e "$work/diffusion/ae.pt" ]; then cp "$work/ae/ae.pt" "$work/diffusion/ae.pt"; fi
python3 tools/train/train.py --stage diffusion --data "$work/train-data" --val-data "$work/val-bodies" \
  --run "$work/diffusion" --init-diffusion-from "$work/ae/diffusion.pt" --train-decoder --scene-batch 16 \
  --freeze scene_encoder --steps "$diff_steps" --lr "$diff_lr" --warmup 100 --lambda-acc 10 \
  --strength-floor 1 --ckpt-minutes 4 --val-every 500 --export "$out" ${DIFF_MINUTES:+--max-minutes "$DIFF_MINUTES"}
