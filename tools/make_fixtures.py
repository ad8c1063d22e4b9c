#!/usr/bin/env python3
"""Write the test fixtures: checkpoints of the reference model at the paper's sizes and at a
smaller configuration (and that one with the trajectory path, `path`, and that one again with one
down block instead of two, `tokens`: twice the latent tokens), with seeded weights, then their
engine files and golden files.

    python tools/make_fixtures.py OUT_DIR [--only small|paper|path|tokens] [--no-export]

Weights are drawn uniformly within ±1/√fan_in (LayerNorm gains near 1) and rounded to multiples
of 1/64 of a power of two, so the committed files compress well (the paper-size engine file is
committed gzip-compressed, which the engine reads as it is); that still leaves 129 distinct
levels per tensor, plenty for parity tests.
"""

import argparse
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import torch  # noqa: E402

import export  # noqa: E402
from humanflow_ref import HumanFlow, default_config, small_config, with_path  # noqa: E402
from humanflow_ref.config import with_down_blocks  # noqa: E402


def seeded_state(cfg, seed):
    model = HumanFlow(cfg)
    g = torch.Generator().manual_seed(seed)
    state = {}
    for name, t in model.state_dict().items():
        if name == "schedule.alphas_cumprod":
            state[name] = t.clone()
            continue
        u = torch.rand(t.shape, generator=g) * 2 - 1
        if name.endswith("norm1.weight") or name.endswith("norm2.weight"):
            v = 1 + 0.25 * u
        elif name == "policy_norm.y_std":
            v = 0.5 + 0.25 * (u + 1)
        elif name == "mean_pose":
            v = 0.5 * u
        elif t.dim() >= 2:
            fan_in = t[0].numel()
            v = u / math.sqrt(fan_in)
        else:
            v = 0.1 * u
        scale = 2.0 ** math.ceil(math.log2(max(v.abs().max().item(), 1e-12)))
        state[name] = (torch.round(v / scale * 64) / 64 * scale).to(torch.float32)
    return state


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--only", choices=["small", "paper", "path", "tokens"])
    ap.add_argument("--no-export", action="store_true", help="write the checkpoints only")
    args = ap.parse_args()
    for name, cfg, seed in (("small", small_config(), 11), ("paper", default_config(), 12),
                            ("path", with_path(small_config(), 24), 13),
                            ("tokens", with_down_blocks(with_path(small_config(), 24), 1), 14)):
        if args.only and args.only != name:
            continue
        d = os.path.join(args.out, name)
        os.makedirs(d, exist_ok=True)
        ckpt = os.path.join(d, "checkpoint.pt")
        torch.save({"state_dict": seeded_state(cfg, seed), "config": cfg}, ckpt)
        print(f"wrote {ckpt}")
        if not args.no_export:
            model = os.path.join(d, "model.safetensors")
            rc = export.main([ckpt, "-o", model, "--golden", os.path.join(d, "golden.safetensors"), "--seed", str(seed)])
            if rc:
                sys.exit(rc)
            if name in ("path", "tokens"):
                # The engine file and its golden are what the tests read.
                os.remove(ckpt)
            if name == "paper":
                # 52 MB raw; gzip keeps the repository lean and the engine reads .gz directly.
                import gzip
                with open(model, "rb") as src, gzip.open(model + ".gz", "wb", compresslevel=9) as dst:
                    dst.write(src.read())
                os.remove(model)


if __name__ == "__main__":
    main()
