"""The Python package against the engine's CLI, on bad input, from threads, and streaming.

Run from the repository root after `pip install ./python` and `cargo build --release`
(`.ci/run` does both): `python3 -m pytest python/tests`.
"""

import os
import subprocess
import tempfile
import threading
from pathlib import Path

import numpy as np
import pytest

import humanflow

ROOT = Path(__file__).resolve().parents[2]
SMALL = ROOT / "tests/fixtures/small/model.safetensors"
CLIP = ROOT / "examples/data/dataset-2_walk-turn-left_normal_022.npz"
BIN = Path(os.environ.get("HUMANFLOW_BIN", ROOT / "target/release/humanflow"))


@pytest.fixture(scope="module")
def small():
    return humanflow.load(SMALL)


def bundled_clip():
    z = np.load(CLIP)
    joints = z["joints"].astype(np.float32).copy()
    joints[z["mask"] == 0] = np.nan
    return joints, float(z["fps"][0])


def test_track_equals_the_cli(small):
    """Same file, weights, seed and settings: the CLI's .npz and the package's arrays agree
    bit for bit (the clip is at 30 fps, so the resampling is compared too)."""
    assert BIN.is_file(), f"{BIN}: build it with cargo build --release"
    joints, fps = bundled_clip()
    with tempfile.TemporaryDirectory() as out:
        subprocess.run(
            [str(BIN), "track", str(CLIP), "--weights", str(SMALL), "--samples", "3",
             "--forecast", "5", "--seed", "4", "-o", out],
            check=True, cwd=ROOT, capture_output=True,
        )
        (npz,) = Path(out).glob("*.npz")
        cli = np.load(npz)
        py = small.track(joints, samples=3, forecast=5, seed=4, fps=fps)
        assert py.mean.shape == cli["mean"].shape
        assert py.samples.shape == (3,) + py.mean.shape
        np.testing.assert_array_equal(py.mean, cli["mean"])
        np.testing.assert_array_equal(py.samples, cli["samples"])
        np.testing.assert_array_equal(py.spread, cli["spread"])
        np.testing.assert_array_equal(py.observed, cli["mask"] > 0)
    assert py.weights == str(SMALL)
    # Another seed draws other samples.
    other = small.track(joints, samples=3, forecast=5, seed=5, fps=fps)
    assert not np.array_equal(other.samples, py.samples)


def test_the_weights_files_following_is_the_default(small):
    """`Model.follow` is the file's own following, what `track` uses unless told otherwise; a
    value given replaces only itself, and following off changes the result."""
    prior, sigma = small.follow
    assert prior > 0 and sigma >= 0
    joints, fps = bundled_clip()
    base = small.track(joints, samples=1, fps=fps)
    same = small.track(joints, samples=1, fps=fps, follow_prior=prior, follow_sigma=sigma)
    np.testing.assert_array_equal(base.mean, same.mean)
    only_prior = small.track(joints, samples=1, fps=fps, follow_prior=prior)
    np.testing.assert_array_equal(base.mean, only_prior.mean)
    off = small.track(joints, samples=1, fps=fps, follow_prior=0.0)
    assert np.abs(off.mean - base.mean).max() > 1e-4


def test_a_view_is_copied_not_refused(small):
    joints, fps = bundled_clip()
    wide = np.zeros((joints.shape[0], 22, 6), np.float32)
    wide[:, :, ::2] = joints
    view = wide[:, :, ::2]
    assert not view.flags["C_CONTIGUOUS"]
    a = small.track(view, samples=2, fps=fps)
    b = small.track(joints, samples=2, fps=fps)
    np.testing.assert_array_equal(a.mean, b.mean)
    # float64 input is converted.
    c = small.track(joints.astype(np.float64), samples=2, fps=fps)
    np.testing.assert_array_equal(c.mean, b.mean)


def test_threads_get_what_one_thread_gets(small):
    joints, fps = bundled_clip()
    one = [small.track(joints, samples=2, seed=s, fps=fps).mean for s in (1, 2)]
    got = {}

    def run(s):
        got[s] = small.track(joints, samples=2, seed=s, fps=fps).mean

    ts = [threading.Thread(target=run, args=(s,)) for s in (1, 2)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    np.testing.assert_array_equal(got[1], one[0])
    np.testing.assert_array_equal(got[2], one[1])


def test_a_scene_changes_the_result(small):
    joints, fps = bundled_clip()
    rng = np.random.default_rng(0)
    floor = np.c_[rng.uniform(-3, 3, (4000, 2)), np.zeros(4000)].astype(np.float32)
    a = small.track(joints, samples=2, fps=fps)
    b = small.track(joints, floor, samples=2, fps=fps, sensor=(0.0, 0.0, 2.0))
    assert a.mean.shape == b.mean.shape
    assert not np.array_equal(a.samples, b.samples)


def test_the_tracker_streams(small):
    joints, fps = bundled_clip()
    at10 = small.track(joints, samples=1, fps=fps)  # for a 10 fps stream of the clip
    stream = np.where(at10.observed[..., None], at10.mean, np.nan).astype(np.float32)
    t = humanflow.Tracker(small, history=12, samples=2)
    last = None
    for k, f in enumerate(stream[:20]):
        e = t.push(f)
        assert e.frame == k
        last = e
    assert last.current.shape == (22, 3)
    assert last.forecast.shape == (48 - 12, 22, 3)
    assert last.forecast_spread.shape == (48 - 12, 22)
    assert last.observed == 12
    assert np.isfinite(last.current).all() and np.isfinite(last.forecast).all()
    t.reset()
    assert t.push(stream[0]).frame == 0
    with pytest.raises(ValueError, match="joints"):
        t.push(np.zeros((21, 3), np.float32))
    with pytest.raises(ValueError, match="history"):
        humanflow.Tracker(small, history=48)


def test_the_policy_acts():
    p = humanflow.Policy(samples=2)
    joints, fps = bundled_clip()
    person = np.nan_to_num(joints[:3], nan=0.0) + np.float32([2.0, 0.0, 0.0])
    state = np.zeros(10)
    state[2] = 1.5
    a = p.act(state, [4.0, 0.0, 1.5], person)
    assert a.controls.ndim == 2 and a.controls.shape[1] == 3
    assert np.isfinite(a.controls).all()
    assert isinstance(a.fallback, bool) and isinstance(a.unverified, bool)
    with pytest.raises(ValueError, match="state"):
        p.act(np.zeros(9), [4.0, 0.0, 1.5], person)
    with pytest.raises(ValueError, match="goal"):
        p.act(state, [np.nan, 0.0, 1.5], person)
    hidden = person.copy()
    hidden[0, 3] = np.nan
    with pytest.raises(ValueError, match="never seen"):
        p.act(state, [4.0, 0.0, 1.5], hidden)


def bad_inputs():
    """(what, call) pairs that must raise TypeError or ValueError."""
    good = np.zeros((30, 22, 3), np.float32)
    good[:, :, 2] = np.linspace(0, 1.5, 22)[None, :]
    cases = []
    arrays = {
        "int array": np.zeros((30, 22, 3), np.int32),
        "bool array": np.zeros((30, 22, 3), bool),
        "complex": np.zeros((30, 22, 3), np.complex64),
        "float16": np.zeros((30, 22, 3), np.float16),
        "object": np.empty((30, 22, 3), object),
        "strings": np.full((30, 22, 3), "a"),
        "2-d": np.zeros((30, 66), np.float32),
        "4-d": np.zeros((1, 30, 22, 3), np.float32),
        "21 joints": np.zeros((30, 21, 3), np.float32),
        "23 joints": np.zeros((30, 23, 3), np.float32),
        "2 coords": np.zeros((30, 22, 2), np.float32),
        "4 coords": np.zeros((30, 22, 4), np.float32),
        "0 frames": np.zeros((0, 22, 3), np.float32),
        "scalar": np.float32(1.0),
        "1-d": np.zeros(66, np.float32),
        "+inf": np.where(np.arange(30)[:, None, None] == 3, np.inf, good).astype(np.float32),
        "-inf": np.where(np.arange(30)[:, None, None] == 29, -np.inf, good).astype(np.float32),
        "beyond float32": np.full((30, 22, 3), 1e300),
        "all NaN": np.full((30, 22, 3), np.nan, np.float32),
        "ragged list": [[[0.0] * 3] * 22, [[0.0] * 3] * 21],
        "None": None,
        "a string": "joints.npy",
        "a dict": {"joints": good},
    }
    for what, a in arrays.items():
        cases.append((f"joints: {what}", lambda m, a=a: m.track(a)))
    for what, kw in {
        "samples 0": {"samples": 0},
        "samples -1": {"samples": -1},
        "samples 2.5": {"samples": 2.5},
        "samples True": {"samples": True},
        "samples '3'": {"samples": "3"},
        "forecast 41": {"forecast": 41},
        "forecast -1": {"forecast": -1},
        "seed -1": {"seed": -1},
        "seed 2**64": {"seed": 2**64},
        "stride 0": {"stride": 0},
        "stride 49": {"stride": 49},
        "observed 0": {"observed": 0},
        "observed 31": {"observed": 31},
        "fps 0": {"fps": 0.0},
        "fps nan": {"fps": float("nan")},
        "fps inf": {"fps": float("inf")},
        "fps 1e6": {"fps": 1e6},
        "fps '30'": {"fps": "30"},
        "follow_prior nan": {"follow_prior": float("nan")},
        "follow_prior -1": {"follow_prior": -1.0},
        "follow_sigma -1": {"follow_sigma": -1.0},
        "sensor 2 values": {"sensor": (0.0, 0.0)},
        "sensor nan": {"sensor": (0.0, np.nan, 0.0)},
        "sensor string": {"sensor": "origin"},
    }.items():
        cases.append((what, lambda m, kw=kw: m.track(good, **kw)))
    for what, s in {
        "scene [N, 2]": np.zeros((100, 2), np.float32),
        "scene [N, 3, 1]": np.zeros((100, 3, 1), np.float32),
        "scene empty": np.zeros((0, 3), np.float32),
        "scene NaN": np.full((100, 3), np.nan, np.float32),
        "scene inf": np.full((100, 3), np.inf, np.float32),
        "scene int": np.zeros((100, 3), np.int64),
        "scene list of str": ["a", "b"],
    }.items():
        cases.append((what, lambda m, s=s: m.track(good, s)))
    for what, p in {
        "load: missing file": "no/such/weights.safetensors",
        "load: a folder": str(ROOT / "tests"),
        "load: not safetensors": str(ROOT / "README.md"),
        "load: an int": 3,
    }.items():
        cases.append((what, lambda m, p=p: humanflow.load(p)))
    for what, f in {
        "push [22, 2]": np.zeros((22, 2), np.float32),
        "push [1, 22, 3]": np.zeros((1, 22, 3), np.float32),
        "push inf": np.full((22, 3), np.inf, np.float32),
        "push int": np.zeros((22, 3), np.int16),
    }.items():
        cases.append((what, lambda m, f=f: humanflow.Tracker(m, history=4, samples=1).push(f)))
    cases.append(("Tracker: history 0", lambda m: humanflow.Tracker(m, history=0)))
    cases.append(("Tracker: samples 0", lambda m: humanflow.Tracker(m, samples=0)))
    cases.append(("Tracker: not a model", lambda m: humanflow.Tracker("model")))
    cases.append(("Policy: a motion-only file", lambda m: humanflow.Policy(policy=ROOT / "weights/humanflow-default.safetensors.gz", motion=SMALL, samples=1)))
    cases.append(("Policy: samples 0", lambda m: humanflow.Policy(samples=0)))
    cases.append(("Policy: missing file", lambda m: humanflow.Policy(policy="no/such.safetensors")))
    return cases


def test_bad_input_is_a_python_exception_naming_it(small):
    """Every case raises TypeError, ValueError or OSError (a crash would end the run), and the
    message names the argument."""
    cases = bad_inputs()
    assert len(cases) >= 60
    named = ("joints", "scene", "samples", "forecast", "seed", "stride", "observed", "fps",
             "follow_prior", "follow_sigma", "sensor", "push", "history")
    failures = []
    for what, call in cases:
        try:
            call(small)
        except (TypeError, ValueError, OSError) as e:
            arg = what.split(":")[0].split(" ")[0]
            key = {"push": "joints"}.get(arg, arg)
            if arg in named and key not in str(e):
                failures.append(f"{what}: {e!r} does not name {key}")
        else:
            failures.append(f"{what}: no exception")
    assert not failures, "\n".join(failures)
