#!/usr/bin/env python3
"""Train the flow-matching MAV policy (SPEC §4) on the shards of `humanflow make-policy-data`.

    python tools/train/train_policy.py --data out/policy-data --run runs/policy \\
        --export weights/humanflow-policy.safetensors.gz

Each item holds what the policy reads (z_noisy, z_S, the state: goal − position, velocity,
pitch, roll; all in the policy frame of navigation/src/policy_frame.rs) and the scenario MPC's
control sequences of its S scenarios. Every scenario's sequence is a sample of the expert's
distribution (they share u₀): a step draws a batch of items and one scenario of each, and
regresses the flow-matching velocity: y(1) the normalised sequence, y(0) ~ N(0, I),
t ~ U(0, 1), y(t) = (1 − t)·y(0) + t·y(1), loss ‖v(y(t), t, o) − (y(1) − y(0))‖².
`policy_norm` (mean and std of every control of the sequence) comes from the training items.

Validation: the items of the last --val-windows windows (items of one window share its scene),
never trained on; the loss is reported every --val-every steps, and, on the latest weights, the
error of the 10-step Euler act() (SPEC §4) against the expert's nearest scenario, the same
sampler the engine runs.

A run folder holds `config.json`, `policy.pt` (model, optimizer, step: every --ckpt-minutes and
at the end; a restart resumes from it), `log.jsonl`, `policy-loss.png`, and with --export the
engine file. AdamW; the paper used lr 4e-5 at batch 64. `--device cuda` trains the same on a GPU.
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

from humanflow_ref import HumanFlow, policy_act  # noqa: E402
from humanflow_ref.config import FORMAT_VERSION, default_config, small_config  # noqa: E402

sys.path.insert(0, HERE)
from motion_train.engine_files import export  # noqa: E402  (the same export step as the motion model's)
from motion_train.plots import draw_loss_log  # noqa: E402
from policy_items import in_the_way, load_shards, person_decides  # noqa: E402


def presets():
    """Policy configs by name: `paper` (SPEC §4) and `tiny` (for tests)."""
    return {"paper": default_config()["policy"], "tiny": small_config()["policy"]}


def motion_weights_of(folders):
    """The motion model the folders' data came from: the digests (`content_sha256` of the
    decompressed file where the run recorded it, `sha256` of the file, and
    `latent_inputs_sha256` of E_B, E_S and the mean pose where every manifest has it) that
    the `run-*.json` manifests of make-policy-data give. Data of two motion models is refused:
    the latents of models of the same shapes still differ, so mixing them would train on both
    (unless both manifests give the same latent-input digest: those models' latents are the
    same). None where no folder has a manifest (said on stdout); the policy's record then
    names none and `humanflow fly` says it cannot check it."""
    # (folder/manifest, content digest, file digest, latent-input digest; each or None)
    seen = []
    for folder in folders:
        names = sorted(f for f in os.listdir(folder) if f.startswith("run-") and f.endswith(".json"))
        if not names:
            print(f"note: {folder} has no run-*.json manifest, so the motion weights of its data are not known",
                  flush=True)
        for f in names:
            path = os.path.join(folder, f)
            try:
                m = json.load(open(path))
            except (OSError, ValueError) as e:
                raise SystemExit(f"{path}: not a readable make-policy-data manifest ({e})")
            if m.get("format") != "humanflow-policy-data-run":
                continue
            seen.append((path, m.get("weights_content_sha256"), m.get("weights_sha256"),
                         m.get("weights_latent_inputs_sha256")))
    if not seen:
        return None
    first = seen[0]
    for other in seen[1:]:
        if first[3] and other[3]:
            # Two motion models with the same E_B, E_S and mean pose give the same latents.
            same = first[3] == other[3]
        elif first[1] and other[1]:
            same = first[1] == other[1]
        else:
            same = first[2] is not None and first[2] == other[2]
        if not same:
            raise SystemExit(f"{first[0]} and {other[0]} come from different motion weights "
                             f"(SHA-256 {first[1] or first[2]} and {other[1] or other[2]}): their latents differ, "
                             "so one policy cannot be trained on both; make the data again on one motion model")
    content = next((c for _, c, _, _ in seen if c), None)
    out = {"content_sha256": content, "sha256": first[2]}
    latent = [x[3] for x in seen]
    if all(latent):
        out["latent_inputs_sha256"] = latent[0]
    return out


def pad_past_joints(past, width):
    """The past-joints ablation's tokens `[n, T', 88]` zero-padded to the policy's token width,
    as the engine pads them (PolicyFrame::past_joint_tokens)."""
    n, tokens, f = past.shape
    if width < f:
        raise SystemExit(f"--past-joints: z_scene has {width} features, fewer than the {f} of a past-joints "
                         "token (22 joints × 3 and their mask); the token MLP reads both, so the motion "
                         "model's latent width must be at least that")
    return torch.cat([past, past.new_zeros(n, tokens, width - f)], dim=2)


def widths(flag, text):
    """A comma-separated list of layer widths (--hidden, --token-mlp), each a positive integer."""
    try:
        out = [int(x) for x in text.split(",")]
    except ValueError:
        out = []
    if not out or min(out) < 1:
        raise SystemExit(f"{flag} {text!r}: give layer widths as positive integers separated by commas, e.g. 256,128,64")
    return out


def config_for(preset, data, human_position=False, past_joints=False, hidden=None, token_mlp=None):
    p = dict(presets()[preset])
    if hidden is not None:
        p["hidden"] = hidden
    if token_mlp is not None:
        p["token_mlp"] = token_mlp
    if human_position:
        p["human_position"] = True
    if past_joints:
        p["conditioning"] = "past_joints"
    n, tokens, d = data["z_noisy"].shape
    if data["z_scene"].shape[1] != d:
        raise SystemExit(f"z_scene has {data['z_scene'].shape[1]} features, z_noisy {d}: the policy's "
                         "token MLPs read both (SPEC §4), so they must agree")
    _, s, horizon, controls = data["controls"].shape
    p.update({"latent_dim": d, "latent_tokens": tokens, "horizon": horizon, "controls": controls})
    return {"format_version": FORMAT_VERSION, "joint_order": default_config()["joint_order"], "policy": p}


def plot_losses(log_path, out_png):
    draw_loss_log(
        log_path, out_png, lambda r: True,
        [("loss", "train flow-matching loss", "-"), ("val", "validation flow-matching loss", "k.-")],
        ("val_act_u0", "validation act(): |u₀ − expert u₀| (right axis)",
         "mean abs error of u₀ (τ m/s², θʳ/φʳ rad)"),
        "loss (normalised controls²)", "HumanFlow MAV policy, flow matching")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True, nargs="+", help="folder(s) of make-policy-data shards")
    ap.add_argument("--run-dir", "--run", dest="run", required=True)
    ap.add_argument("--preset", default="paper", choices=list(presets()))
    ap.add_argument("--human-position", action="store_true",
                    help="this project's extension of SPEC §4: the state gains the vector from the MAV to the "
                         "human and z_noisy is E_B of the canonical window (navigation/src/policy_frame.rs)")
    ap.add_argument("--past-joints", action="store_true",
                    help="the paper's 'past joints' ablation: the policy reads the observed joints in the policy "
                         "frame (make-policy-data's past_joints tensor, zero-padded) instead of E_B's latents")
    ap.add_argument("--hidden", metavar="W,W,…",
                    help="widths of the velocity MLP's hidden layers (default: the preset's; SPEC §4: 256,128,64)")
    ap.add_argument("--token-mlp", metavar="W,W,…",
                    help="widths of the token MLP's layers, the last one per token (default: the preset's; SPEC §4: 64,32,8)")
    ap.add_argument("--decides-weight", type=float, default=1.0, metavar="W",
                    help="weight of the training items whose label the person decides (each data folder's "
                         "replay.json from `make-policy-data --replay`: the straight flight at the expert's pace "
                         "would come within the clearance), against 1 for the others; validation stays unweighted")
    ap.add_argument("--in-the-way-weight", type=float, default=1.0, metavar="W",
                    help="weight of the training items with the person in the way (policy_items.in_the_way) "
                         "in the flow-matching loss, against 1 for the others; validation stays unweighted")
    ap.add_argument("--steps", type=int, default=40000)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--lr", type=float, default=4e-4)
    ap.add_argument("--weight-decay", type=float, default=1e-4)
    ap.add_argument("--warmup", type=int, default=500)
    ap.add_argument("--val-windows", type=int, default=40, help="last windows held out for validation")
    ap.add_argument("--ckpt-minutes", type=float, default=5.0)
    ap.add_argument("--log-every", type=int, default=200)
    ap.add_argument("--val-every", type=int, default=2000)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--export", help="engine file to write from the latest weights (tools/export.py)")
    ap.add_argument("--max-minutes", type=float, default=None, help="stop (with a checkpoint) after this long")
    a = ap.parse_args(argv)
    if a.threads:
        torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    # Flags are checked before the run folder is made and the data read.
    hidden = widths("--hidden", a.hidden) if a.hidden is not None else None
    token_mlp = widths("--token-mlp", a.token_mlp) if a.token_mlp is not None else None
    if not (math.isfinite(a.in_the_way_weight) and a.in_the_way_weight > 0):
        raise SystemExit(f"--in-the-way-weight {a.in_the_way_weight}: a weight > 0")
    if not (math.isfinite(a.decides_weight) and a.decides_weight > 0):
        raise SystemExit(f"--decides-weight {a.decides_weight}: a weight > 0")
    if a.decides_weight != 1.0 and a.in_the_way_weight != 1.0:
        raise SystemExit("--decides-weight and --in-the-way-weight exclude each other (one weighting a run)")
    os.makedirs(a.run, exist_ok=True)
    if a.human_position and a.past_joints:
        raise SystemExit("--human-position and --past-joints exclude each other (past joints already say where the human is)")
    weighted = a.in_the_way_weight != 1.0 or a.decides_weight != 1.0
    data, files, meta = load_shards(a.data, a.human_position, a.past_joints, to_human=weighted,
                                    origins=a.decides_weight != 1.0)
    if a.decides_weight != 1.0:
        decided = person_decides(a.data, data)
        print(f"the person decides the label of {int(decided.sum())} of {len(decided)} items "
              f"(weight {a.decides_weight})")
        item_weight = torch.where(decided, a.decides_weight, 1.0)
        data.pop("folder")
        data.pop("stored_item")
        if not a.human_position:
            data.pop("to_human")
    elif weighted:
        # Computed before --human-position moves to_human into the state.
        way = in_the_way(data["state"][:, :3], data["to_human"])
        item_weight = torch.where(way, a.in_the_way_weight, 1.0)
        if not a.human_position:
            data.pop("to_human")
    motion_weights = motion_weights_of(a.data)
    if a.human_position:
        data["z_noisy"] = data.pop("z_canonical")
        data["state"] = torch.cat([data["state"], data.pop("to_human")], dim=1)
    if a.past_joints:
        data["z_noisy"] = pad_past_joints(data.pop("past_joints"), data["z_scene"].shape[1])
    cfg = config_for(a.preset, data, a.human_position, a.past_joints, hidden, token_mlp)
    cfg_path = os.path.join(a.run, "config.json")
    if os.path.exists(cfg_path):
        if json.load(open(cfg_path)) != cfg:
            raise SystemExit(f"{cfg_path} holds another config than the data, preset and flags give")
    else:
        json.dump(cfg, open(cfg_path, "w"), indent=1)
    p = cfg["policy"]
    dev = torch.device(a.device)

    # Split by window: items of one window share its scene and its human.
    window = data["window"]
    cut = torch.unique(window).sort().values
    if len(cut) <= a.val_windows:
        raise SystemExit(f"{len(cut)} windows of data: too few to hold out {a.val_windows} (--val-windows)")
    val_from = cut[-a.val_windows]
    val = window >= val_from
    train_idx = torch.nonzero(~val).squeeze(1)
    val_idx = torch.nonzero(val).squeeze(1)
    n_items, n_s = data["controls"].shape[:2]
    flat = data["controls"].reshape(n_items, n_s, -1).double()
    y_mean = flat[train_idx].reshape(-1, flat.shape[2]).mean(0).float()
    y_std = flat[train_idx].reshape(-1, flat.shape[2]).std(0).clamp(min=1e-4).float()
    print(f"{len(files)} shards, {n_items} items ({len(train_idx)} train, {len(val_idx)} validation), "
          f"{n_s} scenarios each", flush=True)

    model = HumanFlow(cfg).to(dev)
    model.policy_norm.y_mean.copy_(y_mean)
    model.policy_norm.y_std.copy_(y_std)
    opt = torch.optim.AdamW(model.policy.parameters(), lr=a.lr, weight_decay=a.weight_decay)
    ckpt_path = os.path.join(a.run, "policy.pt")
    step, elapsed = 0, 0.0
    if os.path.exists(ckpt_path):
        ck = torch.load(ckpt_path, map_location=dev, weights_only=False)
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        step, elapsed = ck["step"], ck["elapsed"]
        print(f"resumed {ckpt_path} at step {step}", flush=True)

    zn, zs, st = data["z_noisy"].to(dev), data["z_scene"].to(dev), data["state"].to(dev)
    y_all = ((flat.float() - y_mean) / y_std).to(dev)  # [n, S, 3T]
    gen = torch.Generator(device="cpu").manual_seed(a.seed + step)

    def inputs(idx):
        """z_noisy, z_S, goal, velocity, pitch, roll (and to_human) of items `idx`."""
        s = st[idx]
        return (zn[idx], zs[idx], s[:, :3], s[:, 3:6], s[:, 6], s[:, 7])

    def to_human(idx):
        return st[idx][:, 8:11] if p.get("human_position", False) else None

    def cond_of(idx):
        return model.policy.condition(*inputs(idx), to_human(idx))

    def fm_loss(idx, g, train=True):
        c = cond_of(idx)
        pick = torch.randint(0, n_s, (len(idx),), generator=g).to(dev)
        y1 = y_all[idx, pick]
        y0 = torch.randn(y1.shape, generator=g).to(dev)
        t = torch.rand(len(idx), generator=g).to(dev)
        yt = (1 - t[:, None]) * y0 + t[:, None] * y1
        v = model.policy(c, yt, t)
        err = (v - (y1 - y0)).pow(2).mean(dim=1)
        if not weighted or not train:
            return err.mean()
        w = item_weight[idx].to(dev)
        return (w * err).sum() / w.sum()

    @torch.no_grad()
    def validate():
        model.eval()
        g = torch.Generator(device="cpu").manual_seed(12345)
        losses = []
        for i in range(0, len(val_idx), 512):
            losses.append(float(fm_loss(val_idx[i:i + 512], g, train=False)))
        # The engine's sampler: 10 Euler steps from y(0) ~ N(0, I), de-normalised.
        idx = val_idx[:512]
        y0 = torch.randn((len(idx), p["controls"] * p["horizon"]), generator=g).to(dev)
        u = policy_act(model, *inputs(idx), y0, to_human(idx))
        expert = data["controls"][idx.cpu()].to(dev)  # [n, S, T, 3]
        u0_err = (u[:, 0, :] - expert[:, 0, 0, :]).abs().mean()
        seq = (u[:, None] - expert).abs().mean(dim=(2, 3)).min(dim=1).values.mean()
        model.train()
        return float(np.mean(losses)), float(u0_err), float(seq)

    def save():
        ck = {"model": model.state_dict(), "optimizer": opt.state_dict(), "step": step, "elapsed": elapsed,
              "config": cfg, "args": vars(a)}
        torch.save(ck, ckpt_path + ".tmp")
        os.replace(ckpt_path + ".tmp", ckpt_path)
        torch.save({"state_dict": {k: v.cpu() for k, v in model.state_dict().items()}, "config": cfg},
                   os.path.join(a.run, "model.pt.tmp"))
        os.replace(os.path.join(a.run, "model.pt.tmp"), os.path.join(a.run, "model.pt"))
        plot_losses(log_path, os.path.join(a.run, "policy-loss.png"))

    def record():
        return json.dumps({"trainer": "tools/train/train_policy.py",
                           "stages": {"policy": {"steps": step, "minutes": round(elapsed / 60, 1), "args": vars(a)}},
                           "data": {"folders": [os.path.abspath(d) for d in a.data], "shards": len(files), "items": int(n_items),
                                    "train_items": int(len(train_idx)), "val_items": int(len(val_idx)),
                                    "scenarios": int(n_s), "motion_weights": motion_weights}})

    log_path = os.path.join(a.run, "log.jsonl")
    log = open(log_path, "a")
    model.train()
    t_start, t_ckpt, saved = time.time(), time.time(), None
    e0 = elapsed
    acc, nacc = 0.0, 0
    while step < a.steps:
        lr = a.lr * min(1.0, (step + 1) / a.warmup) * 0.5 * (1 + math.cos(math.pi * step / a.steps))
        for group in opt.param_groups:
            group["lr"] = lr
        idx = train_idx[torch.randint(0, len(train_idx), (a.batch,), generator=gen)]
        loss = fm_loss(idx, gen)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        step += 1
        elapsed = e0 + time.time() - t_start
        acc += loss.item()
        nacc += 1
        if step % a.log_every == 0 or step == a.steps:
            row = {"step": step, "minutes": round(elapsed / 60, 2), "lr": lr, "loss": acc / nacc}
            acc, nacc = 0.0, 0
            if step % a.val_every == 0 or step == a.steps:
                v, u0, seq = validate()
                row.update({"val": v, "val_act_u0": u0, "val_act_seq": seq})
            log.write(json.dumps(row) + "\n")
            log.flush()
            print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()), flush=True)
        stop = a.max_minutes is not None and time.time() - t_start > 60 * a.max_minutes
        if time.time() - t_ckpt > 60 * a.ckpt_minutes or step == a.steps or stop:
            save()
            t_ckpt, saved = time.time(), step
            if a.export:
                export(a.run, a.export, record())
        if stop:
            break
    # A run resumed at its last step trains nothing: it still writes the checkpoint and the
    # export (with the record of the data as it is now).
    if saved != step:
        save()
        if a.export:
            export(a.run, a.export, record())


if __name__ == "__main__":
    main()
