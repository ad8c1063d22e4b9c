"""HumanFlow on the GPU from Python.

    import humanflow
    m = humanflow.load()                      # the default motion model
    out = m.track(joints, forecast=12)        # joints: float32 [T, 22, 3], metres, z up, NaN = unseen
    out.mean, out.samples, out.spread         # numpy arrays at 10 fps

`Tracker` is the streaming tracker (one frame in, the current pose and forecast out) and
`Policy` the MAV's flow-matching policy with its safety layer.

Arrays are checked here: a wrong dtype is a TypeError, a wrong shape, an empty array or a
non-finite value where none may be is a ValueError naming the argument. Non-contiguous arrays
are copied. The GPU work runs with the GIL released.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple, Union

import numpy as np

from . import _humanflow as _native

__version__ = _native.__version__
__all__ = ["load", "Model", "TrackResult", "Tracker", "Estimate", "Policy", "Action", "JOINTS", "FPS"]

JOINTS = 22
"""Joints per frame, in SPEC's order (the Bandai Namco 22)."""
FPS = 10.0
"""The model's frame rate; results are at this rate."""

_HISTORY, _NX = _native.defaults()

PathLike = Union[str, "os.PathLike[str]"]


def _float_array(name: str, value, shape: Tuple[Optional[int], ...], allow_nan: bool, dtype=np.float32) -> np.ndarray:
    """`value` as a C-contiguous array of `dtype` and `shape` (None: any length, at least 1)."""
    if isinstance(value, np.ndarray):
        a = value
    elif isinstance(value, (list, tuple)):
        try:
            a = np.asarray(value)
        except (ValueError, TypeError) as e:
            raise ValueError(f"{name}: not a rectangular array of numbers ({e})") from None
    else:
        raise TypeError(f"{name}: expected a numpy array, got {type(value).__name__}")
    if a.dtype not in (np.float32, np.float64):
        if isinstance(value, (list, tuple)) and a.dtype.kind in "iu":
            a = a.astype(np.float64)
        else:
            raise TypeError(f"{name}: dtype {a.dtype}, expected float32 (or float64)")
    if a.ndim != len(shape) or any(want is not None and got != want for got, want in zip(a.shape, shape)):
        want = ", ".join("N" if s is None else str(s) for s in shape)
        raise ValueError(f"{name}: shape {list(a.shape)}, expected [{want}]")
    if a.size == 0:
        raise ValueError(f"{name}: empty (shape {list(a.shape)})")
    if a.dtype == np.float64 and dtype == np.float32:
        big = np.abs(a[np.isfinite(a)]) > np.finfo(np.float32).max
        if big.any():
            raise ValueError(f"{name}: a value beyond float32's range")
    a = np.ascontiguousarray(a, dtype=dtype)
    if np.isinf(a).any():
        idx = tuple(int(i) for i in np.argwhere(np.isinf(a))[0])
        raise ValueError(f"{name}: infinite value at index {list(idx)}")
    if not allow_nan and np.isnan(a).any():
        idx = tuple(int(i) for i in np.argwhere(np.isnan(a))[0])
        raise ValueError(f"{name}: NaN at index {list(idx)}")
    return a


def _count(name: str, value, low: int, high: Optional[int] = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name}: expected an int, got {type(value).__name__}")
    v = int(value)
    if v < low or (high is not None and v > high):
        span = f"{low}..{high}" if high is not None else f"at least {low}"
        raise ValueError(f"{name}: {v}, must be {span}")
    return v


def _real(name: str, value, low: Optional[float] = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name}: expected a number, got {type(value).__name__}")
    v = float(value)
    if not np.isfinite(v):
        raise ValueError(f"{name}: {v} is not finite")
    if low is not None and v < low:
        raise ValueError(f"{name}: {v}, must be at least {low}")
    return v


def _point(name: str, value) -> Tuple[float, float, float]:
    a = _float_array(name, value, (3,), allow_nan=False, dtype=np.float64)
    return (float(a[0]), float(a[1]), float(a[2]))


@dataclass(frozen=True)
class TrackResult:
    """A tracked (and forecast) clip, world frame, metres, 10 fps."""

    mean: np.ndarray
    """The mean of the samples, float32 [T, 22, 3]."""
    samples: np.ndarray
    """Every sample, float32 [S, T, 22, 3]."""
    spread: np.ndarray
    """Per-joint spread (RMS distance of the samples from their mean), metres, float32 [T, 22]."""
    observed: np.ndarray
    """What was observed, bool [T, 22] (False for every forecast frame)."""
    windows: List[int]
    """Start frames of the windows used."""
    weights: str
    """The weights file that produced it."""
    fps: float = FPS


class Model:
    """A motion model on its GPU adapter. Safe to share between threads; each call keeps its
    plan, so a second call with the same sample count costs no planning."""

    def __init__(self, native):
        self._m = native

    @property
    def path(self) -> str:
        """The weights file."""
        return self._m.path

    @property
    def adapter(self) -> str:
        """The GPU adapter's name."""
        return self._m.adapter

    @property
    def follow(self) -> Tuple[float, float]:
        """How the output follows the joints it sees unless `track` says otherwise: the weights
        file's own (prior metres, sigma frames), else the engine's (0.02, 1.5)."""
        return self._m.follow

    def __repr__(self) -> str:
        return f"humanflow.Model({self.path!r} on {self.adapter!r})"

    def track(
        self,
        joints,
        scene=None,
        samples: int = 10,
        forecast: int = 0,
        seed: int = 0,
        *,
        fps: float = FPS,
        sensor: Sequence[float] = (0.0, 0.0, 0.0),
        observed: Optional[int] = None,
        stride: int = 24,
        follow_prior: Optional[float] = None,
        follow_sigma: Optional[float] = None,
    ) -> TrackResult:
        """Track (and forecast) a clip.

        joints: float32 [T, 22, 3], world frame, metres, z up; NaN marks an unobserved joint.
        scene: float32 [N, 3] scan points in the same frame, seen from `sensor`; None: unknown.
        samples: samples per window (1..). forecast: frames at 10 fps past the end (0..40).
        seed: the sampler's seed (window k uses seed + k). fps: the rate of `joints`, which are
        resampled to 10 fps when it is another. observed: only the first `observed` frames (at
        10 fps) are seen, the rest forecast. stride: frames between windows (1..48).
        follow_prior / follow_sigma: how the output follows the joints it sees (metres, frames;
        0: off). None: the weights file's own (`Model.follow`).
        """
        j = _float_array("joints", joints, (None, JOINTS, 3), allow_nan=True)
        if np.isnan(j).any(axis=2).all():
            raise ValueError(f"joints: no joint is observed in any of the {j.shape[0]} frames (all NaN)")
        rate = _real("fps", fps)
        s = None if scene is None else _float_array("scene", scene, (None, 3), allow_nan=False)
        out = self._m.track(
            j,
            rate,
            s,
            _point("sensor", sensor),
            _count("samples", samples, 1),
            _count("forecast", forecast, 0, 40),
            _count("seed", seed, 0, 2**64 - 1),
            None if observed is None else _count("observed", observed, 1),
            _count("stride", stride, 1, 48),
            None if follow_prior is None else _real("follow_prior", follow_prior, 0.0),
            None if follow_sigma is None else _real("follow_sigma", follow_sigma, 0.0),
        )
        smp, mean, spread, obs, windows = out
        return TrackResult(mean=mean, samples=smp, spread=spread, observed=obs, windows=list(windows), weights=self.path)


def load(path: Optional[PathLike] = None) -> Model:
    """Open a motion model: the engine file at `path` (.safetensors or .safetensors.gz), or the
    default ($HUMANFLOW_WEIGHTS, else weights/humanflow-default.safetensors.gz under the working
    directory, else in the source tree the package was built from)."""
    if path is not None and not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path: expected a str or os.PathLike, got {type(path).__name__}")
    return Model(_native.load(None if path is None else os.fspath(path)))


@dataclass(frozen=True)
class Estimate:
    """The streaming tracker's answer to one pushed frame (world frame, metres)."""

    frame: int
    """Index of the pushed frame in the stream."""
    current: np.ndarray
    """The tracked pose at the pushed frame, float32 [22, 3] (every joint, seen or not)."""
    current_spread: np.ndarray
    """Its per-joint spread, float32 [22]."""
    forecast: np.ndarray
    """The mean for each later frame of the window, float32 [F, 22, 3] at 10 fps."""
    forecast_spread: np.ndarray
    """Their spread, float32 [F, 22]."""
    observed: int
    """Frames of the window that were observed."""


class Tracker:
    """Streaming tracking: push one frame at a time (10 fps), get the current pose and the
    forecast. One planned call, made here."""

    def __init__(
        self,
        model: Model,
        history: int = _HISTORY,
        samples: int = 10,
        seed: int = 0,
        *,
        follow_prior: Optional[float] = None,
        follow_sigma: Optional[float] = None,
    ):
        if not isinstance(model, Model):
            raise TypeError(f"model: expected a humanflow.Model, got {type(model).__name__}")
        self._t = _native.NativeTracker(
            model._m,
            _count("history", history, 1, 47),
            _count("samples", samples, 1),
            _count("seed", seed, 0, 2**64 - 1),
            None if follow_prior is None else _real("follow_prior", follow_prior, 0.0),
            None if follow_sigma is None else _real("follow_sigma", follow_sigma, 0.0),
        )

    def push(self, joints) -> Estimate:
        """Push the next frame: float32 [22, 3], NaN = unobserved."""
        j = _float_array("joints", joints, (JOINTS, 3), allow_nan=True)
        frame, cur, spread, fc, fcs, obs = self._t.push(j)
        return Estimate(frame=frame, current=cur, current_spread=spread, forecast=fc, forecast_spread=fcs, observed=obs)

    def reset(self) -> None:
        """Forget the stream (a new person, a gap); the plan is kept."""
        self._t.reset()

    def set_scene(self, points=None, sensor: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        """The scan (float32 [N, 3], world frame) later windows see, or None."""
        p = None if points is None else _float_array("points", points, (None, 3), allow_nan=False)
        self._t.set_scene(p, _point("sensor", sensor))


@dataclass(frozen=True)
class Action:
    """The policy's answer at one control step."""

    controls: np.ndarray
    """[thrust, pitch, roll reference] from now on, float64 [H, 3]; apply the first."""
    fallback: bool
    """Whether the safety layer replaced the policy's draws (its MPC, a brake or an escape, or
    the rest of its last verified plan)."""
    unverified: bool
    """Whether no candidate passed the layer's check and no verified plan was left: the
    controls fall least short of the clearances, and the layer's promise does not cover them."""


class Policy:
    """The MAV's flow-matching policy on a motion model's latents, with the safety layer `fly`
    uses: `samples` draws per step, the one whose rollout is verified clear of every place the
    person can reach (1.5 m/s) flown, else a fallback (docs/navigation.md states the promise).
    samples=1 is the paper's policy alone. Defaults: the shipped policy and the motion model it
    was trained on."""

    def __init__(self, policy: Optional[PathLike] = None, motion: Optional[PathLike] = None, samples: int = 16):
        for name, p in (("policy", policy), ("motion", motion)):
            if p is not None and not isinstance(p, (str, os.PathLike)):
                raise TypeError(f"{name}: expected a str or os.PathLike, got {type(p).__name__}")
        self._p = _native.NativePolicy(
            None if policy is None else os.fspath(policy),
            None if motion is None else os.fspath(motion),
            _count("samples", samples, 1),
        )

    def act(self, state, goal, observed) -> Action:
        """state: the MAV's 10 values [position 3, velocity 3, pitch, roll, their rates];
        goal: [3]; observed: the person's frames so far at 10 fps, float32 [T, 22, 3], the last
        one now (NaN = unobserved: such a joint holds its last seen position)."""
        st = _float_array("state", state, (_NX,), allow_nan=False, dtype=np.float64)
        g = _point("goal", goal)
        obs = _float_array("observed", observed, (None, JOINTS, 3), allow_nan=True)
        controls, fallback, unverified = self._p.act([float(v) for v in st], g, obs)
        return Action(controls=controls, fallback=bool(fallback), unverified=bool(unverified))
