#!/usr/bin/env python3
"""Why the policy flies into a person (issue 36, part A): a ladder of cheap measurements on
the policy's own training data, from what the data holds to what the policy reads.

    python3 tools/train/policy_probe.py --data DATA [DATA ...] --policy POLICY [--val-windows 40]

DATA are folders of `humanflow make-policy-data` shards; POLICY a run's model.pt or an engine
file (.safetensors[.gz]). Validation items are the last --val-windows windows, as in
train_policy.py. The rungs:
1. data: the share of items with the person in the way (the straight line from the MAV to its
   goal passes within 1 m of the pelvis, which lies between them), and how far the expert's
   first second of controls turns away from that line there and elsewhere;
2. fit: act() (10 Euler steps, the engine's sampler) against the expert on validation, in the
   way and elsewhere: |u0 - expert u0| and the turn of the first second;
3. sensitivity: how much act() moves when z_noisy (what the policy knows of the person) is
   swapped with another item's, against when the goal is;
4. representation: how well the vector from the MAV to the person is read linearly (ridge) from
   z_noisy, from z_S and from z_canonical (E_B in the person's own frame, which should hold no
   position): R^2 on validation.
Prints one table per rung, and a JSON line with every number.
"""

import argparse
import json
import os
import sys

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, ".."))

from humanflow_ref import HumanFlow, policy_act  # noqa: E402
from motion_train.engine_files import read_engine_file  # noqa: E402
from policy_items import in_the_way, load_shards  # noqa: E402


def load_policy(path):
    if path.endswith(".pt"):
        ck = torch.load(path, map_location="cpu", weights_only=False)
        cfg, sd = ck["config"], ck.get("state_dict", ck.get("model"))
    else:
        meta, sd = read_engine_file(path)
        cfg = json.loads(meta["config"])
    model = HumanFlow(cfg)
    model.load_state_dict(sd, strict=False)
    return model.eval(), cfg


def horizontal(controls):
    """The horizontal acceleration a command asks for, over g: (θʳ, −φʳ) of [τ, θʳ, φʳ]
    (ẍ = gθ, ÿ = −gφ in navigation/src/mav.rs), `[..., 2]`."""
    return torch.stack([controls[..., 1], -controls[..., 2]], dim=-1)


def turn(controls, goal):
    """Mean over the first 10 steps of the commanded horizontal acceleration (over g) across
    the goal's horizontal bearing (controls [..., T, 3] = [τ, θʳ, φʳ] in the policy frame;
    goal [..., 3])."""
    g = goal[..., :2] / goal[..., :2].norm(dim=-1, keepdim=True).clamp(min=1e-6)
    across = torch.stack([-g[..., 1], g[..., 0]], dim=-1)
    return (horizontal(controls[..., :10, :]) * across[..., None, :]).sum(-1).abs().mean(-1)


def ridge_r2(x_tr, y_tr, x_va, y_va, lam=10.0):
    mu, sd = x_tr.mean(0), x_tr.std(0) + 1e-6
    a, b = (x_tr - mu) / sd, (x_va - mu) / sd
    ym = y_tr.mean(0)
    w = np.linalg.solve(a.T @ a + lam * len(a) * np.eye(a.shape[1]) / a.shape[1], a.T @ (y_tr - ym))
    pred = b @ w + ym
    return float(1 - ((pred - y_va) ** 2).sum() / ((y_va - y_va.mean(0)) ** 2).sum())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", nargs="+", required=True)
    ap.add_argument("--policy", required=True)
    ap.add_argument("--val-windows", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    data, files, _ = load_shards(a.data, human_position=True)
    model, cfg = load_policy(a.policy)
    if cfg["policy"].get("human_position", False):
        raise SystemExit(f"{a.policy}: a human_position policy; this probe reads the SPEC form")
    window = data["window"]
    cut = torch.unique(window).sort().values
    if len(cut) <= a.val_windows:
        raise SystemExit(f"{len(cut)} windows: too few to hold out {a.val_windows}")
    val = window >= cut[-a.val_windows]
    tr_idx, va_idx = torch.nonzero(~val).squeeze(1), torch.nonzero(val).squeeze(1)
    st, hum = data["state"].float(), data["to_human"].float()
    goal = st[:, :3]
    in_way = in_the_way(goal, hum)
    expert = data["controls"].float()  # [n, S, T, 3]
    expert_turn = turn(expert, goal[:, None, :]).mean(1)
    out = {"items": len(st), "train": len(tr_idx), "validation": len(va_idx), "shards": len(files)}
    out["in_the_way_share"] = float(in_way.float().mean())
    out["expert_turn_in_the_way"] = float(expert_turn[in_way].mean())
    out["expert_turn_elsewhere"] = float(expert_turn[~in_way].mean())
    print("1. data")
    print(f"   {out['items']} items; the person in the way in {100 * out['in_the_way_share']:.1f} %")
    print(f"   expert's turn over the first second: {out['expert_turn_in_the_way']:.3f} in the way, "
          f"{out['expert_turn_elsewhere']:.3f} elsewhere")

    torch.manual_seed(a.seed)
    p = cfg["policy"]

    @torch.no_grad()
    def act(idx, zn=None, gl=None):
        s = st[idx]
        y0 = torch.randn((len(idx), p["controls"] * p["horizon"]),
                         generator=torch.Generator().manual_seed(a.seed))
        return policy_act(model, data["z_noisy"][idx].float() if zn is None else zn,
                          data["z_scene"][idx].float(), s[:, :3] if gl is None else gl,
                          s[:, 3:6], s[:, 6], s[:, 7], y0, None)

    u = act(va_idx)  # [n, T, 3]
    ex = expert[va_idx]
    u0_err = (u[:, 0, :] - ex[:, 0, 0, :]).abs().mean(1)
    pol_turn = turn(u, goal[va_idx])
    w = in_way[va_idx]
    out["val_in_the_way"] = int(w.sum())
    for name, m in (("in_the_way", w), ("elsewhere", ~w)):
        out[f"u0_error_{name}"] = float(u0_err[m].mean()) if m.any() else None
        out[f"policy_turn_{name}"] = float(pol_turn[m].mean()) if m.any() else None
        out[f"expert_turn_val_{name}"] = float(expert_turn[va_idx][m].mean()) if m.any() else None
    print("2. fit on validation (policy vs expert)")
    print(f"   {len(va_idx)} items, {out['val_in_the_way']} with the person in the way")
    for name in ("in_the_way", "elsewhere"):
        if out[f"u0_error_{name}"] is not None:
            print(f"   {name:11s} |u0 - expert u0| {out[f'u0_error_{name}']:.3f}; first-second turn "
                  f"policy {out[f'policy_turn_{name}']:.3f}, expert {out[f'expert_turn_val_{name}']:.3f}")

    perm = va_idx[torch.randperm(len(va_idx), generator=torch.Generator().manual_seed(a.seed + 1))]
    du_z = (act(va_idx, zn=data["z_noisy"][perm].float()) - u).abs().mean()
    du_g = (act(va_idx, gl=goal[perm]) - u).abs().mean()
    spread = (ex - ex.mean(1, keepdim=True)).abs().mean()
    out.update({"delta_swap_z_noisy": float(du_z), "delta_swap_goal": float(du_g),
                "expert_scenario_spread": float(spread)})
    print("3. sensitivity of act() (mean |change| of the controls)")
    print(f"   z_noisy of another item: {du_z:.3f}; goal of another item: {du_g:.3f}; "
          f"(the expert's own spread over its scenarios: {spread:.3f})")

    y_tr, y_va = hum[tr_idx].numpy().astype(np.float64), hum[va_idx].numpy().astype(np.float64)
    print("4. the vector to the person, read linearly (ridge), R^2 on validation")
    for key in ("z_noisy", "z_scene", "z_canonical"):
        x = data[key].float().reshape(len(st), -1).numpy().astype(np.float64)
        # Token means keep the probe small and well posed (3,000 features on a few thousand items).
        if x.shape[1] > 512:
            x = data[key].float().reshape(len(st), -1, data[key].shape[-1]).mean(1).numpy().astype(np.float64)
        r2 = ridge_r2(x[tr_idx], y_tr, x[va_idx], y_va)
        out[f"r2_to_human_from_{key}"] = r2
        print(f"   from {key:12s} {r2:.3f}")
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
