"""The tiny training test's checks (tools/train/test_train.py): each named pass or failure
counted, refusals read, a run's losses, and an export verified by the engine."""

import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))

passed, failed = 0, 0  # read by test_train.py for its tally


def check(name, ok, detail=""):
    global passed, failed
    print(("ok   " if ok else "FAIL ") + name + (f": {detail}" if detail else ""), flush=True)
    passed, failed = passed + bool(ok), failed + (not ok)


def refusal(call):
    """The message of the SystemExit that `call` raises ("" when it returns)."""
    try:
        call()
    except SystemExit as e:
        return str(e)
    return ""


def losses(run, stage):
    rows = [json.loads(x) for x in open(os.path.join(run, "log.jsonl")) if x.strip()]
    return [r["loss"] for r in rows if r["stage"] == stage]


def export_and_verify(binary, run, engine_file, stem, what):
    """Export `run`'s model.pt with a golden file (STEM_golden.safetensors) and check that
    `humanflow verify` passes on `engine_file` (the trainer's own export of the same weights)
    against it; returns the golden file and verify's stderr."""
    sys.path.insert(0, os.path.dirname(HERE))
    import export as exporter
    golden = stem + "_golden.safetensors"
    rc = exporter.main([os.path.join(run, "model.pt"), "-o", stem + "-export.safetensors", "--golden", golden])
    check(f"{what} export with a golden file", rc == 0)
    v = subprocess.run([binary, "verify", engine_file, golden], capture_output=True, text=True)
    print(v.stdout, v.stderr)
    check(f"humanflow verify passes on the trained {what}", v.returncode == 0)
    return golden, v.stderr
