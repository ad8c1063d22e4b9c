#!/usr/bin/env bash
# The shipped file of a finetune_any_body.sh run: the diffusion run's model.pt exported as f16
# with a training record that names the seed file it was fine-tuned from (its SHA-256 and its
# own record's stages) and this recipe, a golden file, `humanflow verify` on both, then gzip.
#
#   tools/train/export_any_body.sh SEED.safetensors.gz WORK OUT_DIR
#   (writes OUT_DIR/humanflow-default.safetensors.gz and OUT_DIR/golden.safetensors;
#   FOLLOW_PRIOR=M writes the model's own following, motion.follow, chosen on validation with
#   `humanflow eval --follow-prior A,B,...`, and FOLLOW_HOW says how, for the record)
set -euo pipefail
seed=$1; work=$2; out=$3
bin=${HUMANFLOW_BIN:-target/release/humanflow}
mkdir -p "$out"
record=$(python3 - "$seed" "$work" <<'PY'
import gzip, hashlib, json, os, sys, tempfile
import torch
from safetensors import safe_open
seed, work = sys.argv[1:]
raw = gzip.open(seed).read() if seed.endswith(".gz") else open(seed, "rb").read()
tmp = tempfile.NamedTemporaryFile(suffix=".safetensors", delete=False); tmp.write(raw); tmp.close()
with safe_open(tmp.name, "pt") as f:
    seed_record = json.loads(f.metadata().get("training", "null") or "null")
os.unlink(tmp.name)
stages = {}
for st in ("ae", "diffusion"):
    ck = torch.load(os.path.join(work, st, f"{st}.pt"), map_location="cpu", weights_only=True)
    stages[st] = {"steps": ck["step"], "minutes": round(ck.get("elapsed", 0) / 60, 1), "args": ck.get("args")}
# The diffusion run's norm (what --resume-from-export needs).
ck = torch.load(os.path.join(work, "diffusion", "diffusion.pt"), map_location="cpu", weights_only=True)
norm = {k: [float(x) for x in v.reshape(-1)] for k, v in ck["norm"].items()}
follow = os.environ.get("FOLLOW_PRIOR")
print(json.dumps({
    "trainer": "tools/train/train.py",
    **({"follow": {"prior": float(follow), "chosen": os.environ.get("FOLLOW_HOW", "")}} if follow else {}),
    "recipe": "tools/train/finetune_any_body.sh (augmented material: other bodies, mirror images, speeds)",
    "stages": stages,
    "data": [os.path.abspath(os.path.join(work, "train-data"))],
    "fine_tuned_from": {
        "file": os.path.basename(seed),
        "sha256_content": hashlib.sha256(raw).hexdigest(),
        "stages": {k: {"steps": v.get("steps"), "minutes": v.get("minutes")}
                   for k, v in (seed_record or {}).get("stages", {}).items()},
    },
    "norm": norm,
}))
PY
)
python3 tools/export.py "$work/diffusion/model.pt" -o "$out/humanflow-default.safetensors" --dtype f16 \
  --training "$record" --golden "$out/golden.safetensors" ${FOLLOW_PRIOR:+--follow-prior "$FOLLOW_PRIOR"}
"$bin" verify "$out/humanflow-default.safetensors" "$out/golden.safetensors"
gzip -9 -f "$out/humanflow-default.safetensors"
"$bin" verify "$out/humanflow-default.safetensors.gz" "$out/golden.safetensors"
ls -l "$out"
