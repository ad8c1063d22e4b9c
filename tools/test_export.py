#!/usr/bin/env python3
"""Checks of the export tool against the committed fixtures; run by `cargo test` (tests/cli/export_tool.rs).

    python tools/test_export.py OUT_DIR

1. The committed small checkpoint exports to exactly the committed engine file.
2. The same checkpoint in PyTorch Lightning's layout (prefix `model.`, config under
   hyper_parameters) exports to the same tensors.
3. A malformed checkpoint (a missing, an unknown and a mis-shaped entry) is refused with exit
   status 2, every problem named, and no file written.
4. The paper-size checkpoint, regenerated from its seed, exports to the committed engine file.
5. A fresh golden file of the small model is written to OUT_DIR for the engine to verify.
6. --follow-prior writes the model's own following (motion.follow) and refuses one out of range.
"""

import contextlib
import io
import json
import os
import subprocess
import sys
import types

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import torch  # noqa: E402
from safetensors import safe_open  # noqa: E402

import export  # noqa: E402
import make_fixtures  # noqa: E402
from humanflow_ref import default_config  # noqa: E402

FIXTURES = os.path.join(HERE, "..", "tests", "fixtures")
failures = []


def check(ok, what):
    print(("ok    " if ok else "FAIL  ") + what)
    if not ok:
        failures.append(what)


def same_engine_files(a, b):
    fa, fb = safe_open(a, "pt"), safe_open(b, "pt")
    ma, mb = fa.metadata(), fb.metadata()
    if {k: v for k, v in ma.items() if k != "config"} != {k: v for k, v in mb.items() if k != "config"}:
        return False, "metadata differs"
    if json.loads(ma["config"]) != json.loads(mb["config"]):
        return False, "config differs"
    if sorted(fa.keys()) != sorted(fb.keys()):
        return False, f"tensor names differ: {sorted(set(fa.keys()) ^ set(fb.keys()))[:5]}"
    for k in fa.keys():
        if not torch.equal(fa.get_tensor(k), fb.get_tensor(k)):
            return False, f"{k} differs"
    return True, ""


def run_export(*args, process=False):
    """export.py on `args`: its exit status, stdout and stderr. In this process (`export.main`,
    so that torch is imported once), or with `process` as its own process, as a user runs it."""
    if process:
        return subprocess.run([sys.executable, os.path.join(HERE, "export.py"), *args], capture_output=True, text=True)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = export.main(list(args))
        except SystemExit as e:  # argparse's errors
            code = e.code if isinstance(e.code, int) else 2
    return types.SimpleNamespace(returncode=code, stdout=out.getvalue(), stderr=err.getvalue())


def main(out):
    os.makedirs(out, exist_ok=True)
    small_ckpt = os.path.join(FIXTURES, "small", "checkpoint.pt")

    mine = os.path.join(out, "small.safetensors")
    r = run_export(small_ckpt, "-o", mine, "--golden", os.path.join(out, "small_golden.safetensors"), "--seed", "5",
                   process=True)
    check(r.returncode == 0, f"export of the small checkpoint exits 0 ({r.stderr.strip()[-300:]})")
    ok, why = same_engine_files(mine, os.path.join(FIXTURES, "small", "model.safetensors"))
    check(ok, f"small checkpoint → committed engine file {why}")

    ck = torch.load(small_ckpt, weights_only=True)
    lightning = {"state_dict": {"model." + k: v for k, v in ck["state_dict"].items()},
                 "hyper_parameters": {"config": ck["config"], "lr": 1e-4}, "epoch": 3, "global_step": 10}
    lpath = os.path.join(out, "lightning.ckpt")
    torch.save(lightning, lpath)
    r = run_export(lpath, "-o", os.path.join(out, "lightning.safetensors"))
    check(r.returncode == 0, f"export of a Lightning checkpoint exits 0 ({r.stderr.strip()[-300:]})")
    ok, why = same_engine_files(os.path.join(out, "lightning.safetensors"), mine)
    check(ok, f"Lightning layout → the same engine file {why}")

    bad = dict(ck["state_dict"])
    del bad["denoiser.out.bias"]
    bad["encoder.down.0.c1.weight"] = bad["encoder.down.0.c1.weight"].flatten()
    bad["encoder.mystery"] = torch.zeros(3)
    bpath = os.path.join(out, "bad.pt")
    torch.save({"state_dict": bad, "config": ck["config"]}, bpath)
    target = os.path.join(out, "bad.safetensors")
    r = run_export(bpath, "-o", target, process=True)
    check(r.returncode == 2, f"a malformed checkpoint exits 2 (got {r.returncode})")
    for needle in ("missing tensor denoiser.out.bias", "shape mismatch for encoder.down.0.c1.weight",
                   "unexpected entry 'encoder.mystery'", "3 problem(s)"):
        check(needle in r.stderr, f"its error names {needle!r}")
    check(not os.path.exists(target), "nothing is written for a malformed checkpoint")

    # What the engine would refuse, the exporter refuses first, in the engine's words.
    import copy
    for what, edit, needle in [
        ("NaN weights", lambda sd, c: sd["denoiser.out.bias"].fill_(float("nan")),
         "denoiser.out.bias holds a non-finite value (nan) at flat index 0"),
        ("an unknown config key", lambda sd, c: c["motion"].update(shiny=True),
         "config key 'motion.shiny'"),
        ("heads not dividing d_model", lambda sd, c: c["motion"]["denoiser"]["transformer"].update(heads=7),
         "does not divide into 7 heads"),
        ("layers 10^9", lambda sd, c: c["motion"]["encoder"]["transformer"].update(layers=10**9),
         "motion.encoder.transformer.layers = 1000000000 is outside 1..=64"),
    ]:
        sd, cfg = {k: v.clone() for k, v in ck["state_dict"].items()}, copy.deepcopy(ck["config"])
        edit(sd, cfg)
        hpath = os.path.join(out, "hostile.pt")
        torch.save({"state_dict": sd, "config": cfg}, hpath)
        target = os.path.join(out, "hostile.safetensors")
        r = run_export(hpath, "-o", target)
        check(r.returncode == 2 and needle in r.stderr, f"{what}: refused, naming {needle!r} ({r.stderr.strip()[-200:]})")
        check(not os.path.exists(target), f"{what}: nothing written")

    # Another training code's checkpoint: its config uses other key names (and a bare state dict
    # has none), so the exporter infers every dimension from the tensor shapes and takes what no
    # shape holds from --config (this project's keys). The result must be the committed file.
    cfg = ck["config"]
    m, pol = cfg["motion"], cfg["policy"]
    tfs = {p: {k: m[p]["transformer"][k] for k in ("heads", "activation", "norm_first", "layer_norm_eps", "dropout")}
           for p in ("encoder", "noisy_encoder", "decoder")}
    not_in_shapes = {
        "joint_order": cfg["joint_order"],
        "motion": {
            "latent_tokens": m["latent_tokens"],
            **{p: {"transformer": tfs[p]} for p in tfs},
            "denoiser": {"transformer": {k: m["denoiser"]["transformer"][k]
                                         for k in ("heads", "activation", "norm_first", "layer_norm_eps", "dropout")}},
            "scene_encoder": {k: m["scene_encoder"][k] for k in ("grid", "voxel_size", "origin", "values")},
            "diffusion": {k: m["diffusion"][k] for k in ("inference_timesteps", "start", "beta_schedule")},
        },
        "policy": {k: pol[k] for k in ("controls", "euler_steps", "token_mlp_final_relu")},
    }
    cpath = os.path.join(out, "not-in-shapes.json")
    json.dump(not_in_shapes, open(cpath, "w"))
    for layout, ckpt in [
        ("other key names", {"state_dict": {"net." + k: v for k, v in ck["state_dict"].items()},
                             "config": {"d_latent": m["latent_dim"], "n_heads": 4, "lr": 3e-4}}),
        ("a bare state dict", dict(ck["state_dict"])),
        # Another code's config with this project's section names but other keys inside.
        ("overlapping section names", {
            "state_dict": {"model." + k: v for k, v in ck["state_dict"].items()},
            "config": {"motion": {"frames": 48, "fps": 10, "joints": 22},
                       "autoencoder": {"width": m["latent_dim"], "depth": 2},
                       "denoiser": {"layers": 2, "heads": 4},
                       "diffusion": {"steps": 1000, "schedule": "linear"},
                       "mean_pose": [0.0] * 66}}),
    ]:
        fpath = os.path.join(out, "foreign.pt")
        torch.save(ckpt, fpath)
        target = os.path.join(out, "foreign.safetensors")
        r = run_export(fpath, "-o", target, "--config", cpath)
        check(r.returncode == 0, f"{layout}: exported ({r.stderr.strip()[-300:]})")
        check("from the tensor shapes" in r.stderr, f"{layout}: says the config was inferred ({r.stderr.strip()[-200:]})")
        if layout == "overlapping section names":
            check("keys ignored: motion.frames, motion.fps, motion.joints, autoencoder.width" in r.stderr
                  and "mean_pose" in r.stderr, f"{layout}: lists the keys ignored ({r.stderr.strip()[-300:]})")
        if r.returncode == 0:
            fa, fb = safe_open(target, "pt"), safe_open(os.path.join(FIXTURES, "small", "model.safetensors"), "pt")
            ca, cb = json.loads(fa.metadata()["config"]), json.loads(fb.metadata()["config"])
            da, db = ca["motion"].pop("diffusion"), cb["motion"].pop("diffusion")
            betas_close = all(abs(da[k] - db[k]) <= 1e-6 * max(1.0, abs(db[k])) for k in ("beta_start", "beta_end"))
            same_rest = {k: v for k, v in da.items() if not k.startswith("beta_")} == \
                {k: v for k, v in db.items() if not k.startswith("beta_")}
            check(ca == cb and betas_close and same_rest, f"{layout}: the inferred config is the committed one")
            check(all(torch.equal(fa.get_tensor(k), fb.get_tensor(k)) for k in fb.keys()) and
                  sorted(fa.keys()) == sorted(fb.keys()), f"{layout}: the same tensors")
    # A --config entry the shapes contradict, and an unknown --config key, are named errors.
    bad = copy.deepcopy(not_in_shapes)
    bad["motion"]["latent_dim"] = 999
    json.dump(bad, open(cpath, "w"))
    r = run_export(fpath, "-o", os.path.join(out, "contradiction.safetensors"), "--config", cpath)
    check(r.returncode == 2 and "motion.latent_dim = 999" in r.stderr, f"a contradicting --config is refused ({r.stderr.strip()[-200:]})")
    bad = copy.deepcopy(not_in_shapes)
    bad["motion"]["shiny"] = 1
    json.dump(bad, open(cpath, "w"))
    r = run_export(fpath, "-o", os.path.join(out, "unknown.safetensors"), "--config", cpath)
    check(r.returncode == 2 and "unknown config key 'motion.shiny'" in r.stderr, f"an unknown --config key is refused ({r.stderr.strip()[-200:]})")
    # An optional section (motion.path) is a known --config key: the path fixture's engine file
    # read as a bare state dict (its metadata unread), its own config laid over the shapes.
    src = os.path.join(FIXTURES, "path", "model.safetensors")
    want = json.loads(safe_open(src, "pt").metadata()["config"])
    json.dump(want, open(cpath, "w"))
    target = os.path.join(out, "path.safetensors")
    r = run_export(src, "-o", target, "--config", cpath)
    check(r.returncode == 0, f"a --config with motion.path is accepted ({r.stderr.strip()[-300:]})")
    if r.returncode == 0:
        got = json.loads(safe_open(target, "pt").metadata()["config"])
        dg, dw = got["motion"].pop("diffusion"), want["motion"].pop("diffusion")
        check(got == want and all(abs(dg[k] - dw[k]) <= 1e-6 for k in ("beta_start", "beta_end")),
              "the path fixture's config comes back through --config")

    ppath = os.path.join(out, "paper.pt")
    torch.save({"state_dict": make_fixtures.seeded_state(default_config(), 12), "config": default_config()}, ppath)
    r = run_export(ppath, "-o", os.path.join(out, "paper.safetensors"))
    check(r.returncode == 0, f"export of the paper-size checkpoint exits 0 ({r.stderr.strip()[-300:]})")
    import gzip
    committed = os.path.join(out, "paper-committed.safetensors")
    with gzip.open(os.path.join(FIXTURES, "paper", "model.safetensors.gz"), "rb") as src, open(committed, "wb") as dst:
        dst.write(src.read())
    ok, why = same_engine_files(os.path.join(out, "paper.safetensors"), committed)
    check(ok, f"paper-size checkpoint (regenerated from its seed) → committed engine file {why}")

    # The model's own following (motion.follow), written by --follow-prior; refused out of range.
    fpath_out = os.path.join(out, "small-follow.safetensors")
    r = run_export(small_ckpt, "-o", fpath_out, "--follow-prior", "0.04", "--follow-sigma", "2")
    check(r.returncode == 0, f"--follow-prior 0.04 exits 0 ({r.stderr.strip()[-300:]})")
    if r.returncode == 0:
        cfg = json.loads(safe_open(fpath_out, "pt").metadata()["config"])
        check(cfg["motion"].get("follow") == {"prior": 0.04, "sigma": 2.0},
              f"--follow-prior writes motion.follow ({cfg['motion'].get('follow')})")
    r = run_export(small_ckpt, "-o", os.path.join(out, "small-follow-bad.safetensors"), "--follow-prior", "3")
    check(r.returncode == 2 and "motion.follow.prior = 3 is outside 0..=1" in r.stderr
          and not os.path.exists(os.path.join(out, "small-follow-bad.safetensors")),
          f"--follow-prior 3 is refused, naming the key ({r.stderr.strip()[-200:]})")

    print(f"{len(failures)} failed")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
