#!/usr/bin/env python3
"""Turn a training checkpoint into a humanflow engine file, and optionally a golden file.

    python tools/export.py CKPT -o MODEL.safetensors [--golden GOLDEN.safetensors]

CKPT is a `torch.save`d dict with `state_dict` and `config` (SPEC §8); a PyTorch Lightning
checkpoint (keys under a prefix such as `model.`, config under `hyper_parameters`) is accepted
too. Every unknown, missing or mis-shaped entry is reported at once, by name, and nothing is
written then (exit status 2).

The engine file is safetensors: every tensor as float32 under its SPEC §8 name, and in the
metadata `format` = "humanflow", `format_version`, and `config` (JSON).

With --golden, the reference model runs on seeded random inputs and the inputs and outputs are
written as the golden file of SPEC §8 that `humanflow verify MODEL GOLDEN` checks.
"""

import argparse
import json
import os
import sys
from collections import Counter

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import torch  # noqa: E402
from safetensors.torch import save_file  # noqa: E402

from humanflow_ref import HumanFlow, policy_act, sample_latent  # noqa: E402
from humanflow_ref import infer  # noqa: E402
from humanflow_ref.config import FORMAT_VERSION, default_config  # noqa: E402

# The engine's own checks of a config and its tensor manifest (engine/weights/manifest/mod.rs), from
# the humanflow package: the exporter keeps no list or check of its own.
try:
    from humanflow import manifest as engine  # noqa: E402
except ImportError as _e:  # reported when a checkpoint is read
    engine, ENGINE_MISSING = None, str(_e)


class ExportError(Exception):
    def __init__(self, path, problems):
        self.path, self.problems = path, problems
        super().__init__(f"{path}: {len(problems)} problem(s):\n" + "\n".join(f"  - {p}" for p in problems))


def _strip(key):
    """(prefix, name) with name starting at one of the engine's roots, or (None, key)."""
    parts = key.split(".")
    for i in range(len(parts)):
        if parts[i] in engine.ROOTS:
            return ".".join(parts[:i]), ".".join(parts[i:])
    return None, key


def _missing_keys(c, reference, at=""):
    """Key paths of `reference` that config `c` lacks, within the sections `c` has."""
    out = []
    for k, v in reference.items():
        path = f"{at}.{k}" if at else k
        if k not in c:
            if at or k not in ("motion", "policy"):
                out.append(path)
        elif isinstance(v, dict) and isinstance(c[k], dict):
            out += _missing_keys(c[k], v, path)
    return out


def _key_paths(c, at=""):
    """Every leaf key path of a nested dict, dotted (`motion.frames`)."""
    out = []
    for k, v in c.items():
        path = f"{at}{k}"
        if isinstance(v, dict) and v:
            out += _key_paths(v, path + ".")
        else:
            out.append(path)
    return out


def read_checkpoint(path, user_config=None):
    """(state_dict with SPEC names, config, notes); raises ExportError listing every problem.

    The config is the checkpoint's own when it uses this project's keys (weights/config.schema.json);
    otherwise (another training code's names, or none) it is inferred from the tensor shapes, with
    SPEC's defaults for what shapes cannot tell. `user_config` (--config FILE.json, this project's
    keys) is laid over either; an unknown key, or one the shapes contradict, is an error."""
    if engine is None:
        raise ExportError(path, ["the engine's config checks and tensor manifest come from the humanflow "
                                 f"package, which does not import ({ENGINE_MISSING}): pip install ./python"])
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - report any unreadable file the same way
        raise ExportError(path, [f"cannot read checkpoint: {e}"])
    problems, notes = [], []
    if not isinstance(ckpt, dict):
        raise ExportError(path, [f"checkpoint is a {type(ckpt).__name__}, expected a dict with state_dict and config"])
    state = ckpt.get("state_dict")
    if state is None and all(torch.is_tensor(v) for v in ckpt.values()) and ckpt:
        state = ckpt  # a bare state dict
    if state is None:
        problems.append("no `state_dict` entry")
        state = {}
    config = ckpt.get("config")
    if config is None and isinstance(ckpt.get("hyper_parameters"), dict):
        hp = ckpt["hyper_parameters"]
        config = hp.get("config", hp if "motion" in hp or "policy" in hp else None)

    prefixes = Counter(_strip(k)[0] for k in state)
    prefixes.pop(None, None)
    prefix = prefixes.most_common(1)[0][0] if prefixes else ""
    mapped = {}
    for key, value in state.items():
        p, name = _strip(key)
        if p is None or p != prefix:
            problems.append(f"unexpected entry {key!r}")
            continue
        if not torch.is_tensor(value):
            problems.append(f"entry {key!r} is a {type(value).__name__}, not a tensor")
            continue
        mapped[name] = value

    reference = default_config()
    user_config = user_config or {}
    try:
        infer.merge(reference, user_config, reference)
    except ValueError as e:
        raise ExportError(path, [f"--config: {e}"])
    # This project's configs are known by their `format_version` (with a `motion` and/or `policy`
    # section): such a config is read, and an unknown or missing key in it is an error. Any other
    # is another training code's, even where its section names are ours (`motion`, `diffusion`):
    # it is not read, and the config comes from the tensor shapes.
    own = isinstance(config, dict) and "format_version" in config and ("motion" in config or "policy" in config)
    if own:
        missing = _missing_keys(config, reference)
        if missing:
            problems.append(f"config is missing {', '.join(missing[:8])}{', …' if len(missing) > 8 else ''}")
        if config.get("format_version") != FORMAT_VERSION:
            problems.append(f"config format_version {config.get('format_version')!r}, this exporter writes {FORMAT_VERSION}")
        config = infer.merge(config, user_config, reference)
    elif mapped:
        if isinstance(config, dict) and config:
            ignored = _key_paths(config)
            shown = ", ".join(ignored[:24]) + (f", and {len(ignored) - 24} more" if len(ignored) > 24 else "")
            notes.append("the checkpoint's config is another training code's (no format_version): it is not read, "
                         f"and the config comes from the tensor shapes; keys ignored: {shown}")
        else:
            notes.append("no config in the checkpoint: the config comes from the tensor shapes")
        try:
            config, more = infer.infer_config(mapped, infer.merge(reference, user_config, reference), user_config)
            notes += more
        except (KeyError, IndexError) as e:
            raise ExportError(path, problems + [f"cannot infer the config: tensor {e} is missing"])
        except ValueError as e:
            raise ExportError(path, problems + [f"cannot infer the config: {e}"])
    else:
        problems.append("no `config` dict (nor hyper_parameters.config), and no tensors to infer one from")
        config = {}

    # The engine's own checks and manifest (the humanflow package): the exporter never writes a
    # file the engine refuses. Sizes out of bounds stop here, before the tensor list is built.
    expected = {}
    if config:
        engine_problems = engine.config_problems(config)
        problems += engine_problems
        if not engine_problems:
            expected = {t["name"]: t["shape"] for t in engine.tensor_manifest(config)["tensors"]}
    if expected:
        for name, shape in expected.items():
            if name not in mapped:
                problems.append(f"missing tensor {name} {shape}")
            elif list(mapped[name].shape) != shape:
                problems.append(f"shape mismatch for {name}: expected {shape}, got {list(mapped[name].shape)}")
            elif not mapped[name].is_floating_point():
                problems.append(f"{name} has dtype {mapped[name].dtype}, expected a float type")
            elif not torch.isfinite(mapped[name]).all():
                bad = (~torch.isfinite(mapped[name].reshape(-1))).nonzero()[0].item()
                problems.append(f"{name} holds a non-finite value ({mapped[name].reshape(-1)[bad].item()}) "
                                f"at flat index {bad}")
        for name in mapped:
            if expected and name not in expected:
                problems.append(f"unexpected entry {(prefix + '.' if prefix else '') + name!r}")
    if problems:
        raise ExportError(path, problems)
    return mapped, config, notes


def keep_f32(config):
    """The tensors kept in f32 whatever --dtype says (the manifest's `keep_f32`: the sampler's ᾱ
    table, the mean pose and the policy's normalisation, small and precision-critical)."""
    return {t["name"] for t in engine.tensor_manifest(config)["tensors"] if t["keep_f32"]}


def write_engine_file(state, config, out, training=None, dtype=torch.float32):
    f32 = keep_f32(config)
    tensors = {k: v.detach().to(torch.float32 if k in f32 else dtype).contiguous()
               for k, v in state.items()}
    meta = {"format": "humanflow", "format_version": str(FORMAT_VERSION), "config": json.dumps(config)}
    if training is not None:
        meta["training"] = training
    save_file(tensors, out, metadata=meta)


def build_model(state, config):
    model = HumanFlow(config)
    model.load_state_dict({k: v.to(torch.float32) for k, v in state.items()}, strict=True)
    return model.eval()


@torch.no_grad()
def golden(model, config, seed=0, batch=2, samples=4):
    """Seeded inputs and the reference's outputs for every group the model has (SPEC §8)."""
    g = torch.Generator().manual_seed(seed)

    def randn(*shape):
        return torch.randn(*shape, generator=g)

    out = {}
    if "motion" in config:
        m = config["motion"]
        T, d, tok = m["window"], m["latent_dim"], m["latent_tokens"]
        x = randn(batch, T, m["encoder"]["in_features"])
        out["encoder.input"], out["encoder.output"] = x, model.encode(x)
        x = randn(batch, T, m["noisy_encoder"]["in_features"])
        out["noisy_encoder.input"], out["noisy_encoder.output"] = x, model.encode_noisy(x)
        z = randn(batch, tok, d)
        out["decoder.input"], out["decoder.output"] = z, model.decode(z)
        gx, gy, gz = m["scene_encoder"]["grid"]
        grid = torch.randint(-1, 2, (batch, 1, gx, gy, gz), generator=g).to(torch.float32)
        out["scene_encoder.input"], out["scene_encoder.output"] = grid, model.scene_encoder(grid)
        xt, zn = randn(batch, tok, d), randn(batch, tok, d)
        t = torch.randint(0, m["diffusion"]["train_steps"], (batch,), generator=g)
        zs = randn(batch, m["scene_encoder"]["out_features"])
        out.update({"denoiser.x_t": xt, "denoiser.z_noisy": zn, "denoiser.t": t, "denoiser.z_scene": zs,
                    "denoiser.output": model.denoiser(xt, zn, t, zs)})
        steps = len(m["diffusion"]["inference_timesteps"])
        zn, zs = randn(samples, tok, d), randn(samples, m["scene_encoder"]["out_features"])
        noise = randn(steps, samples, tok, d)
        latent = sample_latent(model, zn, zs, noise)
        out.update({"sample.z_noisy": zn, "sample.z_scene": zs, "sample.noise": noise,
                    "sample.latent": latent, "sample.motion": model.decode(latent)})
    if "policy" in config:
        p = config["policy"]
        zn, zs = randn(batch, p["latent_tokens"], p["latent_dim"]), randn(batch, p["latent_dim"])
        goal, vel = randn(batch, 3), randn(batch, 3)
        pitch, roll = 0.2 * randn(batch), 0.2 * randn(batch)
        y0 = randn(batch, p["controls"] * p["horizon"])
        to_human = randn(batch, 3) if p.get("human_position", False) else None
        out.update({"policy.z_noisy": zn, "policy.z_scene": zs, "policy.goal": goal, "policy.velocity": vel,
                    "policy.pitch": pitch, "policy.roll": roll, "policy.y0": y0,
                    "policy.output": policy_act(model, zn, zs, goal, vel, pitch, roll, y0, to_human)})
        if to_human is not None:
            out["policy.to_human"] = to_human
    return {k: (v.to(torch.int64) if k == "denoiser.t" else v.to(torch.float32)).contiguous() for k, v in out.items()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint")
    ap.add_argument("-o", "--output", required=True, help="engine file to write (.safetensors)")
    ap.add_argument("--golden", help="also write a golden file for `humanflow verify`")
    ap.add_argument("--seed", type=int, default=0, help="seed of the golden inputs")
    ap.add_argument("--batch", type=int, default=2, help="batch of the golden per-module groups")
    ap.add_argument("--samples", type=int, default=4, help="samples S of the golden sampling run")
    ap.add_argument("--training", help="training record (JSON) to store in the engine file's metadata; "
                    "files without one are reported as untrained by the engine's commands")
    ap.add_argument("--config", metavar="FILE.json",
                    help="config entries (this project's keys, weights/config.schema.json) laid over the "
                         "checkpoint's config, or over SPEC's defaults when the config is inferred from "
                         "the tensor shapes (another training code's checkpoint)")
    ap.add_argument("--follow-prior", type=float, metavar="METRES",
                    help="the model's own following (config motion.follow.prior): its prior error on a visible "
                         "joint, chosen on validation with `humanflow eval --follow-prior A,B,...`; the engine's "
                         "commands use it unless told otherwise (absent: the engine's 0.02)")
    ap.add_argument("--follow-sigma", type=float, default=1.5, metavar="FRAMES",
                    help="with --follow-prior: the width of the residual's smoothing (motion.follow.sigma)")
    ap.add_argument("--dtype", choices=["f32", "f16"], default="f32",
                    help="storage of the engine file's tensors (f16 halves it; the engine computes in f32). "
                         "The golden file is then written from the f16-rounded weights")
    args = ap.parse_args(argv)
    if args.training is not None:
        try:
            json.loads(args.training)
        except ValueError as e:
            print(f"error: --training is not JSON: {e}", file=sys.stderr)
            return 2
    user_config = None
    if args.config:
        try:
            with open(args.config) as f:
                user_config = json.load(f)
        except (OSError, ValueError) as e:
            print(f"error: --config {args.config}: {e}", file=sys.stderr)
            return 2
        if not isinstance(user_config, dict):
            print(f"error: --config {args.config}: expected a JSON object", file=sys.stderr)
            return 2
    try:
        state, config, notes = read_checkpoint(args.checkpoint, user_config)
    except ExportError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for n in notes:
        print(f"note: {n}", file=sys.stderr)
    if args.follow_prior is not None:
        if "motion" not in config:
            print("error: --follow-prior: the checkpoint has no motion model", file=sys.stderr)
            return 2
        config["motion"]["follow"] = {"prior": args.follow_prior, "sigma": args.follow_sigma}
        bad = engine.config_problems(config)
        if bad:
            print(f"error: --follow-prior / --follow-sigma: {'; '.join(bad)}", file=sys.stderr)
            return 2
    dtype = {"f32": torch.float32, "f16": torch.float16}[args.dtype]
    if args.dtype == "f16":
        big = [k for k, v in state.items() if v.abs().max().item() > 65504]
        if big:
            print(f"error: --dtype f16: {', '.join(big)} exceed the f16 range", file=sys.stderr)
            return 2
        f32 = keep_f32(config)
        state = {k: v if k in f32 else v.to(torch.float16).to(torch.float32)
                 for k, v in state.items()}
    write_engine_file(state, config, args.output, args.training, dtype)
    print(f"wrote {args.output}: {len(state)} tensors, {sum(v.numel() for v in state.values()):,} values")
    if args.golden:
        torch.set_num_threads(max(1, torch.get_num_threads()))
        g = golden(build_model(state, config), config, args.seed, args.batch, args.samples)
        save_file(g, args.golden, metadata={"format": "humanflow-golden", "seed": str(args.seed)})
        print(f"wrote {args.golden}: groups {sorted({k.split('.')[0] for k in g})}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
