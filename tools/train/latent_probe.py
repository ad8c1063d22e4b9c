"""Where a weights file loses accuracy: the autoencoder or the rest. For each engine file, on the
`target` windows of `humanflow make-train-data` shards, prints the mean joint error (mm) of
D(E(x)) (the autoencoder's round trip, the floor every sample of the sampler lives on) and of
D(E_B(obs)) (the noisy encoder's latent decoded, before any denoising), over all frames and over
the observed frames only.

    python tools/train/latent_probe.py --data SHARDS FILE.safetensors[.gz] [FILE ...] [--limit N]

A file that tracks worse than another while its D(E(x)) is as good has lost it in E_B or the
denoiser; one whose D(E(x)) is worse has lost it in the autoencoder. Nothing is written.
"""
import argparse
import json
import os
import sys

import torch

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, os.path.dirname(__file__))
from humanflow_ref.model import HumanFlow  # noqa: E402
import train as T  # noqa: E402


def load_engine_file(path):
    """The trainer's model and normalisation from an engine file with a training record."""
    meta, sd = T.read_engine_file(path)
    rec = json.loads(meta.get("training", "null") or "null")
    if not rec or "norm" not in rec:
        raise SystemExit(f"{path}: no training record with normalisation statistics")
    cfg = json.loads(meta["config"])
    norm = {k: torch.tensor(v, dtype=torch.float32) for k, v in rec["norm"].items()}
    model = HumanFlow(cfg)
    model.load_state_dict(T.unfolded_state(sd, norm))
    return model.eval(), norm


def joint_error_mm(pred, tgt, mask=None):
    e = (pred.reshape(*pred.shape[:-1], 22, 3) - tgt.reshape(*tgt.shape[:-1], 22, 3)).norm(dim=-1)
    if mask is None:
        return 1000 * e.mean().item()
    return 1000 * (e * mask).sum().item() / max(mask.sum().item(), 1)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", required=True, help="make-train-data shards (their target windows)")
    p.add_argument("--limit", type=int, default=None, help="shards to read (default all)")
    p.add_argument("files", nargs="+", help="engine weights files")
    a = p.parse_args(argv)
    data = T.load_shards(a.data, a.limit)
    tgt = data["target"].reshape(-1, 48, 66)
    obs = data["observation"]
    seen = obs[..., 66:88]  # 1 where the joint is observed
    print(f"{a.data}: {len(tgt)} windows")
    rows = []
    for f in a.files:
        model, norm = load_engine_file(f)
        with torch.no_grad():
            rt = T.decode(model, T.encode(model, tgt, norm), norm)
            nb = T.decode(model, T.encode_noisy(model, obs, norm), norm)
        r = (joint_error_mm(rt, tgt), joint_error_mm(nb, tgt),
             joint_error_mm(nb, tgt, seen))
        rows.append(r)
        print(f"{f}: D(E(x)) {r[0]:.1f} mm, D(E_B(obs)) {r[1]:.1f} mm (observed joints {r[2]:.1f} mm)",
              flush=True)
    return rows


if __name__ == "__main__":
    main()
