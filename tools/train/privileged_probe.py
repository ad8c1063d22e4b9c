#!/usr/bin/env python3
"""Rung 2 of the policy's ladder (issue 36, part A): a privileged policy, open loop.

    python3 tools/train/privileged_probe.py --data DATA [DATA ...] [--steps 20000] [--out R.json]

The same flow-matching head as SPEC §4's policy trunk (hidden 256, 128, 64, SiLU; 10 Euler steps
at act()), trained on the same items and the same loss as train_policy.py, but told what the
latents are meant to carry, exactly: the state (goal − position, velocity, pitch, roll) and
the person's true pelvis position and velocity in the policy frame (make-policy-data's
`pelvis`), with no latents. Beside it, the same head told the state alone (`blind`), as a
control. Both are measured as policy_probe.py measures the shipped policy, on the validation
items (the last --val-windows windows): |u0 − expert u0| and the first-second turn away from
the straight line, with the person in the way and elsewhere.

If the privileged head turns as the expert does where the person is in the way, the policy's
trouble is in what it reads (the latents or their frame); if it under-turns as the shipped
policy does, and no better than the blind head, the cause is in the data, the labels or the
loss. Prints a table and a JSON line (also written to --out).
"""

import argparse
import json
import math
import os
import sys
import time

import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from policy_items import in_the_way  # noqa: E402
from policy_probe import horizontal, turn  # noqa: E402


def load(folders):
    """state, pelvis, controls and window of every item of the folders' shards."""
    from safetensors import safe_open

    parts = {k: [] for k in ("state", "pelvis", "controls", "to_human", "frame_yaw")}
    windows, offset = [], 0
    for folder in folders:
        names = sorted(f for f in os.listdir(folder) if f.startswith("policy-data") and f.endswith(".safetensors"))
        if not names:
            raise SystemExit(f"{folder}: no policy-data shards (run `humanflow make-policy-data`)")
        top = 0
        for f in names:
            with safe_open(os.path.join(folder, f), "pt") as st:
                m = st.metadata() or {}
                if not st.keys():
                    continue
                for k in ("pelvis", "frame_yaw"):
                    if k not in st.keys():
                        raise SystemExit(f"{folder}/{f}: no {k!r} tensor (make-policy-data writes it since issue 36's "
                                         "ladder; make the data again)")
                states = int(m["states"])
                item = st.get_tensor("item")
                windows.append(item // states + offset)
                top = max(top, int(item.max()) // states + 1)
                for k in parts:
                    parts[k].append(st.get_tensor(k).float())
        offset += top
    if not windows:
        raise SystemExit(f"{folders}: no item in the shards")
    out = {k: torch.cat(v) for k, v in parts.items()}
    out["window"] = torch.cat(windows)
    return out


class Head(torch.nn.Module):
    """v(y, t, c): [y, c, sin/cos of t] → 256 → 128 → 64 → len(y), SiLU."""

    def __init__(self, y_len, c_len, hidden=(256, 128, 64)):
        super().__init__()
        dims = [y_len + c_len + 16, *hidden]
        layers = []
        for a, b in zip(dims, dims[1:]):
            layers += [torch.nn.Linear(a, b), torch.nn.SiLU()]
        layers.append(torch.nn.Linear(dims[-1], y_len))
        self.net = torch.nn.Sequential(*layers)
        self.register_buffer("freq", torch.exp(torch.linspace(0, math.log(100.0), 8)))

    def forward(self, y, t, c):
        a = t[:, None] * self.freq[None, :]
        return self.net(torch.cat([y, c, a.sin(), a.cos()], dim=1))


def train(cond, y, tr, steps, seed, log_every=2000):
    """The flow-matching loss of train_policy.py on items `tr`: y(1) a scenario's normalised
    sequence, y(0) ~ N(0, I), t ~ U(0, 1)."""
    torch.manual_seed(seed)
    n, s, ylen = y.shape
    head = Head(ylen, cond.shape[1])
    opt = torch.optim.AdamW(head.parameters(), lr=4e-4, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda k: min(1.0, (k + 1) / 500) * 0.5 * (1 + math.cos(math.pi * min(k, steps) / steps)))
    t0 = time.time()
    for k in range(steps):
        idx = tr[torch.randint(len(tr), (64,))]
        y1 = y[idx, torch.randint(s, (64,))]
        y0 = torch.randn_like(y1)
        t = torch.rand(64)
        yt = (1 - t[:, None]) * y0 + t[:, None] * y1
        loss = ((head(yt, t, cond[idx]) - (y1 - y0)) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        if (k + 1) % log_every == 0:
            print(f"   step {k + 1}/{steps}: loss {loss.item():.3f} ({time.time() - t0:.0f} s)", flush=True)
    return head.eval()


@torch.no_grad()
def act(head, cond, ylen, seed):
    """10 Euler steps from y(0) ~ N(0, I) (SPEC §4's sampler)."""
    g = torch.Generator().manual_seed(seed)
    yv = torch.randn((len(cond), ylen), generator=g)
    for i in range(10):
        t = torch.full((len(cond),), i / 10)
        yv = yv + 0.1 * head(yv, t, cond)
    return yv


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", nargs="+", required=True)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--val-windows", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--out", help="write the JSON here too")
    a = ap.parse_args(argv)
    if a.steps < 1:
        raise SystemExit(f"--steps {a.steps}: train at least 1 step")
    if a.threads:
        torch.set_num_threads(a.threads)
    d = load(a.data)
    cut = torch.unique(d["window"]).sort().values
    if len(cut) <= a.val_windows:
        raise SystemExit(f"{len(cut)} windows: too few to hold out {a.val_windows}")
    val = d["window"] >= cut[-a.val_windows]
    tr, va = torch.nonzero(~val).squeeze(1), torch.nonzero(val).squeeze(1)
    st, pel = d["state"], d["pelvis"]
    n, s, h, c = d["controls"].shape
    flat = d["controls"].reshape(n, s, h * c)
    mean, std = flat[tr].reshape(-1, h * c).mean(0), flat[tr].reshape(-1, h * c).std(0).clamp(min=1e-6)
    y = (flat - mean) / std
    # Conditioning, standardised on the training items.
    def standard(x):
        mu, sd = x[tr].mean(0), x[tr].std(0).clamp(min=1e-6)
        return (x - mu) / sd

    goal = st[:, :3]
    way = in_the_way(goal, d["to_human"])
    expert = d["controls"]
    ex_turn = turn(expert, goal[:, None, :]).mean(1)
    out = {"items": n, "train": len(tr), "validation": len(va), "val_in_the_way": int(way[va].sum()),
           "steps": a.steps, "data": a.data}
    w = way[va]
    for name in ("in_the_way", "elsewhere"):
        m = w if name == "in_the_way" else ~w
        out[f"expert_turn_{name}"] = float(ex_turn[va][m].mean())
    yaw = d["frame_yaw"]
    # The vehicle's limits are per world axis, a box symmetric under quarter turns: where the
    # box lies in the policy frame is the yaw modulo 90°, (cos 4ψ, sin 4ψ).
    four = torch.stack([torch.cos(4 * torch.atan2(yaw[:, 1], yaw[:, 0])),
                        torch.sin(4 * torch.atan2(yaw[:, 1], yaw[:, 0]))], 1)
    heads = {"privileged": torch.cat([st, pel], 1), "blind": st,
             "privileged_yaw": torch.cat([st, pel, four], 1), "blind_yaw": torch.cat([st, four], 1)}
    out["heads"] = list(heads)
    for name, raw in heads.items():
        cond = standard(raw)
        print(f"{name}: training {a.steps} steps on {len(tr)} items", flush=True)
        head = train(cond, y, tr, a.steps, a.seed)
        u = (act(head, cond[va], h * c, a.seed) * std + mean).reshape(len(va), h, c)
        err = (u[:, 0] - expert[va, 0, 0]).abs().mean(1)
        tu = turn(u, goal[va])
        # The angle between the horizontal accelerations u0 asks for (θʳ, −φʳ), degrees.
        hp, he = horizontal(u[:, 0]), horizontal(expert[va, 0, 0])
        ang = torch.rad2deg(torch.atan2(hp[:, 1], hp[:, 0]) - torch.atan2(he[:, 1], he[:, 0]))
        ang = ((ang + 180) % 360 - 180).abs()
        for part in ("in_the_way", "elsewhere"):
            m = w if part == "in_the_way" else ~w
            out[f"{name}_u0_error_{part}"] = float(err[m].mean())
            out[f"{name}_turn_{part}"] = float(tu[m].mean())
            out[f"{name}_u0_angle_p50_{part}"] = float(ang[m].median())
    print(f"validation: {len(va)} items, {out['val_in_the_way']} with the person in the way")
    print("| head | u0 error in the way | elsewhere | u0 direction off (p50) in the way | elsewhere | turn in the way | elsewhere |")
    print("|---|---|---|---|---|---|---|")
    for name in heads:
        print(f"| {name} | {out[f'{name}_u0_error_in_the_way']:.3f} | {out[f'{name}_u0_error_elsewhere']:.3f} | "
              f"{out[f'{name}_u0_angle_p50_in_the_way']:.1f}° | {out[f'{name}_u0_angle_p50_elsewhere']:.1f}° | "
              f"{out[f'{name}_turn_in_the_way']:.3f} | {out[f'{name}_turn_elsewhere']:.3f} |")
    print(f"| expert | | | | | {out['expert_turn_in_the_way']:.3f} | {out['expert_turn_elsewhere']:.3f} |")
    print(json.dumps(out))
    if a.out:
        with open(a.out, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
