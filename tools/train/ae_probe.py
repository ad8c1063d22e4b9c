"""Capacity probe of the motion autoencoder: train E and D from scratch on a small subset of
training windows and report the reconstruction error on that subset and on validation
windows, to tell a model that cannot fit (the subset error stays near the validation error)
from one that lacks data (the subset error falls far below it).

    python tools/train/ae_probe.py --data TRAIN_SHARDS --val-data VAL_SHARDS \
        [--subset 256] [--steps 1000] [--lr 1e-3] [--eps 1e-8] [--mse-only] [--layers N] [--mlp]
        [--relative] [--centre] [--final-norm] [--pose-only [--offset]] [--pose-first N] [--pose-loss]
        [--zero-init] [--split-trajectory W] [--lambda-acc L]

The shards are `humanflow make-train-data` output (only their `target` windows are read). The
model is the `cpu` preset's E and D (SPEC §2, pre-norm), normalised as `train.py` does; the loss
is train.py's autoencoder loss (position L2 + λ_vel·velocity + λ_bone·bone length) unless
`--mse-only`. `--centre` feeds E its input centred and scaled per feature (the frames beyond
the window, which the first convolution pads with zeros in metres, included, so this too would
fold exactly into a bias). `--final-norm` ends E's and D's pre-norm transformers with a LayerNorm
(PyTorch's `TransformerEncoder(norm=…)`; not in SPEC §2 nor the engine: a probe of whether it
would be worth an architecture decision). `--mlp` replaces E and D with a one-hidden-layer MLP
each, of the same latent size. `--layers 0` leaves the transformers out (convolutions only).

To tell the trajectory from the pose: `--pose-only` moves every frame's pelvis to x = y = 0
(its height kept) in all the windows, so the autoencoder sees the pose without the trajectory;
with `--offset`, each window is then moved by one constant random horizontal offset (the
training windows' pelvis spread per axis), a trajectory with no motion in it. `--pose-loss`
trains on the pelvis-relative joints only (the pelvis itself is left free). `--pose-first N` is
a curriculum: the first N steps on the subset's windows without their trajectory, then on the
windows as they are (the normalisation is the windows' own throughout). `--zero-init`
zeroes the output projections of every transformer layer's two residual branches, so that E and
D start as their convolutions alone (an initialisation, no change to the modules).
`--split-trajectory W` probes an architecture with two paths (not in SPEC §2 nor the engine): E
and D on the windows without their trajectory, and a convolution-only encoder and decoder of
width W (SPEC's conv blocks, no transformer) on the pelvis's horizontal path, each trained on
its own loss (the autoencoder loss on the pose windows; position and velocity L2 on the path);
the errors are those of the two recombined.
`--lambda-acc L` adds L times an acceleration (second-difference) L2 to the loss (to each
path's with `--split-trajectory`).
Two references are printed first: the error of the true pelvis with the training windows' mean
pose, and with each window's own time-averaged pose.
Nothing is written: the errors (mean joint error, and apart: the pelvis's, and the other joints'
relative to the pelvis; and SPEC §6's acceleration error) are printed at the start and every 250 steps, and `main` returns them as
(step, subset mm, validation mm).
"""
import argparse
import math
import os
import sys
import time

import torch

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, os.path.dirname(__file__))
from humanflow_ref.model import HumanFlow, MotionDecoder, MotionEncoder  # noqa: E402
import train as T  # noqa: E402
from humanflow_ref.config import with_down_blocks  # noqa: E402


class FlatAutoencoderPart(torch.nn.Module):
    """Flatten, Linear → 1024, ReLU, Linear, reshape to `[B, tokens, width]`."""

    def __init__(self, n_in, tokens, width):
        super().__init__()
        self.tokens, self.width = tokens, width
        self.net = torch.nn.Sequential(torch.nn.Linear(n_in, 1024), torch.nn.ReLU(),
                                       torch.nn.Linear(1024, tokens * width))

    def forward(self, x):
        return self.net(x.reshape(x.shape[0], -1)).reshape(x.shape[0], self.tokens, self.width)


def without_trajectory(target, offset_spread=None, seed=0):
    """Windows `[N, 48·66]` (or `[N, 48, 66]`) with every frame's pelvis moved to x = y = 0, its
    height kept; with `offset_spread` (`[3]`, metres), then each window moved by one constant
    offset drawn from N(0, spread²) per axis."""
    j = target.reshape(-1, 48, 22, 3)
    pelvis = j[:, :, :1] * torch.tensor([1.0, 1.0, 0.0])
    j = j - pelvis
    if offset_spread is not None:
        g = torch.Generator().manual_seed(seed)
        j = j + torch.randn(j.shape[0], 1, 1, 3, generator=g) * offset_spread
    return j.reshape(target.shape)


def pose_reference_mm(windows, train=None):
    """Mean joint error (mm) of two references that know the true pelvis: the mean pelvis-relative
    pose of `train` (`[N, 48, 22, 3]`) at every frame, or, without it, each window's own
    pelvis-relative pose averaged over its frames."""
    j = windows.reshape(-1, 48, 22, 3)
    rel = j - j[:, :, :1]
    if train is None:
        pose = rel.mean(dim=1, keepdim=True)
    else:
        pose = (train - train[:, :, :1]).mean(dim=(0, 1))
    return 1000 * (j[:, :, :1] + pose - j).norm(dim=-1).mean().item()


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
    ap.add_argument("--pose-only", action="store_true",
                    help="every frame's pelvis moved to x = y = 0: the pose without the trajectory")
    ap.add_argument("--offset", action="store_true",
                    help="with --pose-only: one constant random horizontal offset per window")
    ap.add_argument("--pose-first", type=int, default=0, metavar="N",
                    help="a curriculum: the first N steps on the subset's windows without their trajectory")
    ap.add_argument("--pose-loss", action="store_true",
                    help="loss on the pelvis-relative joints only")
    ap.add_argument("--zero-init", action="store_true",
                    help="zero the residual branches' output projections of the transformer layers")
    ap.add_argument("--split-trajectory", type=int, default=0, metavar="W",
                    help="two paths: E and D on the pose, a convolution-only path of width W on the pelvis's path")
    ap.add_argument("--lambda-acc", type=float, default=0.0,
                    help="weight of an acceleration (second-difference) L2 beside the autoencoder loss")
    ap.add_argument("--down-blocks", type=int, default=None, metavar="K",
                    help="E's stride-2 blocks and D's up blocks: 48 / 2^K latent tokens (SPEC: 2)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    if a.mlp and (a.centre or a.final_norm or a.zero_init or a.layers is not None):
        raise SystemExit("--centre, --final-norm, --zero-init and --layers need the convolution and "
                         "transformer E and D, not --mlp")
    if a.layers is not None and a.layers < 0:
        raise SystemExit(f"--layers {a.layers}: give 0 or more transformer layers")
    if a.layers == 0 and (a.final_norm or a.zero_init):
        raise SystemExit("--final-norm and --zero-init need transformer layers, not --layers 0")
    if a.pose_loss and a.mse_only:
        raise SystemExit("--pose-loss and --mse-only each choose the loss; give one")
    if a.pose_first and a.pose_only:
        raise SystemExit("--pose-first trains on the trajectory after N steps; --pose-only never does")
    if a.pose_first < 0 or (a.pose_first and a.pose_first >= a.steps):
        raise SystemExit(f"--pose-first {a.pose_first}: give 0 or more steps, fewer than --steps {a.steps}")
    if a.split_trajectory < 0:
        raise SystemExit(f"--split-trajectory {a.split_trajectory}: give the path's width, 1 or more")
    if a.split_trajectory and (a.mlp or a.pose_only or a.pose_first or a.pose_loss or a.mse_only
                               or a.relative or a.centre):
        raise SystemExit("--split-trajectory trains its own two losses on the windows' own normalisation; "
                         "it takes none of --mlp, --pose-only, --pose-first, --pose-loss, --mse-only, "
                         "--relative, --centre")
    if a.offset and not a.pose_only:
        raise SystemExit("--offset moves the windows of --pose-only; give both")
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)

    data = T.load_shards(a.data)
    val = T.load_shards(a.val_data)["target"].reshape(-1, 48, 66)
    if a.pose_only:
        spread = data["target"].reshape(-1, 22, 3)[:, 0].std(0) * torch.tensor([1.0, 1.0, 0.0])
        data = dict(data, target=without_trajectory(data["target"], spread if a.offset else None, a.seed))
        val = without_trajectory(val, spread if a.offset else None, a.seed + 1)
    train = data["target"].reshape(-1, 48, 66)
    if a.subset > len(train):
        raise SystemExit(f"--subset {a.subset}: {a.data} holds only {len(train)} windows")
    g = torch.Generator().manual_seed(a.seed)
    sub = train[torch.randperm(len(train), generator=g)[:a.subset]]
    sub_pose = without_trajectory(sub) if a.pose_first else sub
    norm = T.norm_stats(data, relative=a.relative)
    if a.split_trajectory:
        # E and D see the windows without their trajectory, in those windows' own units.
        norm = T.norm_stats(dict(data, target=without_trajectory(data["target"])))

    cfg = T.presets()["cpu"]
    if a.down_blocks is not None:
        cfg = with_down_blocks(cfg, a.down_blocks)
    if a.layers is not None:
        for part in ("encoder", "decoder"):
            # PyTorch's TransformerEncoder needs a layer; --layers 0 replaces it below.
            cfg["motion"][part]["transformer"]["layers"] = max(1, a.layers)
    model = HumanFlow(cfg)
    enc, dec = model.encoder, model.decoder
    for part in (enc, dec):
        if a.layers == 0:
            part.tf = torch.nn.Identity()
        elif a.zero_init:
            for layer in part.tf.layers:
                for lin in (layer.self_attn.out_proj, layer.linear2):
                    torch.nn.init.zeros_(lin.weight)
                    torch.nn.init.zeros_(lin.bias)
    if a.mlp:
        tokens, width = cfg["motion"]["latent_tokens"], cfg["motion"]["latent_dim"]
        enc = FlatAutoencoderPart(48 * 66, tokens, width)
        dec = FlatAutoencoderPart(tokens * width, 48, 66)
    if a.final_norm:
        for part in (enc, dec):
            part.tf.norm = torch.nn.LayerNorm(cfg["motion"]["latent_dim"])
    params = list(enc.parameters()) + list(dec.parameters())
    # Gradients are clipped per group: with --split-trajectory each path on its own, so that one
    # path's gradients do not scale the other's.
    clip_groups = [params]
    if a.split_trajectory:
        w = a.split_trajectory
        enc_t = MotionEncoder({"in_features": 2, "down_blocks": cfg["motion"]["encoder"]["down_blocks"],
                               "transformer": cfg["motion"]["encoder"]["transformer"]}, w)
        dec_t = MotionDecoder({"out_features": 2, "up_blocks": cfg["motion"]["decoder"]["up_blocks"],
                               "transformer": cfg["motion"]["decoder"]["transformer"]}, w)
        enc_t.tf, dec_t.tf = torch.nn.Identity(), torch.nn.Identity()
        path = train.reshape(-1, 48, 22, 3)[:, :, 0, :2].reshape(-1, 2).double()
        path_in = path.pow(2).mean(0).sqrt().float()
        path_mean, path_std = path.mean(0).float(), path.std(0).clamp(min=1e-3).float()
        params_t = list(enc_t.parameters()) + list(dec_t.parameters())
        clip_groups.append(params_t)
        params = params + params_t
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

    def split_parts(x):
        """--split-trajectory: (the pose path's output and target, the path's output and target)."""
        pose = without_trajectory(x)
        path = x.reshape(-1, 48, 22, 3)[:, :, 0, :2]
        return (T.denormalise(dec(enc(enc_in(pose))), norm), pose,
                dec_t(enc_t(path / path_in)) * path_std + path_mean, path)

    def rec(x):
        if a.split_trajectory:
            pose, _, path, _ = split_parts(x)
            moved = torch.nn.functional.pad(path, (0, 1))[:, :, None]
            return (pose.reshape(-1, 48, 22, 3) + moved).reshape(x.shape)
        return T.denormalise(dec(enc(enc_in(x))), norm)

    def error_mm(x):
        with torch.no_grad():
            enc.eval(), dec.eval()
            d = (rec(x) - x).reshape(-1, 48, 22, 3)
            enc.train(), dec.train()
        mm = [1000 * e.item() for e in (d.norm(dim=-1).mean(), d[:, :, 0].norm(dim=-1).mean(),
                                       (d[:, :, 1:] - d[:, :, :1]).norm(dim=-1).mean())]
        # SPEC §6's acceleration error (m/s²): the norm of the difference of second differences × fps².
        return mm + [(d[:, 2:] - 2 * d[:, 1:-1] + d[:, :-2]).norm(dim=-1).mean().item() * 10.0 ** 2]

    print("references on the validation windows, with the true pelvis: the training windows' mean pose "
          f"{pose_reference_mm(val, train.reshape(-1, 48, 22, 3)):.1f} mm, each window's own time-averaged "
          f"pose {pose_reference_mm(val):.1f} mm", flush=True)
    t0 = time.time()
    out = []

    def report(step, loss):
        (s, s_pelvis, s_pose, s_acc), (v, v_pelvis, v_pose, v_acc) = error_mm(sub), error_mm(val)
        out.append((step, s, v))
        print(f"step {step}: loss {loss:.6f}, mean joint error on the {a.subset} windows {s:.1f} mm "
              f"(pelvis {s_pelvis:.1f}, pose {s_pose:.1f}; accel {s_acc:.2f} m/s²), on {len(val)} validation "
              f"windows {v:.1f} mm (pelvis {v_pelvis:.1f}, pose {v_pose:.1f}; accel {v_acc:.2f} m/s²) "
              f"({time.time() - t0:.0f} s)", flush=True)

    report(0, float("nan"))
    for step in range(1, a.steps + 1):
        lr = a.lr * min(1.0, step / max(1, a.warmup)) * 0.5 * (1 + math.cos(math.pi * step / a.steps))
        for group in opt.param_groups:
            group["lr"] = lr
        x = (sub_pose if step <= a.pose_first else sub)[torch.randint(0, len(sub), (a.batch,), generator=g)]
        if a.split_trajectory:
            y_pose, pose, y_path, path = split_parts(x)
            # ae_loss reads joints (its bone term); the path is 2 features: position and velocity L2.
            loss = (T.ae_loss(y_pose, pose, lambda_acc=a.lambda_acc)[0] + T.F.mse_loss(y_path, path)
                    + T.vel_loss(y_path, path) + a.lambda_acc * T.acc_loss(y_path, path))
        elif a.pose_loss:
            y = rec(x)
            d = (y - x).reshape(-1, 48, 22, 3)
            loss = (d[:, :, 1:] - d[:, :, :1]).pow(2).mean()
        else:
            y = rec(x)
            loss, _ = T.ae_loss(y, x, 0.0, 0.0) if a.mse_only else T.ae_loss(y, x, lambda_acc=a.lambda_acc)
        opt.zero_grad()
        loss.backward()
        for group in clip_groups:
            torch.nn.utils.clip_grad_norm_(group, 5.0)
        opt.step()
        if step % 250 == 0 or step == a.steps:
            report(step, loss.item())
    return out


if __name__ == "__main__":
    main()
