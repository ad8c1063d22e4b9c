"""`humanflow.manifest`: the engine's own config checks and tensor manifest, as the exporter
(tools/export.py) reads them. Run as python/tests/test_humanflow.py says."""

import json
from pathlib import Path

import pytest

from humanflow import manifest

ROOT = Path(__file__).resolve().parents[2]
SMALL = ROOT / "tests/fixtures/small/model.safetensors"


def small_config():
    raw = SMALL.read_bytes()
    n = int.from_bytes(raw[:8], "little")
    return json.loads(json.loads(raw[8:8 + n])["__metadata__"]["config"])


def test_the_fixture_config_is_accepted_and_its_manifest_is_the_file():
    cfg = small_config()
    assert manifest.config_problems(cfg) == []
    m = manifest.tensor_manifest(cfg)
    raw = SMALL.read_bytes()
    header = json.loads(raw[8:8 + int.from_bytes(raw[:8], "little")])
    in_file = {k: v["shape"] for k, v in header.items() if k != "__metadata__"}
    assert {t["name"]: t["shape"] for t in m["tensors"]} == in_file
    assert tuple(m["roots"]) == manifest.ROOTS
    small = {n for n in in_file if n.split(".")[0] in ("schedule", "mean_pose", "policy_norm")}
    assert {t["name"] for t in m["tensors"] if t["keep_f32"]} == small and "mean_pose" in small
    assert all(t["name"].split(".")[0] in manifest.ROOTS for t in m["tensors"])


def test_a_refused_config_names_its_problem():
    cfg = small_config()
    cfg["motion"]["denoiser"]["transformer"]["heads"] = 7
    problems = manifest.config_problems(cfg)
    assert problems and any("heads" in p for p in problems), problems
    with pytest.raises(ValueError, match="heads"):
        manifest.tensor_manifest(cfg)
    cfg = small_config()
    cfg["motion"]["shiny"] = True
    (problem,) = manifest.config_problems(cfg)
    assert problem.startswith("config key 'motion.shiny': unknown field `shiny`"), problem


def test_bad_arguments_are_typed_errors():
    with pytest.raises(TypeError, match="config"):
        manifest.config_problems("not a dict")
    with pytest.raises(ValueError, match="config"):
        manifest.config_problems({"motion": {"window": float("nan")}})
    assert manifest.config_problems({})[0].startswith("config")
