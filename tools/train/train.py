#!/usr/bin/env python3
"""Train HumanFlow on the shards of `humanflow make-train-data` (the paper's recipe, two stages).

    python tools/train/train.py --stage ae        --data out/train-data --run runs/default
    python tools/train/train.py --stage diffusion --data out/train-data --run runs/default

Stage `ae`: the motion autoencoder E, D (L2 + λ_vel·velocity + λ_bone·bone length). Stage
`diffusion`: E_B, E_S and the denoiser with E and D frozen (x0-prediction DDPM over the training
steps; loss = latent L2 + decoded position L2 + λ_vel·velocity + λ_foot·foot contact +
λ_bone·bone length). `--lambda-acc` adds an acceleration L2 to both (not in the paper).
AdamW; augmentation strength follows the paper's cosine schedule: a batch draws samples whose
strength u (written by make-train-data) is at most max(floor, ½(1 − cos(π·step/ramp))).

`--freeze noisy_encoder,noisy_path_encoder,scene_encoder` fine-tunes the diffusion stage with
E_B and E_S held: the latents z_noisy and z_S that a policy reads stay what they were, so a
policy trained on the model flies on the fine-tuned one (`humanflow fly` compares the two files'
latent-input digests; in a run seeded with `--resume-from-export`, the export takes the frozen
modules' tensors from the seed file itself, since the fold and unfold round in the last bits).
Changing the frozen set restarts the optimizer (said on stdout).

`--path W` gives a new run the trajectory path (README, *Two paths*): E, E_B and D work on the
pose without the trajectory (every joint's x, y less the pelvis's), and path modules of width W
(their convolution blocks, no transformer) on the pelvis's x, y; the latent holds both. The
autoencoder stage trains the two on their own losses (the autoencoder loss on the pose;
position and velocity L2 on the path), each with its own gradient clip.

A run folder holds `config.json` (the model config, fixed at the first start), `STAGE.pt`
(model, optimizer, step: written every --ckpt-minutes and at the end; a restart resumes from
it), `log.jsonl` (loss every --log-every steps), `STAGE-loss.png`, and with --export the
engine file of the latest weights. `--device cuda` trains the same on a GPU; under `torchrun`
the same script trains data-parallel (one process per GPU, torch.distributed: each rank draws
its own batches, gradients are all-reduced and averaged every step, rank 0 writes).
"""

import argparse
import json
import math
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

import numpy as np  # noqa: E402
import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402
from safetensors.numpy import load_file  # noqa: E402

from humanflow_ref import HumanFlow  # noqa: E402
from humanflow_ref.model import path_width  # noqa: E402
from humanflow_ref.config import default_config, small_config, with_down_blocks, with_path  # noqa: E402

PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19]
FEET = [7, 8, 10, 11]  # ankles, toes
STAGES = {"ae": ("encoder", "decoder"), "diffusion": ("noisy_encoder", "scene_encoder", "denoiser")}
# With `motion.path`, each stage also trains the path's modules of the same role.
PATH_STAGES = {"ae": ("path_encoder", "path_decoder"), "diffusion": ("noisy_path_encoder",)}


def stage_modules(stage, path):
    """The modules a stage trains (with a path, the path's too)."""
    return list(STAGES[stage]) + (list(PATH_STAGES[stage]) if path else [])
# Decoded-motion terms of the diffusion stage are computed in decimetres, so that they weigh
# about as much as the latent term (which is divided by the latent variance).
DECODED_SCALE = 10.0


def presets():
    """Model configs by name. `cpu` is the shipped default: the paper's autoencoder and scene
    grid, a narrower and shallower denoiser and a lighter scene encoder, sized to train on two
    CPU cores in a few hours (see weights/README.md)."""
    cpu = default_config()
    m = cpu["motion"]
    m["denoiser"]["transformer"].update({"layers": 6, "ff": 512})
    m["scene_encoder"]["channels"] = [4, 8, 16]
    # Measured on this data (250–400 steps of the autoencoder): pre-norm layers without dropout
    # reach a 10× lower loss than PyTorch's post-norm default with dropout 0.1, and run 1.6×
    # faster on the CPU.
    for part in ("encoder", "noisy_encoder", "decoder"):
        m[part]["transformer"].update({"norm_first": True, "dropout": 0.0})
    m["denoiser"]["transformer"].update({"norm_first": True, "dropout": 0.0})
    # For tests: every dimension small, but SPEC §2's grid (what make-train-data writes).
    tiny = small_config()
    spec_grid = default_config()["motion"]["scene_encoder"]
    tiny["motion"]["scene_encoder"].update({k: spec_grid[k] for k in ("grid", "voxel_size", "origin")})
    tiny["motion"]["scene_encoder"]["channels"] = [2, 3, 4]
    return {"paper": default_config(), "cpu": cpu, "tiny": tiny}


def load_shards(folder, limit=None):
    files = sorted(f for f in os.listdir(folder) if f.endswith(".safetensors"))
    if not files:
        raise SystemExit(f"{folder}: no .safetensors shards (run `humanflow make-train-data`)")
    parts = {k: [] for k in ("target", "observation", "grid", "t_obs", "strength", "clearance")}
    for f in files[:limit]:
        d = load_file(os.path.join(folder, f))
        for k in parts:
            parts[k].append(d[k])
    out = {k: torch.from_numpy(np.concatenate(v)) for k, v in parts.items()}
    if len(out["target"]) == 0:
        raise SystemExit(f"{folder}: the shards hold no samples")
    return out


class Batches:
    """Random batches following the strength schedule."""

    def __init__(self, data, batch, ramp, floor, seed, rank=0):
        self.data, self.batch, self.ramp, self.floor = data, batch, ramp, floor
        self.order = torch.argsort(data["strength"])
        self.sorted_strength = data["strength"][self.order].contiguous()
        self.g = torch.Generator().manual_seed(seed * 1000 + rank)

    def strength(self, step):
        s = 0.5 * (1 - math.cos(math.pi * min(1.0, step / max(1, self.ramp))))
        return max(self.floor, s)

    def draw(self, step):
        n = int(torch.searchsorted(self.sorted_strength, torch.tensor(self.strength(step) + 1e-6)))
        n = max(n, min(len(self.order), self.batch))
        idx = self.order[torch.randint(0, n, (self.batch,), generator=self.g)]
        return {k: v[idx] for k, v in self.data.items()}


def grid_values(grid_i8, cfg):
    v = cfg["motion"]["scene_encoder"]["values"]
    g = grid_i8.float()
    out = torch.full_like(g, v["unknown"])
    out[grid_i8 == 1] = v["occupied"]
    out[grid_i8 == -1] = v["free"]
    return out[:, None]


def joints(x):
    return x.reshape(x.shape[0], x.shape[1], 22, 3)


def bone_loss(pred, gt):
    p, g = joints(pred), joints(gt)
    child = list(range(1, 22))
    par = PARENTS[1:]
    lp = (p[:, :, child] - p[:, :, par]).norm(dim=-1)
    lg = (g[:, :, child] - g[:, :, par]).norm(dim=-1)
    return F.mse_loss(lp, lg)


def vel_loss(pred, gt):
    return F.mse_loss(pred[:, 1:] - pred[:, :-1], gt[:, 1:] - gt[:, :-1])


def acc_loss(pred, gt):
    """L2 of the second differences (per frame², in the windows' units)."""
    def a(x):
        return x[:, 2:] - 2 * x[:, 1:-1] + x[:, :-2]
    return F.mse_loss(a(pred), a(gt))


def ae_loss(rec, tgt, lambda_vel=1.0, lambda_bone=0.1, lambda_acc=0.0):
    """The autoencoder stage's loss: position L2 + λ_vel·velocity + λ_bone·bone length
    (+ λ_acc·acceleration, not in the paper; off by default) (a term whose λ is 0 is left out
    of the total). Returns the total and every term as floats."""
    lp, lv, lb = F.mse_loss(rec, tgt), vel_loss(rec, tgt), bone_loss(rec, tgt)
    total = lp
    if lambda_vel:
        total = total + lambda_vel * lv
    if lambda_bone:
        total = total + lambda_bone * lb
    terms = {"loss_pos": lp.item(), "loss_vel": lv.item(), "loss_bone": lb.item()}
    if lambda_acc:
        la = acc_loss(rec, tgt)
        total = total + lambda_acc * la
        terms["loss_acc"] = la.item()
    return total, {"loss": total.item(), **terms}


def foot_loss(pred, gt, fps=10.0, thresh=0.1):
    """Predicted foot velocity where the ground-truth foot is in contact (slower than thresh)."""
    p, g = joints(pred)[:, :, FEET], joints(gt)[:, :, FEET]
    vp = (p[:, 1:] - p[:, :-1]) * fps
    vg = ((g[:, 1:] - g[:, :-1]) * fps).norm(dim=-1)
    contact = (vg < thresh).float()[..., None]
    return (vp.pow(2) * contact).mean()


def relative_matrix(sign=-1.0):
    """The 66 × 66 matrix that maps one frame's joints to the pelvis-relative representation
    (the pelvis; every other joint minus the pelvis), or back with `sign` +1."""
    a = torch.eye(66, dtype=torch.float64)
    for j in range(1, 22):
        for c in range(3):
            a[3 * j + c, c] = sign
    return a


def pose_matrix():
    """The 66 × 66 matrix that takes one frame's joints to the pose without the trajectory:
    every joint's x and y less the pelvis's (the pelvis's own x, y become 0; heights kept)."""
    a = torch.eye(66, dtype=torch.float64)
    for j in range(22):
        for c in range(2):
            a[3 * j + c, c] -= 1.0
    return a


def path_matrices():
    """(A, B) of the trajectory path: A keeps one frame's pelvis x, y (features 0, 1, the
    others 0); B adds features 0, 1 to every joint's x, y."""
    a = torch.zeros(66, 66, dtype=torch.float64)
    a[0, 0] = a[1, 1] = 1.0
    b = torch.zeros(66, 66, dtype=torch.float64)
    for j in range(22):
        for c in range(2):
            b[3 * j + c, c] = 1.0
    return a, b


def _stats(r, per_axis):
    """Input scale (RMS per axis over joints, or per feature) and output mean/std per feature."""
    if per_axis:
        s_in = r.reshape(-1, 22, 3).pow(2).mean(dim=0).mean(dim=0).sqrt().repeat(22)
    else:
        s_in = r.pow(2).mean(dim=0).sqrt()
    return s_in.clamp(min=1e-3).float(), r.mean(0).float(), r.std(0).clamp(min=1e-3).float()


def norm_stats(data, relative=False, path=False):
    """The trainer's normalisation of one frame's 66 joint features ([`normalise`],
    [`denormalise`]). Per axis (the default): E's and E_B's inputs scaled by their RMS per axis
    (about 0, so that zero padding of the first convolution stays exact when folded), D's
    outputs by the mean/std of every feature. `relative`: the same per feature, in the
    pelvis-relative representation ([`relative_matrix`]), so that the pose within the body gets
    its own scale beside the trajectory. `path` (a model with `motion.path`): E, E_B and D in
    the pose without the trajectory ([`pose_matrix`], per axis), and the path modules on the
    pelvis's x, y ([`path_matrices`]; `path_*` entries). All fold exactly into the first and
    last convolutions ([`folded_state`]), so the engine file holds plain modules either way."""
    x = data["target"].reshape(-1, 66).double()
    if path:
        s_in, mean, std = _stats(x @ pose_matrix().T, per_axis=True)
        xy = x[:, :2]
        one, zero = torch.ones(64), torch.zeros(64)
        return {"in_scale": s_in, "out_mean": mean, "out_std": std, "relative": torch.tensor([0.0]),
                "path": torch.tensor([1.0]),
                "path_in_scale": torch.cat([xy.pow(2).mean(0).sqrt().clamp(min=1e-3).float(), one]),
                "path_out_mean": torch.cat([xy.mean(0).float(), zero]),
                "path_out_std": torch.cat([xy.std(0).clamp(min=1e-3).float(), one])}
    if relative:
        s_in, mean, std = _stats(x @ relative_matrix(-1.0).T, per_axis=False)
    else:
        s_in, mean, std = _stats(x, per_axis=True)
    return {"in_scale": s_in, "out_mean": mean, "out_std": std, "relative": torch.tensor([float(relative)])}


def has_path(norm):
    return "path" in norm and float(norm["path"].reshape(-1)[0]) > 0


def norm_matrices(norm):
    """(A, B): the map of one frame's joints into the normalisation's representation and back
    (identities unless `relative`; records written before it had none). With a path, A is
    [`pose_matrix`] and B the identity: D's output is the pose, the path decoder's is added."""
    if has_path(norm):
        return pose_matrix().float(), torch.eye(66)
    if "relative" in norm and float(norm["relative"].reshape(-1)[0]) > 0:
        return relative_matrix(-1.0).float(), relative_matrix(1.0).float()
    eye = torch.eye(66)
    return eye, eye


def normalise(x, norm):
    """E's input (or the joint part of E_B's) in the trainer's units: `[..., 66]` → same."""
    a, _ = norm_matrices(norm)
    return (x @ a.to(x).T) / norm["in_scale"].to(x)


def denormalise(y, norm):
    """D's output from the trainer's units to metres: `[..., 66]` → same."""
    _, b = norm_matrices(norm)
    return (y * norm["out_std"].to(y) + norm["out_mean"].to(y)) @ b.to(y).T


def normalise_path(x, norm):
    """The path encoders' input (the joint part): the pelvis's x, y scaled, the rest 0."""
    a, _ = path_matrices()
    return (x @ a.to(x).T) / norm["path_in_scale"].to(x)


def path_xy(y, norm):
    """The path decoder's output in metres: the pelvis's x, y `[..., 2]`."""
    return (y * norm["path_out_std"].to(y) + norm["path_out_mean"].to(y))[..., :2]


def denormalise_path(y, norm):
    """The path decoder's output in metres as it adds to D's: the pelvis's x, y on every joint
    (B of [`path_matrices`]) `[..., 66]`."""
    _, b = path_matrices()
    return (y * norm["path_out_std"].to(y) + norm["path_out_mean"].to(y)) @ b.to(y).T


def with_mask(joints_in, obs):
    return torch.cat([joints_in, obs[..., 66:]], dim=-1)


def encode(model, x, norm):
    """z = E(x) in the trainer's units (the engine's `encode` on the folded weights)."""
    z = model.encoder(normalise(x, norm))
    if has_path(norm):
        z = torch.cat([z, model.path_encoder(normalise_path(x, norm))], dim=-1)
    return z


def encode_noisy(model, obs, norm, enc=None, path_enc=None):
    """z_noisy = E_B(observation) in the trainer's units; `enc`, `path_enc` replace the model's
    (DDP wrappers)."""
    enc = enc or model.noisy_encoder
    z = enc(with_mask(normalise(obs[..., :66], norm), obs))
    if has_path(norm):
        path_enc = path_enc or model.noisy_path_encoder
        z = torch.cat([z, path_enc(with_mask(normalise_path(obs[..., :66], norm), obs))], dim=-1)
    return z


def decode(model, z, norm, dec=None, path_dec=None):
    """D(z) in metres `[..., 66]` (the engine's `decode` on the folded weights)."""
    dec = dec or model.decoder
    if not has_path(norm):
        return denormalise(dec(z), norm)
    d = model.decoder.proj.in_channels
    path_dec = path_dec or model.path_decoder
    return denormalise(dec(z[..., :d]), norm) + denormalise_path(path_dec(z[..., d:]), norm)


def folded_state(model, norm):
    """The state dict with the normalisation folded into E's and E_B's first convolution and
    D's last one (and the path modules' with a path): the engine file holds plain modules.
    Exact: every map is linear in the joint channels (no offset on the inputs, so zero padding
    stays zero). Computed in f64."""
    return _fold(model.state_dict(), norm, forward=True)


def unfolded_state(sd, norm):
    """[`folded_state`] undone: the trainer's modules from an engine file's tensors (through
    the maps' pseudo-inverses: the trainer's weights on input features its maps zero, and its
    outputs they drop, come back as 0, which changes nothing the modules compute)."""
    return _fold(sd, norm, forward=False)


def _fold(state, norm, forward):
    sd = {k: v.clone() for k, v in state.items()}
    a, b = (m.double() for m in norm_matrices(norm))
    groups = [(("encoder", "noisy_encoder"), "decoder", a, b,
               *(norm[k].double() for k in ("in_scale", "out_mean", "out_std")))]
    if has_path(norm):
        pa, pb = path_matrices()
        groups.append((("path_encoder", "noisy_path_encoder"), "path_decoder", pa, pb,
                       *(norm[k].double() for k in ("path_in_scale", "path_out_mean", "path_out_std"))))
    for encoders, decoder, a, b, s_in, mean, std in groups:
        a_inv, b_inv = torch.linalg.pinv(a), torch.linalg.pinv(b)
        for part in encoders:
            key = f"{part}.down.0.c1.weight"
            w = sd[key][:, :66, :].double()
            if forward:
                w = torch.einsum("ock,ci->oik", w / s_in[None, :, None], a)
            else:
                w = torch.einsum("oik,ic->ock", w, a_inv) * s_in[None, :, None]
            sd[key][:, :66, :] = w.to(sd[key].dtype)
        wk, bk = f"{decoder}.proj.weight", f"{decoder}.proj.bias"
        w, bias = sd[wk].double(), sd[bk].double()
        if forward:
            w, bias = torch.einsum("ic,cdk->idk", b, w * std[:, None, None]), b @ (bias * std + mean)
        else:
            w, bias = torch.einsum("ci,idk->cdk", b_inv, w) / std[:, None, None], (b_inv @ bias - mean) / std
        sd[wk], sd[bk] = w.to(sd[wk].dtype), bias.to(sd[bk].dtype)
    return sd


def make_schedule(ab, t, x0, noise):
    a = ab[t].view(-1, 1, 1)
    return a.sqrt() * x0 + (1 - a).sqrt() * noise


def draw_loss_log(log_path, out_png, keep, left, right, ylabel, title):
    """Draw a JSON-lines training log: `left` curves [(key, label, style)], or a function of the
    kept rows giving them, on a log axis and one `right` curve (key, label, axis label) or None
    on a linear one, over the rows `keep` accepts, the latest per step (a resumed run logs the
    steps after its last checkpoint again). Says so and draws nothing where matplotlib is
    missing."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print(f"note: matplotlib is not installed, so {out_png} is not drawn ({log_path} has the numbers)",
              file=sys.stderr, flush=True)
        return
    latest = {}
    for line in open(log_path):
        if line.strip():
            r = json.loads(line)
            if keep(r):
                latest[r["step"]] = r
    rows = [latest[k] for k in sorted(latest)]
    if not rows:
        return
    fig, ax = plt.subplots(figsize=(7, 4))
    for key, label, style in (left(rows) if callable(left) else left):
        sel = [r for r in rows if key in r]
        if sel:
            ax.plot([r["step"] for r in sel], [r[key] for r in sel], style, label=label)
    sr = [r for r in rows if right and right[0] in r]
    if sr:
        ax2 = ax.twinx()
        ax2.plot([r["step"] for r in sr], [r[right[0]] for r in sr], "m^--", label=right[1])
        ax2.set_ylabel(right[2])
        ax2.legend(fontsize=8, loc="upper right")
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper left" if sr else "best")
    fig.tight_layout()
    fig.savefig(out_png, dpi=100)
    plt.close(fig)


def plot_losses(log_path, out_png, stage):
    draw_loss_log(
        log_path, out_png, lambda r: r.get("stage") == stage,
        lambda rows: [(k, k, "-") for k in rows[-1] if k.startswith("loss")] + [("val", "val (pos L2)", "k.-")],
        ("val_sampled_mm", "val, whole sampler: mean joint error (mm, right axis)", "mm"),
        "loss (m²)" if stage == "ae" else "loss (latent / its variance; decoded terms in dm²)",
        f"HumanFlow training, stage {stage}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--stage", choices=list(STAGES), required=True)
    ap.add_argument("--data", required=True, help="folder of training shards")
    ap.add_argument("--val-data", help="folder of validation shards (loss reported)")
    ap.add_argument("--run-dir", "--run", dest="run", required=True,
                    help="run folder (checkpoints, log, curves); spell it --run-dir under torchrun")
    ap.add_argument("--preset", default="cpu", choices=["cpu", "paper", "tiny"])
    ap.add_argument("--mean-pose", help="split JSON whose mean_pose goes into the weights")
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--lr", type=float, default=5e-4)
    ap.add_argument("--weight-decay", type=float, default=1e-2)
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--ramp", type=int, default=None, help="steps of the strength schedule (default: half of --steps)")
    ap.add_argument("--strength-floor", type=float, default=0.3)
    ap.add_argument("--lambda-vel", type=float, default=1.0)
    ap.add_argument("--lambda-foot", type=float, default=0.1)
    ap.add_argument("--lambda-bone", type=float, default=0.1)
    ap.add_argument("--lambda-acc", type=float, default=0.0,
                    help="weight of an acceleration (second-difference) L2 beside the velocity term, on the "
                         "autoencoder's output and the diffusion stage's decoded motion (not in the paper)")
    ap.add_argument("--path", type=int, default=0, metavar="W",
                    help="a new run's model gets the trajectory path of W latent features (README, Two paths)")
    ap.add_argument("--down-blocks", type=int, default=None, metavar="K",
                    help="a new run's E, E_B and D get K stride-2 / up blocks: 48 / 2^K latent tokens "
                         "(SPEC §2: 2, 12 tokens; README, Latent tokens)")
    ap.add_argument("--lambda-pos", type=float, default=1.0, help="decoded position L2 (diffusion stage)")
    ap.add_argument("--clip", type=float, default=5.0, help="gradient-norm clipping")
    ap.add_argument("--lambda-align", type=float, default=1.0,
                    help="diffusion stage: weight of ‖E_B(observation) − E(clean)‖² / latent variance")
    ap.add_argument("--start-prob", type=float, default=0.3,
                    help="diffusion stage: fraction of samples trained at the sampler's first step from its z_noisy start")
    ap.add_argument("--beta-end", type=float, default=None,
                    help="change the run's linear β schedule end (written into its config)")
    ap.add_argument("--train-decoder", action="store_true",
                    help="diffusion stage: also fine-tune D on the decoded losses (D then decodes what the denoiser gives it)")
    ap.add_argument("--freeze", default="",
                    help="diffusion stage: comma-separated modules of the stage kept as they are (e.g. "
                         "noisy_encoder,noisy_path_encoder,scene_encoder, so that a policy trained on this "
                         "model's z_noisy and z_S still reads the same latents)")
    ap.add_argument("--scene-batch", type=int, default=1 << 30,
                    help="diffusion stage: samples per batch that keep their scene grid (the rest see an unknown grid)")
    ap.add_argument("--resume-from-export",
                    help="engine file written by this trainer (.safetensors[.gz]): start the run from it when the run folder has no checkpoint")
    ap.add_argument("--init-diffusion-from", metavar="CKPT",
                    help="start the diffusion stage's E_B, E_S and denoiser from another run's diffusion.pt "
                         "(e.g. after retraining the autoencoder) instead of E_B = E and fresh E_S, denoiser")
    ap.add_argument("--ckpt-minutes", type=float, default=5.0)
    ap.add_argument("--log-every", type=int, default=25)
    ap.add_argument("--val-every", type=int, default=500)
    ap.add_argument("--max-shards", type=int, default=None)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--export", help="engine file to write from the latest weights (tools/export.py)")
    ap.add_argument("--max-minutes", type=float, default=None, help="stop (with a checkpoint) after this long")
    a = ap.parse_args(argv)

    distributed = "WORLD_SIZE" in os.environ and int(os.environ["WORLD_SIZE"]) > 1
    rank = 0
    if distributed:
        torch.distributed.init_process_group("nccl" if a.device.startswith("cuda") else "gloo")
        rank = torch.distributed.get_rank()
        if a.device.startswith("cuda"):
            a.device = f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}"
            torch.cuda.set_device(a.device)
    if a.threads:
        torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed + rank)
    dev = torch.device(a.device)
    os.makedirs(a.run, exist_ok=True)

    cfg_path = os.path.join(a.run, "config.json")
    if os.path.exists(cfg_path):
        cfg = json.load(open(cfg_path))
    else:
        cfg = presets()[a.preset]
        cfg.pop("policy", None)
        if a.path:
            cfg = with_path(cfg, a.path)
        if a.down_blocks is not None:
            try:
                cfg = with_down_blocks(cfg, a.down_blocks)
            except ValueError as e:
                raise SystemExit(f"--down-blocks: {e}")
        if rank == 0:
            json.dump(cfg, open(cfg_path, "w"), indent=1)
    if a.beta_end is not None and cfg["motion"]["diffusion"]["beta_end"] != a.beta_end:
        # A schedule change is a config change: it goes into config.json, hence into every
        # checkpoint and engine file from now on (the engine runs the file's ᾱ table).
        print(f"diffusion beta_end {cfg['motion']['diffusion']['beta_end']} → {a.beta_end}", flush=True)
        cfg["motion"]["diffusion"]["beta_end"] = a.beta_end
        if rank == 0:
            json.dump(cfg, open(cfg_path, "w"), indent=1)
    model = HumanFlow(cfg)
    if a.mean_pose:
        mp = json.load(open(a.mean_pose))["mean_pose"]
        model.mean_pose.copy_(torch.tensor(mp, dtype=torch.float32))

    ckpt_path = os.path.join(a.run, f"{a.stage}.pt")
    step, elapsed = 0, 0.0
    if a.resume_from_export and not os.path.exists(ckpt_path):
        seed_run_from_export(a.resume_from_export, a.run, cfg)
    if a.stage == "diffusion":
        ae = os.path.join(a.run, "ae.pt")
        if not os.path.exists(ckpt_path):
            if not os.path.exists(ae):
                raise SystemExit(f"{ae}: train the autoencoder first (--stage ae)")
            model.load_state_dict(torch.load(ae, map_location="cpu", weights_only=True)["model"])
    have = path_width(cfg["motion"])
    if a.path and a.path != have:
        raise SystemExit(f"--path {a.path}: {cfg_path} (fixed at the run's first start) has "
                         + (f"a path of {have} features" if have else "no trajectory path"))
    if a.down_blocks is not None and a.down_blocks != cfg["motion"]["encoder"]["down_blocks"]:
        raise SystemExit(f"--down-blocks {a.down_blocks}: {cfg_path} (fixed at the run's first start) has "
                         f"{cfg['motion']['encoder']['down_blocks']} ({cfg['motion']['latent_tokens']} latent tokens)")
    path = have > 0
    names = stage_modules(a.stage, path)
    if a.stage == "diffusion" and a.train_decoder:
        names += ["decoder"] + (["path_decoder"] if path else [])
    frozen = [n for n in a.freeze.split(",") if n]
    for n in frozen:
        if n not in names:
            raise SystemExit(f"--freeze {n}: not a module the {a.stage} stage trains (it trains {', '.join(names)})")
    names = [n for n in names if n not in frozen]
    if a.stage == "diffusion" and not os.path.exists(ckpt_path):
        # E_B starts as E: the same weights on the joint channels, zero on the mask channels
        # (and the noisy path encoder as the path encoder).
        for clean, noisy in [("encoder", "noisy_encoder")] + ([("path_encoder", "noisy_path_encoder")] if path else []):
            src, dst = getattr(model, clean).state_dict(), getattr(model, noisy).state_dict()
            for k, v in src.items():
                if dst[k].shape == v.shape:
                    dst[k] = v.clone()
                else:
                    w = torch.zeros_like(dst[k])
                    w[:, :v.shape[1]] = v
                    dst[k] = w
            getattr(model, noisy).load_state_dict(dst)
        if a.init_diffusion_from:
            src = torch.load(a.init_diffusion_from, map_location="cpu", weights_only=True)
            if src.get("config", cfg)["motion"] != cfg["motion"]:
                raise SystemExit(f"{a.init_diffusion_from}: its motion config differs from {cfg_path}")
            sd = src["model"]
            for part in stage_modules("diffusion", path):
                getattr(model, part).load_state_dict(
                    {k[len(part) + 1:]: v for k, v in sd.items() if k.startswith(part + ".")})
            if rank == 0:
                print(f"diffusion stage starts from {a.init_diffusion_from} (step {src.get('step')})", flush=True)
    trained = [getattr(model, n) for n in names]
    params = [p for mod in trained for p in mod.parameters()]
    for p in model.parameters():
        p.requires_grad_(False)
    for p in params:
        p.requires_grad_(True)
    opt = torch.optim.AdamW(params, lr=a.lr, weight_decay=a.weight_decay)
    # Gradients are clipped per group: in the autoencoder stage with a path, the pose's modules
    # and the path's apart, so that neither scales the other's step.
    clip_groups = [params]
    if a.stage == "ae" and path:
        clip_groups = [[p for n in group for p in getattr(model, n).parameters()]
                       for group in (STAGES["ae"], PATH_STAGES["ae"])]
    if os.path.exists(ckpt_path):
        ck = torch.load(ckpt_path, map_location="cpu", weights_only=True)
        model.load_state_dict(ck["model"])
        was = [n for n in (ck.get("args") or {}).get("freeze", "").split(",") if n]
        if ck.get("optimizer") is not None and was != frozen:
            # The optimizer's parameter list is another one: its moments do not carry over.
            if rank == 0:
                print(f"note: {ckpt_path} froze [{', '.join(was)}] and this start freezes "
                      f"[{', '.join(frozen)}], so the optimizer starts afresh", flush=True)
        elif ck.get("optimizer") is not None:
            opt.load_state_dict(ck["optimizer"])
        step, elapsed = ck["step"], ck.get("elapsed", 0.0)
        # The schedule is the config's (a checkpoint from before a schedule change holds the old one).
        from humanflow_ref.model import Schedule
        model.schedule.alphas_cumprod.copy_(Schedule(cfg["motion"]["diffusion"]).alphas_cumprod)
        if rank == 0:
            print(f"resumed {ckpt_path} at step {step} ({elapsed / 60:.1f} min trained)", flush=True)
    if a.mean_pose is None and not os.path.exists(ckpt_path) and a.stage == "ae" and rank == 0:
        print("warning: no --mean-pose; the weights' mean_pose stays zero", file=sys.stderr)
    model.to(dev)
    parts = {n: getattr(model, n) for n in names}
    # Frozen modules still run in the losses (no dropout or batch statistics, so train mode
    # leaves them as they are).
    parts.update({n: getattr(model, n) for n in frozen})
    held = seed_tensors(a.run, frozen)
    world = torch.distributed.get_world_size() if distributed else 1
    if distributed:
        # Every rank starts from rank 0's weights; gradients are averaged after each backward.
        for p in params:
            torch.distributed.broadcast(p.data, 0)

    data = load_shards(a.data, a.max_shards)
    norm = None
    for ck_file in (ckpt_path, os.path.join(a.run, "ae.pt")):
        if os.path.exists(ck_file):
            norm = torch.load(ck_file, map_location="cpu", weights_only=True).get("norm")
            break
    if norm is None:
        norm = norm_stats(data, path=path)
    if has_path(norm) != path:
        raise SystemExit(f"{a.run}: the checkpoint's normalisation and config.json disagree on the trajectory path")
    if a.stage == "diffusion" and "latent_var" not in norm:
        with torch.no_grad():
            model.encoder.eval()
            z = encode(model, data["target"][:512].reshape(-1, 48, 66).to(dev), norm)
            norm["latent_var"] = z.var().reshape(1).cpu()
    z_var = norm["latent_var"].to(dev) if "latent_var" in norm else None
    val = load_shards(a.val_data, a.max_shards) if a.val_data else None
    ramp = a.ramp if a.ramp is not None else a.steps // 2
    batches = Batches(data, a.batch, ramp, a.strength_floor, a.seed + step, rank)
    if rank == 0:
        n = sum(p.numel() for p in params)
        print(f"stage {a.stage}: {len(data['target'])} samples, {n / 1e6:.2f} M trainable parameters, "
              f"batch {a.batch}{f' per rank, {world} ranks' if world > 1 else ''}, steps {step}→{a.steps}", flush=True)
    ab = model.schedule.alphas_cumprod.to(dev)
    T = cfg["motion"]["diffusion"]["train_steps"]

    def losses(b, train=True):
        tgt = b["target"].to(dev).reshape(-1, 48, 66)
        if a.stage == "ae":
            z = parts["encoder"](normalise(tgt, norm))
            if not path:
                rec = denormalise(parts["decoder"](z), norm)
                return ae_loss(rec, tgt, a.lambda_vel, a.lambda_bone, a.lambda_acc)
            # Two paths, each on its own loss (their gradients are clipped apart below): the
            # autoencoder loss on the pose without the trajectory, position and velocity L2
            # (+ acceleration) on the pelvis's x, y.
            pose = tgt @ pose_matrix().to(tgt).T
            total, info = ae_loss(denormalise(parts["decoder"](z), norm), pose, a.lambda_vel, a.lambda_bone,
                                  a.lambda_acc)
            xy = path_xy(parts["path_decoder"](parts["path_encoder"](normalise_path(tgt, norm))), norm)
            xy_true = tgt.reshape(-1, 48, 22, 3)[:, :, 0, :2]
            lpp, lpv = F.mse_loss(xy, xy_true), vel_loss(xy, xy_true)
            total = total + lpp + a.lambda_vel * lpv
            if a.lambda_acc:
                total = total + a.lambda_acc * acc_loss(xy, xy_true)
            info.update(loss=total.item(), loss_path_pos=lpp.item(), loss_path_vel=lpv.item())
            return total, info
        with torch.no_grad():
            model.encoder.eval()
            if path:
                model.path_encoder.eval()
            z0 = encode(model, tgt, norm)
        obs = b["observation"].to(dev)
        zn = encode_noisy(model, obs, norm, parts["noisy_encoder"], parts.get("noisy_path_encoder"))
        grids = grid_values(b["grid"].to(dev), cfg)
        k = min(a.scene_batch, len(grids)) if train else len(grids)
        if k < len(grids):
            # E_S is most of a step's cost on a CPU: the first k samples (a random subset) keep
            # their scene, the others are trained as scene-unknown (what `track` without
            # --scene gives) through one shared unknown grid.
            unknown = torch.full_like(grids[:1], cfg["motion"]["scene_encoder"]["values"]["unknown"])
            zs = parts["scene_encoder"](torch.cat([grids[:k], unknown]))
            zs = torch.cat([zs[:k], zs[k:].expand(len(grids) - k, -1)])
        else:
            zs = parts["scene_encoder"](grids)
        t = torch.randint(0, T, (tgt.shape[0],), device=dev)
        eps = torch.randn_like(z0)
        x_t = make_schedule(ab, t, z0, eps)
        diff = cfg["motion"]["diffusion"]
        if train and a.start_prob > 0 and diff["start"] == "noisy_latent":
            # The sampler's first step sees √ᾱ_t0·z_noisy + √(1−ᾱ_t0)·ε (SPEC §3), not a noised
            # z0: train that step as it runs.
            t0 = diff["inference_timesteps"][0]
            sel = torch.rand(tgt.shape[0], device=dev) < a.start_prob
            start = ab[t0].sqrt() * zn + (1 - ab[t0]).sqrt() * eps
            x_t = torch.where(sel[:, None, None], start, x_t)
            t = torch.where(sel, torch.full_like(t, t0), t)
        x0 = parts["denoiser"](x_t, zn, t, zs)
        dec = parts.get("decoder", model.decoder)
        path_dec = parts.get("path_decoder", getattr(model, "path_decoder", None))
        if "decoder" not in parts:
            dec.eval()
            if path_dec is not None:
                path_dec.eval()
        rec = decode(model, x0, norm, dec, path_dec)
        ll = F.mse_loss(x0, z0) / z_var
        # z_noisy should be an estimate of z0, since the sampler starts from it.
        la = F.mse_loss(zn, z0) / z_var
        rec_d, tgt_d = rec * DECODED_SCALE, tgt * DECODED_SCALE
        lp = F.mse_loss(rec_d, tgt_d)
        lv, lf, lb = vel_loss(rec_d, tgt_d), foot_loss(rec_d, tgt_d, thresh=0.1 * DECODED_SCALE), bone_loss(rec_d, tgt_d)
        total = (ll + a.lambda_align * la + a.lambda_pos * lp + a.lambda_vel * lv + a.lambda_foot * lf
                 + a.lambda_bone * lb)
        info = {"loss_latent": ll.item(), "loss_align": la.item(), "loss_pos": lp.item(),
                "loss_vel": lv.item(), "loss_foot": lf.item(), "loss_bone": lb.item()}
        if a.lambda_acc:
            lacc = acc_loss(rec_d, tgt_d)
            total = total + a.lambda_acc * lacc
            info["loss_acc"] = lacc.item()
        return total, {"loss": total.item(), **info}

    def validate():
        if val is None:
            return None
        for mod in parts.values():
            mod.eval()
        g = torch.Generator().manual_seed(123)
        idx = torch.randperm(len(val["target"]), generator=g)[:512]
        out = []
        sampled = []
        with torch.no_grad():
            for k in range(0, len(idx), 128):
                b = {key: v[idx[k:k + 128]] for key, v in val.items()}
                out.append(losses(b, False)[1]["loss_pos"])
                if a.stage == "diffusion":
                    # The whole sampler, as the engine runs it: mean joint error in mm.
                    from humanflow_ref import sample_latent
                    obs = b["observation"].to(dev)
                    zn = encode_noisy(model, obs, norm)
                    zs = model.scene_encoder(grid_values(b["grid"].to(dev), cfg))
                    steps = len(cfg["motion"]["diffusion"]["inference_timesteps"])
                    noise = torch.randn((steps + 1,) + tuple(zn.shape), generator=g).to(dev)
                    rec = decode(model, sample_latent(model, zn, zs, noise), norm)
                    tgt = b["target"].to(dev).reshape(rec.shape)
                    sampled.append(1000 * (rec - tgt).reshape(-1, 48, 22, 3).norm(dim=-1).mean().item())
        for mod in parts.values():
            mod.train()
        return float(np.mean(out)), (float(np.mean(sampled)) if sampled else None)

    def save():
        if rank != 0:
            return
        ck = {"model": model.state_dict(), "optimizer": opt.state_dict(), "step": step, "elapsed": elapsed,
              "config": cfg, "args": vars(a), "norm": norm}
        torch.save(ck, ckpt_path + ".tmp")
        os.replace(ckpt_path + ".tmp", ckpt_path)
        # What tools/export.py reads (SPEC §8).
        folded = folded_state(model, {k: v.cpu() for k, v in norm.items() if k != "latent_var"})
        torch.save({"state_dict": hold_frozen(folded, held, frozen, a.run), "config": cfg},
                   os.path.join(a.run, "model.pt.tmp"))
        os.replace(os.path.join(a.run, "model.pt.tmp"), os.path.join(a.run, "model.pt"))
        plot_losses(log_path, os.path.join(a.run, f"{a.stage}-loss.png"), a.stage)

    def record():
        """The training record stored with exported weights: every stage trained so far."""
        stages = {}
        for st in STAGES:
            path = os.path.join(a.run, f"{st}.pt")
            if st == a.stage:
                stages[st] = {"steps": step, "minutes": round(elapsed / 60, 1), "args": vars(a)}
            elif os.path.exists(path):
                ck = torch.load(path, map_location="cpu", weights_only=True)
                stages[st] = {"steps": ck["step"], "minutes": round(ck.get("elapsed", 0) / 60, 1), "args": ck.get("args")}
        return json.dumps({"trainer": "tools/train/train.py", "stages": stages,
                           "data": sorted(set([os.path.abspath(a.data)])),
                           # What --resume-from-export needs to undo the folding.
                           "norm": {k: [float(x) for x in v.reshape(-1)] for k, v in norm.items()}})

    log_path = os.path.join(a.run, "log.jsonl")
    log = open(log_path, "a") if rank == 0 else None
    for mod in parts.values():
        mod.train()
    t_start, t_ckpt = time.time(), time.time()
    e0 = elapsed
    acc = {}
    while step < a.steps:
        lr = a.lr * min(1.0, (step + 1) / a.warmup) * 0.5 * (1 + math.cos(math.pi * step / a.steps))
        for group in opt.param_groups:
            group["lr"] = lr
        b = batches.draw(step)
        total, info = losses(b)
        opt.zero_grad(set_to_none=True)
        total.backward()
        if distributed:
            for p in params:
                if p.grad is not None:
                    torch.distributed.all_reduce(p.grad)
                    p.grad /= world
        for group in clip_groups:
            torch.nn.utils.clip_grad_norm_(group, a.clip)
        opt.step()
        step += 1
        elapsed = e0 + time.time() - t_start
        for k, v in info.items():
            acc[k] = acc.get(k, 0.0) + v
        acc["n"] = acc.get("n", 0) + 1
        if rank == 0 and (step % a.log_every == 0 or step == a.steps):
            row = {"stage": a.stage, "step": step, "minutes": round(elapsed / 60, 2), "lr": lr,
                   "strength": round(batches.strength(step), 3)}
            row.update({k: v / acc["n"] for k, v in acc.items() if k != "n"})
            acc = {}
            if step % a.val_every == 0 or step == a.steps:
                v = validate()
                if v is not None:
                    row["val"] = v[0]
                    if v[1] is not None:
                        row["val_sampled_mm"] = v[1]
            log.write(json.dumps(row) + "\n")
            log.flush()
            print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()), flush=True)
        stop = a.max_minutes is not None and time.time() - t_start > 60 * a.max_minutes
        if time.time() - t_ckpt > 60 * a.ckpt_minutes or step == a.steps or stop:
            save()
            t_ckpt = time.time()
            if rank == 0 and a.export:
                export(a.run, a.export, record())
        if stop:
            break
    save()
    if rank == 0 and a.export:
        export(a.run, a.export, record())
    if distributed:
        torch.distributed.destroy_process_group()


def read_engine_file(path):
    """(metadata, tensors in f32) of an engine file, `.safetensors` or `.safetensors.gz`."""
    from safetensors.torch import load
    import gzip
    raw = gzip.open(path).read() if path.endswith(".gz") else open(path, "rb").read()
    n = int.from_bytes(raw[:8], "little")
    meta = json.loads(raw[8:8 + n]).get("__metadata__", {})
    return meta, {k: v.float() for k, v in load(raw).items()}


def seed_run_from_export(path, run, cfg):
    """Turn an exported engine file (with its training record) back into the run folder's
    checkpoints, so that training goes on where it stopped on another machine: the folding of
    the normalisation is undone (it is invertible), the optimizer starts afresh."""
    meta, sd = read_engine_file(path)
    if json.loads(meta["config"]) != cfg:
        raise SystemExit(f"{path}: its config differs from {run}/config.json")
    rec = json.loads(meta.get("training", "null") or "null")
    if not rec or "norm" not in rec:
        raise SystemExit(f"{path}: no training record with normalisation statistics")
    norm = {k: torch.tensor(v, dtype=torch.float32) for k, v in rec["norm"].items()}
    # The file's own tensors, for the export of a run that freezes modules: unfolding and
    # folding again round, so a frozen module's folded tensors would differ in the last bits.
    torch.save(sd, os.path.join(run, SEED_TENSORS))
    sd = unfolded_state(sd, norm)
    model = HumanFlow(cfg)
    model.load_state_dict(sd)
    for stage, info in rec["stages"].items():
        torch.save({"model": model.state_dict(), "optimizer": None, "step": info["steps"],
                    "elapsed": 60 * info["minutes"], "config": cfg, "args": info.get("args"), "norm": norm},
                   os.path.join(run, f"{stage}.pt"))
    print(f"seeded {run} from {path}: stages {sorted(rec['stages'])}", flush=True)


SEED_TENSORS = "seed-export.pt"


def seed_tensors(run, frozen):
    """The frozen modules' tensors of the engine file the run was seeded from
    (`--resume-from-export`), for [`hold_frozen`]; empty where nothing is frozen or the run was
    not seeded from a file."""
    path = os.path.join(run, SEED_TENSORS)
    if not frozen or not os.path.exists(path):
        return {}
    seed = torch.load(path, map_location="cpu", weights_only=True)
    return {k: v for k, v in seed.items() if k.startswith(tuple(f + "." for f in frozen))}


def hold_frozen(state, held, frozen, run):
    """`state` (folded, as exported) with the frozen modules' tensors `held` (from
    [`seed_tensors`]) put back verbatim where they match it to rounding: so a fine-tune with
    `--freeze` exports exactly the latent inputs it started from (`latent_inputs_sha256`,
    README). Unchanged where a frozen module moved (trained before it was frozen): said on
    stdout, and `held` is emptied so that later exports neither check nor say it again."""
    if not held:
        return state
    frozen_keys = [k for k in state if k.startswith(tuple(f + "." for f in frozen))]
    moved = [k for k in frozen_keys if k not in held or held[k].shape != state[k].shape
             or (held[k].float() - state[k].float()).abs().max() > 1e-4 * max(held[k].abs().max().item(), 1e-12)]
    if moved:
        print(f"note: {moved[0]} (and {len(moved) - 1} more) differ from {os.path.join(run, SEED_TENSORS)}, "
              "so the export folds the frozen modules as trained", flush=True)
        held.clear()
        return state
    return dict(state, **{k: held[k].to(state[k].dtype) for k in frozen_keys})


def export(run, out, training):
    sys.path.insert(0, os.path.dirname(HERE))
    import export as exporter
    rc = exporter.main([os.path.join(run, "model.pt"), "-o", out, "--training", training])
    if rc:
        raise SystemExit(f"export of {run}/model.pt failed")


if __name__ == "__main__":
    main()
