"""Capacity probe of the motion autoencoder: train E and D from scratch on a small subset of
training windows and report the reconstruction error on that subset and on validation
windows, to tell a model that cannot fit (the subset error stays near the validation error)
from one that lacks data (the subset error falls far below it).

    python tools/train/ae_probe.py --data TRAIN_SHARDS --val-data VAL_SHARDS \
        [--subset 256] [--steps 1000] [--lr 1e-3] [--eps 1e-8] [--mse-only] [--layers N] [--mlp]
        [--relative] [--centre] [--final-norm]

The shards are `humanflow make-train-data` output (only their `target` windows are read). The
model is the `cpu` preset's E and D (SPEC §2, pre-norm), normalised as `train.py` does; the loss
is train.py's autoencoder loss (position L2 + λ_vel·velocity + λ_bone·bone length) unless
`--mse-only`. `--centre` feeds E its input centred and scaled per feature (the frames beyond
the window, which the first convolution pads with zeros in metres, included, so this too would
fold exactly into a bias). `--final-norm` ends E's and D's pre-norm transformers with a LayerNorm
(PyTorch's `TransformerEncoder(norm=…)`; not in SPEC §2 nor the engine: a probe of whether it
would be worth an architecture decision). `--mlp` replaces E and D with a one-hidden-layer MLP
each, of the same latent size.
Nothing is written: the errors are printed at the start and every 250 steps, and `main`
returns them as (step, subset mm, validation mm).
"""
import argparse
import math
import os
import sys
import time

import torch

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, os.path.dirname(__file__))
from humanflow_ref.model import HumanFlow  # noqa: E402
import train as T  # noqa: E402


class FlatAutoencoderPart(torch.nn.Module):
    """Flatten, Linear → 1024, ReLU, Linear, reshape to `[B, tokens, width]`."""

    def __init__(self, n_in, tokens, width):
        super().__init__()
        self.tokens, self.width = tokens, width
        self.net = torch.nn.Sequential(torch.nn.Linear(n_in, 1024), torch.nn.ReLU(),
                                       torch.nn.Linear(1024, tokens * width))

    def forward(self, x):
        return self.net(x.reshape(x.shape[0], -1)).reshape(x.shape[0], self.tokens, self.width)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--val-data", required=True)
    ap.add_argument("--subset", type=int, default=256)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--warmup", type=int, default=100, help="steps of linear lr warm-up")
    ap.add_argument("--eps", type=float, default=1e-8, help="AdamW's epsilon")
    ap.add_argument("--mse-only", action="store_true", help="position L2 only")
    ap.add_argument("--layers", type=int, default=None, help="transformer layers of E and D")
    ap.add_argument("--mlp", action="store_true", help="an MLP E and D instead of SPEC §2's")
    ap.add_argument("--relative", action="store_true",
                    help="normalise in the pelvis-relative representation (pelvis; joints minus pelvis)")
    ap.add_argument("--centre", action="store_true",
                    help="E's input centred and scaled per feature (padding as the engine pads)")
    ap.add_argument("--final-norm", action="store_true",
                    help="a LayerNorm after E's and D's last transformer layer (not in the engine)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    if a.mlp and (a.centre or a.final_norm):
        raise SystemExit("--centre and --final-norm need the convolution and transformer E and D, not --mlp")
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)

    data = T.load_shards(a.data)
    train = data["target"].reshape(-1, 48, 66)
    val = T.load_shards(a.val_data)["target"].reshape(-1, 48, 66)
    if a.subset > len(train):
        raise SystemExit(f"--subset {a.subset}: {a.data} holds only {len(train)} windows")
    g = torch.Generator().manual_seed(a.seed)
    sub = train[torch.randperm(len(train), generator=g)[:a.subset]]
    norm = T.norm_stats(data, relative=a.relative)

    cfg = T.presets()["cpu"]
    if a.layers is not None:
        for part in ("encoder", "decoder"):
            cfg["motion"][part]["transformer"]["layers"] = a.layers
    model = HumanFlow(cfg)
    enc, dec = model.encoder, model.decoder
    if a.mlp:
        tokens, width = cfg["motion"]["latent_tokens"], cfg["motion"]["latent_dim"]
        enc = FlatAutoencoderPart(48 * 66, tokens, width)
        dec = FlatAutoencoderPart(tokens * width, 48, 66)
    if a.final_norm:
        for part in (enc, dec):
            part.tf.norm = torch.nn.LayerNorm(cfg["motion"]["latent_dim"])
    params = list(enc.parameters()) + list(dec.parameters())
    opt = torch.optim.AdamW(params, lr=a.lr, weight_decay=1e-2, eps=a.eps)

    if a.centre:
        flat = data["target"].reshape(-1, 66).double()
        mu, sd_in = flat.mean(0).float(), flat.std(0).clamp(min=1e-3).float()
        enc.down[0].c1.padding = (0,)

    def enc_in(x):
        if not a.centre:
            return T.normalise(x, norm)
        # One zero frame (in metres, as the engine's zero padding) on each side, then centred.
        return (torch.nn.functional.pad(x, (0, 0, 1, 1)) - mu) / sd_in

    def rec(x):
        return T.denormalise(dec(enc(enc_in(x))), norm)

    def error_mm(x):
        with torch.no_grad():
            enc.eval(), dec.eval()
            e = (rec(x) - x).reshape(-1, 48, 22, 3).norm(dim=-1).mean().item()
            enc.train(), dec.train()
        return 1000 * e

    t0 = time.time()
    out = []

    def report(step, loss):
        out.append((step, error_mm(sub), error_mm(val)))
        print(f"step {step}: loss {loss:.6f}, mean joint error on the {a.subset} windows "
              f"{out[-1][1]:.1f} mm, on {len(val)} validation windows {out[-1][2]:.1f} mm "
              f"({time.time() - t0:.0f} s)", flush=True)

    report(0, float("nan"))
    for step in range(1, a.steps + 1):
        lr = a.lr * min(1.0, step / max(1, a.warmup)) * 0.5 * (1 + math.cos(math.pi * step / a.steps))
        for group in opt.param_groups:
            group["lr"] = lr
        x = sub[torch.randint(0, len(sub), (a.batch,), generator=g)]
        y = rec(x)
        loss, _ = T.ae_loss(y, x, 0.0, 0.0) if a.mse_only else T.ae_loss(y, x)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 5.0)
        opt.step()
        if step % 250 == 0 or step == a.steps:
            report(step, loss.item())
    return out


if __name__ == "__main__":
    main()
