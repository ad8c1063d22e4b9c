"""Engine files: reading one, seeding a run from one, holding frozen modules' tensors, and the
export of a run."""

import json
import os
import sys

import torch

from humanflow_ref import HumanFlow

from .norm import unfolded_state

# tools/, where export.py is.
TOOLS = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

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
    """Write the engine file `out` from the run's model.pt, with the training record."""
    sys.path.insert(0, TOOLS)
    import export as exporter
    rc = exporter.main([os.path.join(run, "model.pt"), "-o", out, "--training", training])
    if rc:
        raise SystemExit(f"export of {run}/model.pt failed")

