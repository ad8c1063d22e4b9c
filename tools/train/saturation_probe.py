#!/usr/bin/env python3
"""Rung 4 of the policy's ladder (issue 36, part A): why the policy's commands leave the
vehicle's limits while the expert's do not.

    python3 tools/train/saturation_probe.py --fly FLY.json [--data DATA ... --policy POLICY]

FLY.json is a `humanflow fly` record (its flights hold every step's command as the planner gave
it, before the vehicle saturated it). Per planner row: the share of steps whose command left the
limits, by component (thrust τ, pitch θʳ, roll φʳ, in the world), how far beyond (p50 / p95 of
the excess), and the share of steps flown faster than the expert's 3 m/s on an axis.

With --data (make-policy-data folders) and --policy, the same in the policy frame on the
validation items (the last --val-windows windows): the expert's labels against the policy's
act() (10 Euler steps) on the same items, for u0 and for the whole sequence: thrust beyond its
bounds, and the tilt vector's length beyond the 25° a world axis allows (a world box corner is
25°·√2 in any frame). Prints tables and a JSON line.
"""

import argparse
import json
import math
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, ".."))

THRUST = 4.0
TILT = math.radians(25.0)
SPEED = 3.0


def fly_rows(path):
    d = json.load(open(path))
    out = []
    for row in d["flights"]:
        cmds, speeds = [], []
        for ep in row["episodes"]:
            if "commands" not in ep:
                raise SystemExit(f"{path}: no commands in the flights (a record of a fly from before they were stored)")
            cmds += ep["commands"]
            p = np.asarray(ep["path"], dtype=np.float64)
            if len(p) > 1:
                speeds.append(np.abs(np.diff(p, axis=0)) / 0.1)
        c = np.asarray(cmds, dtype=np.float64).reshape(-1, 3)
        if len(c) == 0:
            raise SystemExit(f"{path}: row {row['planner']!r} flew no step")
        v = np.concatenate(speeds) if speeds else np.zeros((0, 3))
        lim = np.array([THRUST, TILT, TILT])
        excess = np.abs(c) - lim
        over = excess > 1e-6
        r = {"planner": row["planner"], "steps": len(c), "saturated": float(over.any(1).mean())}
        for k, name in enumerate(("thrust", "pitch", "roll")):
            r[f"{name}_share"] = float(over[:, k].mean())
            e = excess[over[:, k], k]
            r[f"{name}_excess_p50"] = float(np.median(e)) if len(e) else 0.0
            r[f"{name}_excess_p95"] = float(np.percentile(e, 95)) if len(e) else 0.0
        r["faster_than_3_on_an_axis"] = float((v[:, :2].max(1) > SPEED + 1e-6).mean()) if len(v) else 0.0
        r["speed_p50"] = float(np.median(np.linalg.norm(v, axis=1))) if len(v) else 0.0
        out.append(r)
    return out


def frame_stats(u):
    """u [n, T, 3] in the policy frame: shares beyond the thrust bound and beyond 25° and 25°·√2
    of tilt, for u0 and for every step."""
    tilt = np.hypot(u[..., 1], u[..., 2])
    res = {}
    for name, part in (("u0", (slice(None), 0)), ("all", (slice(None), slice(None)))):
        res[f"{name}_thrust_beyond"] = float((np.abs(u[part][..., 0]) > THRUST + 1e-4).mean())
        res[f"{name}_thrust_at_bound"] = float((np.abs(u[part][..., 0]) > THRUST - 0.05).mean())
        res[f"{name}_tilt_beyond_25"] = float((tilt[part] > TILT + 1e-4).mean())
        res[f"{name}_tilt_beyond_corner"] = float((tilt[part] > TILT * math.sqrt(2) + 1e-4).mean())
        res[f"{name}_tilt_p95_deg"] = float(np.degrees(np.percentile(tilt[part], 95)))
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fly", required=True)
    ap.add_argument("--data", nargs="+")
    ap.add_argument("--policy")
    ap.add_argument("--val-windows", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    if bool(a.data) != bool(a.policy):
        raise SystemExit("--data and --policy go together (the labels and the policy's act() on them)")
    out = {"fly": os.path.basename(a.fly), "rows": fly_rows(a.fly)}
    print("| planner | steps | saturated | τ (share, excess p50/p95) | θʳ | φʳ | steps > 3 m/s on an axis | speed p50 |")
    print("|---|---|---|---|---|---|---|---|")
    for r in out["rows"]:
        cells = [f"{100 * r[f'{n}_share']:.1f} % ({r[f'{n}_excess_p50']:.3f} / {r[f'{n}_excess_p95']:.3f})"
                 for n in ("thrust", "pitch", "roll")]
        print(f"| {r['planner']} | {r['steps']} | {100 * r['saturated']:.1f} % | " + " | ".join(cells)
              + f" | {100 * r['faster_than_3_on_an_axis']:.1f} % | {r['speed_p50']:.2f} m/s |")
    if a.data:
        import torch
        from humanflow_ref import policy_act
        from policy_items import load_shards
        from policy_probe import load_policy

        data, _, _ = load_shards(a.data)
        model, cfg = load_policy(a.policy)
        window = data["window"]
        cut = torch.unique(window).sort().values
        if len(cut) <= a.val_windows:
            raise SystemExit(f"{len(cut)} windows: too few to hold out {a.val_windows}")
        va = torch.nonzero(window >= cut[-a.val_windows]).squeeze(1)
        st = data["state"][va].float()
        p = cfg["policy"]
        y0 = torch.randn((len(va), p["controls"] * p["horizon"]), generator=torch.Generator().manual_seed(a.seed))
        with torch.no_grad():
            u = policy_act(model, data["z_noisy"][va].float(), data["z_scene"][va].float(), st[:, :3], st[:, 3:6],
                           st[:, 6], st[:, 7], y0, None).numpy()
        ex = data["controls"][va].float().numpy()  # [n, S, T, 3]
        out["expert"] = frame_stats(ex.reshape(-1, ex.shape[2], 3))
        out["policy"] = frame_stats(u)
        print(f"\npolicy frame, {len(va)} validation items (expert: every scenario's sequence)")
        print("| | τ beyond ±4 (u0 / all) | τ within 0.05 of ±4 | tilt > 25° | tilt > 25°·√2 | tilt p95 |")
        print("|---|---|---|---|---|---|")
        for who in ("expert", "policy"):
            s = out[who]
            print(f"| {who} | {100 * s['u0_thrust_beyond']:.1f} / {100 * s['all_thrust_beyond']:.1f} % | "
                  f"{100 * s['u0_thrust_at_bound']:.1f} / {100 * s['all_thrust_at_bound']:.1f} % | "
                  f"{100 * s['u0_tilt_beyond_25']:.1f} / {100 * s['all_tilt_beyond_25']:.1f} % | "
                  f"{100 * s['u0_tilt_beyond_corner']:.1f} / {100 * s['all_tilt_beyond_corner']:.1f} % | "
                  f"{s['u0_tilt_p95_deg']:.1f}° / {s['all_tilt_p95_deg']:.1f}° |")
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
