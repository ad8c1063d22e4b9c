"""The training material (`humanflow make-train-data`'s shards) and the batches drawn from it."""

import math
import os

import numpy as np
import torch
from safetensors.numpy import load_file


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
