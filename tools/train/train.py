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

The parts are in `motion_train/`: `args` (these flags), `setup` (a run's start: config, model,
optimizer, resume, data), `data`, `norm` (the normalisation and its folding), `losses` and
`step` (each stage's losses, validation), `checkpoints` and `engine_files` (checkpoints, the
training record, exports); this file is the loop.
"""

import json
import math
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))  # tools/, for humanflow_ref and export.py
sys.path.insert(0, HERE)

import torch  # noqa: E402

# The trainer's parts, by name here too for the scripts and tests that import this file.
from motion_train.args import parse_args  # noqa: E402
from motion_train.checkpoints import checkpoint  # noqa: E402
from motion_train.data import Batches, grid_values, load_shards  # noqa: E402,F401
from motion_train.engine_files import (  # noqa: E402,F401
    export, hold_frozen, read_engine_file, seed_run_from_export, seed_tensors)
from motion_train.losses import acc_loss, ae_loss, bone_loss, foot_loss, vel_loss  # noqa: E402,F401
from motion_train.norm import (  # noqa: E402,F401
    decode, denormalise, encode, encode_noisy, folded_state, norm_stats, normalise, pose_matrix,
    unfolded_state)
from motion_train.setup import setup  # noqa: E402
from motion_train.stages import PARENTS, STAGES, presets  # noqa: E402,F401
from motion_train.step import stage_loss, validate  # noqa: E402
import torch.nn.functional as F  # noqa: E402,F401


def learning_rate(a, step):
    """Linear warm-up, then a cosine down to 0 at --steps."""
    return a.lr * min(1.0, (step + 1) / a.warmup) * 0.5 * (1 + math.cos(math.pi * step / a.steps))


def average_gradients(r):
    """Under torchrun: every rank's gradients summed and divided by the ranks."""
    if not r.distributed:
        return
    for p in r.params:
        if p.grad is not None:
            torch.distributed.all_reduce(p.grad)
            p.grad /= r.world


def log_row(r, lr, acc, log):
    """The mean of the terms since the last row, the validation every --val-every steps:
    written to log.jsonl and printed."""
    a = r.a
    row = {"stage": a.stage, "step": r.step, "minutes": round(r.elapsed / 60, 2), "lr": lr,
           "strength": round(r.batches.strength(r.step), 3)}
    row.update({k: v / acc["n"] for k, v in acc.items() if k != "n"})
    if r.step % a.val_every == 0 or r.step == a.steps:
        v = validate(r)
        if v is not None:
            row["val"] = v[0]
            if v[1] is not None:
                row["val_sampled_mm"] = v[1]
    log.write(json.dumps(row) + "\n")
    log.flush()
    print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()), flush=True)


def main(argv=None):
    a = parse_args(argv, __doc__.split("\n\n")[0])
    r = setup(a)
    log = open(r.log_path, "a") if r.rank == 0 else None
    for mod in r.parts.values():
        mod.train()
    t_start = t_ckpt = time.time()
    e0, acc = r.elapsed, {}
    while r.step < a.steps:
        lr = learning_rate(a, r.step)
        for group in r.opt.param_groups:
            group["lr"] = lr
        total, info = stage_loss(r, r.batches.draw(r.step))
        r.opt.zero_grad(set_to_none=True)
        total.backward()
        average_gradients(r)
        for group in r.clip_groups:
            torch.nn.utils.clip_grad_norm_(group, a.clip)
        r.opt.step()
        r.step += 1
        r.elapsed = e0 + time.time() - t_start
        for k, v in info.items():
            acc[k] = acc.get(k, 0.0) + v
        acc["n"] = acc.get("n", 0) + 1
        if r.rank == 0 and (r.step % a.log_every == 0 or r.step == a.steps):
            log_row(r, lr, acc, log)
            acc = {}
        stop = a.max_minutes is not None and time.time() - t_start > 60 * a.max_minutes
        if time.time() - t_ckpt > 60 * a.ckpt_minutes or r.step == a.steps or stop:
            checkpoint(r)
            t_ckpt = time.time()
        if stop:
            break
    checkpoint(r)
    if r.distributed:
        torch.distributed.destroy_process_group()


if __name__ == "__main__":
    main()
