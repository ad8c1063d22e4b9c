"""What tests/cli/export_tool.rs asks of the exporter's side, in one Python process each:

    exporter_checks.py problems FIXTURE.safetensors CONFIGS.json
        each config, saved with the fixture's tensors as a checkpoint, read by tools/export.py:
        the problems it reports (empty where it would write the file)
    exporter_checks.py tensors CONFIGS.json
        each config's tensors from the reference modules' state dict, and from the engine's
        manifest as the exporter reads it (the humanflow package)
    exporter_checks.py default
        the Python reference's default config (SPEC)
"""

import json
import os
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "tools"))

import torch  # noqa: E402

import export  # noqa: E402
from humanflow_ref.config import default_config  # noqa: E402
from humanflow_ref.model import HumanFlow  # noqa: E402


def problems(fixture, configs):
    from safetensors.torch import load_file
    state = load_file(fixture)
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = os.path.join(tmp, "c.pt")
        for c in configs:
            torch.save({"state_dict": state, "config": c}, ckpt)
            try:
                export.read_checkpoint(ckpt)
                out.append([])
            except export.ExportError as e:
                out.append(e.problems)
    return out


def tensors(configs):
    out = []
    for c in configs:
        with torch.device("meta"):
            model = HumanFlow(c)
        reference = {k: list(v.shape) for k, v in model.state_dict().items()}
        manifest = {t["name"]: t["shape"] for t in export.engine.tensor_manifest(c)["tensors"]}
        out.append({"reference": reference, "manifest": manifest})
    return out


if __name__ == "__main__":
    mode = sys.argv[1]
    if mode == "problems":
        with open(sys.argv[3]) as f:
            print(json.dumps(problems(sys.argv[2], json.load(f)), ensure_ascii=False))
    elif mode == "tensors":
        with open(sys.argv[2]) as f:
            print(json.dumps(tensors(json.load(f))))
    elif mode == "default":
        print(json.dumps(default_config()))
    else:
        sys.exit(f"unknown mode {mode!r}")
