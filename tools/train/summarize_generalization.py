#!/usr/bin/env python3
"""The summary table of `eval_generalization.sh` output against the bars of the motion card:
per validation set and table, the best interpolator (zero-order hold, linear, constant velocity;
GMPJPE-all), the smoothing baseline, each HumanFlow row and its ratio to the best interpolator;
the visible joints' error; for the forecast, ADE against constant velocity.

    python3 tools/train/summarize_generalization.py OUT [OUT2 ...]

Each OUT is a folder with `split/`, `style/` and `bodies/` subfolders of `humanflow eval` JSON
results (any of them may be missing). Rows of several folders are listed together, labelled by
the folder, so that two models (or two settings) read side by side.
"""

import glob
import json
import os
import sys

INTERPOLATORS = ("zero-order hold", "linear interp./extrap.", "constant velocity")


def tables(folder):
    """(set, table title, results by method) of every eval JSON under folder/SET/."""
    out = []
    for s in ("split", "style", "bodies"):
        for f in sorted(glob.glob(os.path.join(folder, s, "*.json"))):
            d = json.load(open(f))
            key = f"{d['protocol']} · noise {d['noise']:g}"
            out.append((s, key, {r["method"]: r for r in d["results"]}))
    return out


def main(argv):
    if not argv:
        print(__doc__, file=sys.stderr)
        return 2
    rows = []
    for folder in argv:
        found = tables(folder)
        if not found:
            print(f"{folder}: no eval results under split/, style/ or bodies/", file=sys.stderr)
            return 1
        for s, key, res in found:
            best = min((res[m]["gmpjpe_all"], m) for m in INTERPOLATORS if m in res)
            smooth = next((r for m, r in res.items() if m.startswith("smoothed")), None)
            cv = res.get("constant velocity")
            for m, r in res.items():
                if not m.startswith("HumanFlow"):
                    continue
                forecast = key.startswith("Forecast")
                rows.append((s, key, os.path.basename(os.path.normpath(folder)), m,
                             f"{best[0]:.1f}", f"{smooth['gmpjpe_all']:.1f}" if smooth else "–",
                             f"{r['gmpjpe_visible']:.1f}", f"{r['gmpjpe_all']:.1f}",
                             f"{r['gmpjpe_all'] / best[0]:.2f}×" if not forecast else "–",
                             f"{r['ade']:.1f} / {cv['ade']:.1f} = {r['ade'] / cv['ade']:.2f}×" if forecast and cv else "–",
                             f"{r['accel']:.2f}"))
    rows.sort(key=lambda r: (("split", "style", "bodies").index(r[0]), r[1], r[2]))
    print("| set | table | run | method | best interp. all | smoothing all | vis | all | ratio | ADE / CV | accel |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print("| " + " | ".join(r) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
