"""The engine's config checks, on the Python side: what `Config::problems()` in
engine/weights/config/checks.rs refuses, with the same messages, so that the exporter never writes a
file the engine would refuse. The size limits come from the one file both sides read,
engine/weights/limits.json. tests/cli/export_tool.rs feeds the same hostile configs to both sides
and compares the messages.

    problems(config) -> list of messages (empty when the engine would accept the config)
"""

import json
import math
import os
from decimal import Decimal

HERE = os.path.dirname(os.path.abspath(__file__))
LIMITS_FILE = os.path.join(HERE, "..", "..", "engine", "weights", "limits.json")
FORMAT_VERSION = 1
ACTIVATIONS = ("relu", "gelu", "gelu_tanh")


def limits():
    with open(LIMITS_FILE) as f:
        return {k: v for k, v in json.load(f).items() if not k.startswith("_")}


def rust_float(x):
    """A float as Rust's `{}` Display writes it (no exponent, integers without `.0`)."""
    x = float(x)
    if math.isnan(x):
        return "NaN"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if x == int(x) and abs(x) < 1e16:
        s = str(int(x))
        return "-0" if s == "0" and math.copysign(1, x) < 0 else s
    return format(Decimal(repr(x)), "f")


def _bound(p, key, v, lo, hi):
    if v < lo or v > hi:
        p.append(f"{key} = {v} is outside {lo}..={hi}")


def _bound_transformer(p, at, t, L):
    _bound(p, f"{at}.d_model", t["d_model"], 1, L["width"])
    _bound(p, f"{at}.layers", t["layers"], 1, L["layers"])
    _bound(p, f"{at}.heads", t["heads"], 1, L["heads"])
    _bound(p, f"{at}.ff", t["ff"], 1, L["ff"])
    eps = float(t["layer_norm_eps"])
    if not (math.isfinite(eps) and 0.0 < eps < 1.0):
        p.append(f"{at}.layer_norm_eps = {rust_float(eps)} must be in (0, 1)")
    dr = float(t["dropout"])
    if not (0.0 <= dr < 1.0):
        p.append(f"{at}.dropout = {rust_float(dr)} must be in [0, 1)")


def _out_of_bounds(c, L):
    p = []
    m = c.get("motion")
    if m is not None:
        _bound(p, "motion.joints", m["joints"], 1, L["joints"])
        _bound(p, "motion.window", m["window"], 1, L["window"])
        _bound(p, "motion.latent_dim", m["latent_dim"], 1, L["width"])
        _bound(p, "motion.latent_tokens", m["latent_tokens"], 1, L["window"])
        if m.get("path") is not None:
            _bound(p, "motion.path.latent_dim", m["path"]["latent_dim"], 1, L["width"])
        if m.get("follow") is not None:
            for key, hi in (("prior", 1.0), ("sigma", float(m["window"]))):
                v = float(m["follow"][key])
                if not (math.isfinite(v) and 0.0 <= v <= hi):
                    p.append(f"motion.follow.{key} = {rust_float(v)} is outside 0..={rust_float(hi)}")
        for name in ("encoder", "noisy_encoder"):
            e = m[name]
            _bound(p, f"motion.{name}.in_features", e["in_features"], 1, L["width"])
            _bound(p, f"motion.{name}.down_blocks", e["down_blocks"], 0, L["blocks"])
            _bound_transformer(p, f"motion.{name}.transformer", e["transformer"], L)
        d = m["decoder"]
        _bound(p, "motion.decoder.out_features", d["out_features"], 1, L["width"])
        _bound(p, "motion.decoder.up_blocks", d["up_blocks"], 0, L["blocks"])
        _bound_transformer(p, "motion.decoder.transformer", d["transformer"], L)
        s = m["scene_encoder"]
        for a, n in zip("xyz", s["grid"]):
            _bound(p, f"motion.scene_encoder.grid.{a}", n, 1, L["grid_axis"])
        if all(1 <= n <= L["grid_axis"] for n in s["grid"]):
            _bound(p, "motion.scene_encoder.grid voxels", math.prod(s["grid"]), 1, L["grid_voxels"])
        vs = float(s["voxel_size"])
        if not (math.isfinite(vs) and vs > 0.0):
            p.append(f"motion.scene_encoder.voxel_size = {rust_float(vs)} must be a positive number of metres")
        if not all(math.isfinite(float(o)) for o in s["origin"]):
            p.append("motion.scene_encoder.origin is not finite")
        v = s["values"]
        if not all(math.isfinite(float(v[k])) for k in ("occupied", "unknown", "free")):
            p.append("motion.scene_encoder.values are not finite")
        _bound(p, "motion.scene_encoder.channels (layers)", len(s["channels"]), 1, L["conv_layers"])
        for i, ch in enumerate(s["channels"]):
            _bound(p, f"motion.scene_encoder.channels[{i}]", ch, 1, L["width"])
        _bound(p, "motion.scene_encoder.out_features", s["out_features"], 1, L["width"])
        _bound(p, "motion.denoiser.t_embed_dim", m["denoiser"]["t_embed_dim"], 1, L["width"])
        _bound_transformer(p, "motion.denoiser.transformer", m["denoiser"]["transformer"], L)
        df = m["diffusion"]
        _bound(p, "motion.diffusion.train_steps", df["train_steps"], 1, L["train_steps"])
        _bound(p, "motion.diffusion.inference_timesteps (count)", len(df["inference_timesteps"]), 1,
               min(max(df["train_steps"], 1), L["train_steps"]))
        b0, b1 = float(df["beta_start"]), float(df["beta_end"])
        if not (math.isfinite(b0) and math.isfinite(b1) and b0 > 0.0 and b1 < 1.0 and b0 <= b1):
            p.append(f"motion.diffusion: beta_start {rust_float(b0)} and beta_end {rust_float(b1)} "
                     "must satisfy 0 < beta_start ≤ beta_end < 1")
    pc = c.get("policy")
    if pc is not None:
        _bound(p, "policy.latent_dim", pc["latent_dim"], 1, L["width"])
        _bound(p, "policy.latent_tokens", pc["latent_tokens"], 1, L["window"])
        _bound(p, "policy.horizon", pc["horizon"], 1, L["horizon"])
        _bound(p, "policy.controls", pc["controls"], 1, L["horizon"])
        _bound(p, "policy.euler_steps", pc["euler_steps"], 1, L["euler_steps"])
        if pc.get("conditioning") == "past_joints":
            if pc["latent_dim"] < 4 * 22:
                p.append(f"policy.latent_dim {pc['latent_dim']}: past_joints tokens hold 88 values (22 joints × 3 and their mask)")
            if pc.get("human_position", False):
                p.append("policy: human_position and conditioning past_joints exclude each other (past joints already say where the human is)")
        for key in ("token_mlp", "hidden"):
            lst = pc[key]
            _bound(p, f"policy.{key} (layers)", len(lst), 1, L["mlp_layers"])
            for i, w in enumerate(lst):
                _bound(p, f"policy.{key}[{i}]", w, 1, L["width"])
    return p


def _check_transformer(p, at, t, L):
    d, h = t["d_model"], t["heads"]
    if h == 0 or d % h != 0:
        p.append(f"{at}: d_model {d} does not divide into {h} heads")
    elif d // h > L["head_dim"]:
        p.append(f"{at}: head dimension {d // h} exceeds the engine's {L['head_dim']}")
    if t["activation"] not in ACTIVATIONS:
        p.append(f"{at}: unknown activation {json.dumps(t['activation'])} (relu, gelu, gelu_tanh)")
    if t["layers"] == 0 or t["ff"] == 0:
        p.append(f"{at}: layers and ff must be ≥ 1")


def _pose_width(p, m):
    """(what the transformers' width is called, that width): latent_dim, or with `motion.path`
    latent_dim less the path's features (a problem when that leaves none)."""
    path = m.get("path")
    if path is None:
        return f"latent_dim {m['latent_dim']}", m["latent_dim"]
    w = path["latent_dim"]
    if w >= m["latent_dim"]:
        p.append(f"motion.path.latent_dim {w} leaves no pose features of latent_dim {m['latent_dim']}")
    pose = m["latent_dim"] - w
    return f"latent_dim {m['latent_dim']} less path.latent_dim {w}, {pose}", pose


def problems(c):
    """Every problem the engine would report for config dict `c` (same order, same words)."""
    L = limits()
    bounds = _out_of_bounds(c, L)
    if bounds:
        return bounds
    p = []
    if c.get("format_version") != FORMAT_VERSION:
        p.append(f"config format_version {c.get('format_version')} is not the {FORMAT_VERSION} this engine reads")
    m, pc = c.get("motion"), c.get("policy")
    if m is None and pc is None:
        p.append("config has neither `motion` nor `policy`")
    if m is not None:
        if len(c["joint_order"]) != m["joints"]:
            p.append(f"joint_order names {len(c['joint_order'])} joints, motion.joints is {m['joints']}")
        width, pose = _pose_width(p, m)
        for name in ("motion.encoder", "motion.noisy_encoder"):
            e = m[name.split(".")[1]]
            _check_transformer(p, f"{name}.transformer", e["transformer"], L)
            if e["transformer"]["d_model"] != pose:
                p.append(f"{name}: d_model {e['transformer']['d_model']} differs from {width}")
            k = e["down_blocks"]
            if m["window"] >> k != m["latent_tokens"] or m["window"] % (1 << k) != 0:
                p.append(f"{name}: {k} down blocks take {m['window']} frames to "
                         f"{rust_float(m['window'] / (1 << k))}, not latent_tokens {m['latent_tokens']}")
        _check_transformer(p, "motion.decoder.transformer", m["decoder"]["transformer"], L)
        if m["decoder"]["transformer"]["d_model"] != pose:
            p.append(f"motion.decoder: d_model {m['decoder']['transformer']['d_model']} differs from {width}")
        up = m["decoder"]["up_blocks"]
        if m["latent_tokens"] << up != m["window"]:
            p.append(f"motion.decoder: {up} up blocks take {m['latent_tokens']} tokens to "
                     f"{m['latent_tokens'] << up} frames, not window {m['window']}")
        s = m["scene_encoder"]
        if not s["channels"] or 0 in s["grid"]:
            p.append("motion.scene_encoder: needs ≥ 1 conv layer and a non-empty grid")
        _check_transformer(p, "motion.denoiser.transformer", m["denoiser"]["transformer"], L)
        d = m["diffusion"]
        if d["beta_schedule"] != "linear":
            p.append(f"motion.diffusion.beta_schedule {json.dumps(d['beta_schedule'])}: the engine computes linear")
        if d["prediction"] != "x0":
            p.append(f"motion.diffusion.prediction {json.dumps(d['prediction'])}: the engine runs x0-prediction")
        if d["clip_x0"]:
            p.append("motion.diffusion.clip_x0 is true: the engine does not clip")
        if d["start"] not in ("noisy_latent", "pure_noise"):
            p.append(f"motion.diffusion.start {json.dumps(d['start'])}: noisy_latent or pure_noise")
        ts = d["inference_timesteps"]
        if not ts:
            p.append("motion.diffusion.inference_timesteps is empty")
        if any(b >= a for a, b in zip(ts, ts[1:])):
            p.append(f"motion.diffusion.inference_timesteps {json.dumps(ts)} are not decreasing")
        big = next((t for t in ts if t >= d["train_steps"]), None)
        if big is not None:
            p.append(f"motion.diffusion.inference_timesteps holds {big} ≥ train_steps {d['train_steps']}")
    if pc is not None:
        if not pc["token_mlp"] or not pc["hidden"] or pc["euler_steps"] == 0 or pc["controls"] * pc["horizon"] == 0:
            p.append("policy: token_mlp, hidden, euler_steps and horizon × controls must be non-empty")
        if m is not None:
            p.extend(policy_motion_problems(pc, m))
    return p


def policy_motion_problems(pc, m):
    """Why policy config `pc` cannot read the latents of motion config `m` (the engine's
    PolicyConfig::motion_problems, worded the same): z_noisy's tokens and width against E_B's
    output (not for the past-joints ablation, whose tokens are joints), z_S's width against E_S's."""
    p = []
    if pc.get("conditioning", "latent") == "latent" and \
            (pc["latent_tokens"], pc["latent_dim"]) != (m["latent_tokens"], m["latent_dim"]):
        p.append(f"the policy reads z_noisy of {pc['latent_tokens']} tokens × {pc['latent_dim']} and the motion "
                 f"model's E_B writes {m['latent_tokens']} × {m['latent_dim']}")
    if pc["latent_dim"] != m["scene_encoder"]["out_features"]:
        p.append(f"the policy reads z_S of {pc['latent_dim']} features and the motion model's E_S writes "
                 f"{m['scene_encoder']['out_features']}")
    return p


# Keys the engine reads that SPEC's configs do not have (so not in the default config): this
# project's extensions, off when absent.
OPTIONAL_KEYS = {"policy.human_position", "policy.conditioning", "motion.path", "motion.follow"}
# The keys inside an optional section.
OPTIONAL_SECTIONS = {"motion.path": {"latent_dim": 0}, "motion.follow": {"prior": 0.0, "sigma": 0.0}}


def unknown_keys(c, reference):
    """Keys of config `c` that the reference config (every key the engine reads) does not have,
    as dotted paths; the engine refuses them (serde deny_unknown_fields)."""
    out = []

    def walk(a, b, at):
        if isinstance(a, dict) and isinstance(b, dict):
            for k, v in a.items():
                if k not in b:
                    if f"{at}{k}" not in OPTIONAL_KEYS:
                        out.append(f"{at}{k}")
                    elif f"{at}{k}" in OPTIONAL_SECTIONS:
                        walk(v, OPTIONAL_SECTIONS[f"{at}{k}"], f"{at}{k}.")
                else:
                    walk(v, b[k], f"{at}{k}.")
    walk(c, reference, "")
    return out


if __name__ == "__main__":
    # python tools/humanflow_ref/validate.py CONFIGS.json: a JSON list of configs in, the list of
    # each one's problems out (what tests/cli/export_tool.rs compares with the engine's).
    # python tools/humanflow_ref/validate.py --default: the reference's default config (SPEC).
    import sys
    if sys.argv[1] == "--tensors":
        # python tools/humanflow_ref/validate.py --tensors CONFIGS.json: each config's tensor
        # list (name → shape) from the reference modules.
        sys.path.insert(0, os.path.dirname(HERE))
        from humanflow_ref.model import expected_tensors
        with open(sys.argv[2]) as f:
            print(json.dumps([expected_tensors(c) for c in json.load(f)]))
        sys.exit(0)
    if sys.argv[1] == "--default":
        sys.path.insert(0, os.path.dirname(HERE))
        from humanflow_ref.config import default_config
        print(json.dumps(default_config()))
        sys.exit(0)
    with open(sys.argv[1]) as f:
        configs = json.load(f)
    print(json.dumps([problems(c) for c in configs], ensure_ascii=False))
