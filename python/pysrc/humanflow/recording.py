"""Rerun recordings (`.rrd`) of what `humanflow track` and `humanflow fly` wrote, for the viewer
robotics teams use (`rerun FILE.rrd`).

    python -m humanflow.recording OUT/clip_..._w1234abcd.npz          # track's arrays
    python -m humanflow.recording OUT/fly-...-policy-best16-episode0.npz -o flight.rrd

A track file gives the observation (blue points), the mean skeleton, every sample's skeleton
and each joint's spread (a sphere of that radius) over time, and the scene's points near the
person. A fly episode gives the person's skeleton and the MAV over time, the MAV's whole path,
the start, the goal, the closest approach and the scene's points near the path. The timeline
is `time` (seconds).

Needs the `rerun-sdk` package (`pip install rerun-sdk`, or `pip install ./python[rerun]`).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Dict, Optional, Union

import numpy as np

from . import JOINTS

PathLike = Union[str, os.PathLike]

# Each joint's parent in the 22-joint order (SPEC §1); the pelvis has none.
PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)

_BLUE = (60, 90, 220)
_GREY = (120, 120, 120)
_RED = (220, 60, 50)
_GREEN = (90, 140, 90)
_ORANGE = (240, 150, 30)


def _rerun():
    try:
        import rerun as rr
    except ImportError as e:
        raise ImportError(
            "humanflow.recording needs the rerun-sdk package: pip install rerun-sdk"
        ) from e
    return rr


def _bones(frame: np.ndarray) -> list:
    """The bones of one [22, 3] frame as two-point strips, leaving out any with a NaN end."""
    out = []
    for j, p in enumerate(PARENTS):
        if p < 0:
            continue
        seg = np.stack([frame[p], frame[j]])
        if np.isfinite(seg).all():
            out.append(seg)
    return out


def _load(npz: PathLike) -> Dict[str, np.ndarray]:
    path = Path(os.fspath(npz))
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: np.asarray(z[k]) for k in z.files}
    except Exception as e:  # a zip that is not an npz, a truncated file
        raise ValueError(f"{path}: not an .npz that numpy reads ({e})") from e


def _need(arrays: Dict[str, np.ndarray], path: Path, shapes: Dict[str, tuple]) -> None:
    for name, shape in shapes.items():
        if name not in arrays:
            raise ValueError(f"{path}: no array {name!r} (have {sorted(arrays)})")
        a = arrays[name]
        if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
            want = "[" + ", ".join("N" if s is None else str(s) for s in shape) + "]"
            raise ValueError(f"{path}: array {name!r} has shape {list(a.shape)}, expected {want}")


def _record_track(rr, rec, a: Dict[str, np.ndarray], path: Path) -> None:
    _need(a, path, {"mean": (None, JOINTS, 3), "samples": (None, None, JOINTS, 3),
                    "spread": (None, JOINTS)})
    mean, samples, spread = a["mean"], a["samples"], a["spread"]
    t = mean.shape[0]
    if samples.shape[1] != t or spread.shape[0] != t:
        raise ValueError(
            f"{path}: mean has {t} frames, samples {samples.shape[1]}, spread {spread.shape[0]}"
        )
    fps = float(a["fps"].reshape(-1)[0]) if "fps" in a else 10.0
    observed = a.get("observed")
    if observed is not None and observed.shape != mean.shape:
        raise ValueError(
            f"{path}: array 'observed' has shape {list(observed.shape)}, expected {list(mean.shape)}"
        )
    points = a.get("scene_points")
    if points is not None and len(points):
        rec.log("scene", rr.Points3D(points, colors=_GREEN, radii=0.01), static=True)
    for k in range(t):
        rec.set_time("time", duration=k / fps)
        rec.log("person/mean", rr.LineStrips3D(_bones(mean[k]), colors=_RED, radii=0.012))
        strips = [b for s in samples[:, k] for b in _bones(s)]
        rec.log("person/samples", rr.LineStrips3D(strips, colors=_RED + (90,), radii=0.004))
        rec.log("person/spread", rr.Points3D(mean[k], radii=np.maximum(spread[k], 1e-3),
                                             colors=_ORANGE + (60,)))
        if observed is not None:
            seen = observed[k][np.isfinite(observed[k]).all(axis=1)]
            rec.log("person/observed", rr.Points3D(seen, colors=_BLUE, radii=0.02))


def _record_flight(rr, rec, a: Dict[str, np.ndarray], path: Path) -> None:
    _need(a, path, {"human": (None, JOINTS, 3), "mav": (None, 3), "start": (3,), "goal": (3,)})
    human, mav = a["human"], a["mav"]
    if human.shape[0] != mav.shape[0]:
        raise ValueError(f"{path}: human has {human.shape[0]} steps, mav {mav.shape[0]}")
    dt = float(a["dt"].reshape(-1)[0]) if "dt" in a else 0.1
    points = a.get("scene_points")
    if points is not None and len(points):
        rec.log("scene", rr.Points3D(points, colors=_GREEN, radii=0.02), static=True)
    rec.log("mav/path", rr.LineStrips3D([mav], colors=_BLUE, radii=0.01), static=True)
    rec.log("start", rr.Points3D([a["start"]], colors=_BLUE, radii=0.06, labels=["start"]),
            static=True)
    rec.log("goal", rr.Points3D([a["goal"]], colors=_GREEN, radii=0.06, labels=["goal"]),
            static=True)
    if "closest_step" in a:
        k = int(a["closest_step"].reshape(-1)[0])
        if not 0 <= k < len(mav):
            raise ValueError(f"{path}: closest_step {k} is outside the {len(mav)} steps")
        rec.log("mav/closest", rr.Points3D([mav[k]], colors=_RED, radii=0.05,
                                           labels=[f"closest approach, t={k * dt:.1f} s"]),
                static=True)
    for k in range(len(mav)):
        rec.set_time("time", duration=k * dt)
        rec.log("human", rr.LineStrips3D(_bones(human[k]), colors=_GREY, radii=0.015))
        rec.log("mav/position", rr.Points3D([mav[k]], colors=_BLUE, radii=0.08))


def write(npz: PathLike, out: Optional[PathLike] = None) -> Path:
    """Write the recording of `npz` (a track result or a fly episode, told apart by their
    arrays) to `out` (by default the same name with `.rrd`); returns the path written."""
    rr = _rerun()
    src = Path(os.fspath(npz))
    arrays = _load(src)
    dst = Path(os.fspath(out)) if out is not None else src.with_suffix(".rrd")
    if dst.resolve() == src.resolve():
        raise ValueError(f"{dst}: the recording would overwrite its input")
    if "mean" in arrays:
        kind = _record_track
    elif "mav" in arrays:
        kind = _record_flight
    else:
        raise ValueError(
            f"{src}: neither a track result (array 'mean') nor a fly episode (array 'mav'); "
            f"arrays: {sorted(arrays)}"
        )
    rec = rr.RecordingStream("humanflow", recording_id=src.name)
    rec.save(str(dst))
    kind(rr, rec, arrays, src)
    rec.flush()
    return dst


def summary(rrd: PathLike) -> Dict[str, int]:
    """Read a recording back: rows logged per entity path."""
    _rerun()
    from rerun.chunk import RrdReader

    path = Path(os.fspath(rrd))
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    rows: Dict[str, int] = {}
    for chunk in RrdReader(str(path)).store().stream():
        name = str(chunk.entity_path)
        if name.startswith("/__"):
            continue
        rows[name] = rows.get(name, 0) + chunk.num_rows
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m humanflow.recording", description=__doc__.split("\n\n")[0])
    ap.add_argument("npz", help="a .npz that `humanflow track` or `humanflow fly --draw` wrote")
    ap.add_argument("-o", "--output", help="the .rrd to write (default: the npz's name with .rrd)")
    args = ap.parse_args(argv)
    try:
        dst = write(args.npz, args.output)
    except (OSError, ValueError, ImportError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    rows = summary(dst)
    print(f"wrote {dst}: " + ", ".join(f"{k} ({v} rows)" for k, v in sorted(rows.items())))
    return 0


if __name__ == "__main__":
    sys.exit(main())
