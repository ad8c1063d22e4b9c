"""A run's checkpoint (model, optimizer, step; and model.pt for tools/export.py) and the
training record its exports carry."""

import json
import os

import torch

from .engine_files import export, hold_frozen
from .norm import folded_state
from .plots import plot_losses
from .stages import STAGES


def save(r):
    """The stage's checkpoint and model.pt (SPEC §8), written atomically by rank 0, and the
    loss curves."""
    if r.rank != 0:
        return
    a = r.a
    ck = {"model": r.model.state_dict(), "optimizer": r.opt.state_dict(), "step": r.step,
          "elapsed": r.elapsed, "config": r.cfg, "args": vars(a), "norm": r.norm}
    torch.save(ck, r.ckpt_path + ".tmp")
    os.replace(r.ckpt_path + ".tmp", r.ckpt_path)
    folded = folded_state(r.model, {k: v.cpu() for k, v in r.norm.items() if k != "latent_var"})
    torch.save({"state_dict": hold_frozen(folded, r.held, r.frozen, a.run), "config": r.cfg},
               os.path.join(a.run, "model.pt.tmp"))
    os.replace(os.path.join(a.run, "model.pt.tmp"), os.path.join(a.run, "model.pt"))
    plot_losses(r.log_path, os.path.join(a.run, f"{a.stage}-loss.png"), a.stage)


def record(r):
    """The training record stored with exported weights: every stage trained so far."""
    a = r.a
    stages = {}
    for st in STAGES:
        path = os.path.join(a.run, f"{st}.pt")
        if st == a.stage:
            stages[st] = {"steps": r.step, "minutes": round(r.elapsed / 60, 1), "args": vars(a)}
        elif os.path.exists(path):
            ck = torch.load(path, map_location="cpu", weights_only=True)
            stages[st] = {"steps": ck["step"], "minutes": round(ck.get("elapsed", 0) / 60, 1), "args": ck.get("args")}
    return json.dumps({"trainer": "tools/train/train.py", "stages": stages,
                       "data": sorted(set([os.path.abspath(a.data)])),
                       # What --resume-from-export needs to undo the folding.
                       "norm": {k: [float(x) for x in v.reshape(-1)] for k, v in r.norm.items()}})


def checkpoint(r):
    """save, and with --export the engine file of the latest weights."""
    save(r)
    if r.rank == 0 and r.a.export:
        export(r.a.run, r.a.export, record(r))
