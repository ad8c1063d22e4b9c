"""Rerun recordings of the CLI's results (`python -m humanflow.recording`), read back."""

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from humanflow import recording

ROOT = Path(__file__).resolve().parents[2]
SMALL = ROOT / "tests/fixtures/small/model.safetensors"
CLIP = ROOT / "examples/data/dataset-2_walk-turn-left_normal_022.npz"
ROOM = ROOT / "examples/data/room_scan1.pcd"
BIN = Path(os.environ.get("HUMANFLOW_BIN", ROOT / "target/release/humanflow"))


def cli(*args):
    assert BIN.is_file(), f"{BIN}: build it with cargo build --release"
    subprocess.run([str(BIN), *map(str, args)], check=True, cwd=ROOT, capture_output=True)


def convert(npz, rrd):
    out = subprocess.run(
        [sys.executable, "-m", "humanflow.recording", str(npz), "-o", str(rrd)],
        cwd=ROOT, capture_output=True, text=True,
    )
    assert out.returncode == 0, out.stderr
    assert rrd.is_file() and str(rrd) in out.stdout
    return recording.summary(rrd)


def test_a_track_result_is_recorded_and_read_back():
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        cli("track", CLIP, "--weights", SMALL, "--samples", "3", "--observed", "30",
            "--scene", ROOM, "--place-scene", "1", "-o", d)
        (npz,) = d.glob("*.npz")
        z = np.load(npz)
        frames = z["mean"].shape[0]
        # The observation kept in the npz: NaN exactly where the model saw nothing.
        assert z["observed"].shape == z["mean"].shape
        assert (np.isfinite(z["observed"]).all(axis=2) == (z["mask"] > 0)).all()
        assert z["scene_points"].ndim == 2 and z["scene_points"].shape[1] == 3
        assert len(z["scene_points"]) > 0
        rows = convert(npz, d / "track.rrd")
        for entity in ("/person/mean", "/person/samples", "/person/spread", "/person/observed"):
            assert rows.get(entity) == frames, (entity, rows)
        assert rows.get("/scene") == 1, rows


def test_a_flight_is_recorded_and_read_back():
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        cli("fly", "--planner", "dc-static", "--episodes", "1", "--draw", "0", "-o", d)
        (npz,) = d.glob("*-episode0.npz")
        z = np.load(npz)
        steps = z["mav"].shape[0]
        assert z["human"].shape == (steps, 22, 3) and steps > 1
        np.testing.assert_allclose(z["mav"][0], z["start"], atol=1e-6)
        rows = convert(npz, d / "flight.rrd")
        assert rows.get("/human") == steps and rows.get("/mav/position") == steps, rows
        for entity in ("/mav/path", "/start", "/goal", "/mav/closest", "/scene"):
            assert rows.get(entity) == 1, (entity, rows)


def test_bad_files_are_refused_by_name():
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        with pytest.raises(FileNotFoundError, match="no such file"):
            recording.write(d / "missing.npz")
        (d / "text.npz").write_text("not a zip")
        with pytest.raises(ValueError, match="text.npz: not an .npz"):
            recording.write(d / "text.npz")
        np.savez(d / "other.npz", joints=np.zeros((3, 22, 3), np.float32))
        with pytest.raises(ValueError, match="neither a track result"):
            recording.write(d / "other.npz")
        np.savez(d / "flat.npz", mean=np.zeros((3, 66), np.float32),
                 samples=np.zeros((1, 3, 22, 3), np.float32), spread=np.zeros((3, 22), np.float32))
        with pytest.raises(ValueError, match="'mean' has shape \\[3, 66\\], expected \\[N, 22, 3\\]"):
            recording.write(d / "flat.npz")
        np.savez(d / "short.npz", human=np.zeros((4, 22, 3), np.float32),
                 mav=np.zeros((5, 3), np.float32), start=np.zeros(3, np.float32),
                 goal=np.ones(3, np.float32))
        with pytest.raises(ValueError, match="human has 4 steps, mav 5"):
            recording.write(d / "short.npz")
        with pytest.raises(ValueError, match="overwrite its input"):
            recording.write(d / "short.npz", d / "short.npz")
        out = subprocess.run(
            [sys.executable, "-m", "humanflow.recording", str(d / "other.npz")],
            cwd=ROOT, capture_output=True, text=True,
        )
        assert out.returncode == 1 and "error:" in out.stderr and "other.npz" in out.stderr
