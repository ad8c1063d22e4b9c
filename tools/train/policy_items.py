"""The policy's training items (`humanflow make-policy-data`'s shards) and which of them have
the person in the way; read by train_policy.py and policy_probe.py."""

import os

import numpy as np
import torch
from safetensors import safe_open


def in_the_way(goal, to_human):
    """Items whose person stands in the way: the pelvis within 1 m (horizontally) of the
    segment from the MAV to its goal, and more than 0.3 m from either end. `goal` and
    `to_human` are `[n, 3]`, both from the MAV (the state's goal and the vector to the human)."""
    g2, h2 = goal[:, :2].float(), to_human[:, :2].float()
    glen = g2.norm(dim=1).clamp(min=1e-6)
    along = (h2 * g2).sum(1) / glen
    across = (h2[:, 0] * g2[:, 1] - h2[:, 1] * g2[:, 0]).abs() / glen
    return (along > 0.3) & (along < glen - 0.3) & (across < 1.0)


def load_shards(folders, human_position=False, past_joints=False, to_human=False, origins=False):
    """Every shard of every folder (runs of make-policy-data, e.g. with other seeds, or the
    labelled flights of `--dagger`); item indices of later folders are offset so that windows
    stay apart, and `window` numbers the windows over all folders (items of one window share a
    human and a scene: `states` of them in a folder's shards, a whole flight for --dagger).
    With `human_position`, also E_B of the canonical window (`z_canonical`) and the vector to
    the human (`to_human`); with `to_human` alone, that vector only. With `origins`, also each
    item's folder (its index in `folders`, `folder`) and its item number as stored
    (`stored_item`)."""
    keys = ("z_noisy", "z_scene", "state", "controls", "item")
    if human_position:
        keys += ("z_canonical", "to_human")
    elif to_human:
        keys += ("to_human",)
    if past_joints:
        keys += ("past_joints",)
    parts = {k: [] for k in keys}
    windows, folder_of, stored = [], [], []
    meta, files, offset, window_offset = None, [], 0, 0
    for fi, folder in enumerate(folders):
        folder_meta = None
        names = sorted(f for f in os.listdir(folder) if f.startswith("policy-data") and f.endswith(".safetensors"))
        if not names:
            raise SystemExit(f"{folder}: no policy-data shards (run `humanflow make-policy-data`)")
        top = 0
        for f in names:
            files.append(os.path.join(folder, f))
            with safe_open(os.path.join(folder, f), "np") as st:
                m = st.metadata() or {}
                if m.get("format") != "humanflow-policy-data":
                    raise SystemExit(f"{folder}/{f}: not a humanflow-policy-data shard (format {m.get('format')!r})")
                if meta is not None and m.get("samples") != meta.get("samples"):
                    raise SystemExit(f"{folder}/{f}: {m.get('samples')} scenarios per item, "
                                     f"the first shard has {meta.get('samples')}")
                if folder_meta is not None and m.get("states") != folder_meta.get("states"):
                    raise SystemExit(f"{folder}/{f}: {m.get('states')} items per window, this folder's "
                                     f"first shard has {folder_meta.get('states')}")
                if "states" not in m:
                    raise SystemExit(f"{folder}/{f}: the metadata does not say how many items share a window")
                meta = meta or m
                folder_meta = folder_meta or m
                if len(st.keys()) == 0 or st.get_tensor("item").shape[0] == 0:
                    continue
                for k in parts:
                    if k not in st.keys():
                        raise SystemExit(f"{folder}/{f}: no {k!r} tensor (z_canonical and to_human are written by "
                                         "make-policy-data since the human_position policy, past_joints since the "
                                         "past-joints ablation; --human-position and --past-joints need them)")
                    v = st.get_tensor(k)
                    if k == "item":
                        top = max(top, int(v.max()) + 1)
                        windows.append(v // int(m["states"]) + window_offset)
                        folder_of.append(np.full(len(v), fi))
                        stored.append(v.copy())
                        v = v + offset
                    parts[k].append(v)
        # Whole windows: the next folder's items and windows come after this folder's.
        states = int(folder_meta["states"]) if folder_meta else 1
        offset += -(-top // states) * states
        window_offset += -(-top // states)
    if not parts["item"]:
        raise SystemExit(f"{folder}: {len(files)} shard(s) but no item in them")
    out = {k: torch.from_numpy(np.concatenate(v)) for k, v in parts.items()}
    out["window"] = torch.from_numpy(np.concatenate(windows))
    if origins:
        out["folder"] = torch.from_numpy(np.concatenate(folder_of))
        out["stored_item"] = torch.from_numpy(np.concatenate(stored))
    return out, files, meta


def person_decides(folders, data):
    """Which items' labels the person decides, by `humanflow make-policy-data --replay`: each
    folder's `replay.json` lists the items whose straight flight at the expert's pace comes
    within the collision distance plus the body buffer of the person's true body. `data` is
    load_shards(..., origins=True)'s; a folder without replay.json is an error naming it."""
    import json
    decided = torch.zeros(len(data["item"]), dtype=torch.bool)
    for fi, folder in enumerate(folders):
        path = os.path.join(folder, "replay.json")
        if not os.path.exists(path):
            raise SystemExit(f"{path}: missing (run `humanflow make-policy-data --replay {folder}` first)")
        with open(path) as f:
            report = json.load(f)
        if "person_decides_items" not in report:
            raise SystemExit(f"{path}: no person_decides_items (rerun make-policy-data --replay)")
        ids = {int(i) for items in report["person_decides_items"].values() for i in items}
        here = data["folder"] == fi
        listed = torch.tensor([int(i) in ids for i in data["stored_item"][here].tolist()], dtype=torch.bool)
        if int(listed.sum()) != len(ids):
            raise SystemExit(f"{path}: lists {len(ids)} items, {int(listed.sum())} of them are in {folder}'s shards")
        decided[here] = listed
    return decided
