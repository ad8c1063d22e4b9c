"""The engine config of a checkpoint from its tensors (SPEC §8 names): every dimension is read
from a shape, and only what shapes cannot tell comes from `base` (SPEC's defaults, overridden
by the user's --config file): attention heads, activations, norm placement, layer-norm eps,
dropout, the window (latent tokens × 2^down blocks), inference timesteps, the start rule, the
scene grid, its values, the joint order and the policy's controls per step.

    infer_config(state, base) -> (config, notes)

`notes` lists what came from `base` rather than from shapes. A key `base` sets that a shape
contradicts is an error naming both (raised as ValueError).
"""

import copy
import math

from .config import policy_state_features

# Keys the engine reads that SPEC's configs do not have (so not in the default config): this
# project's extensions, off when absent.
OPTIONAL_KEYS = {"policy.human_position", "policy.conditioning", "motion.path", "motion.follow"}
# The keys inside an optional section.
OPTIONAL_SECTIONS = {"motion.path": {"latent_dim": 0}, "motion.follow": {"prior": 0.0, "sigma": 0.0}}


def _count(state, fmt):
    n = 0
    while fmt.format(n) in state:
        n += 1
    return n


def _shape(state, name):
    return list(state[name].shape)


class Contradiction(ValueError):
    pass


def _set(cfg_part, key, value, at, given):
    """Set a dimension read from the shapes; if the user's config gave a different value, that
    is a contradiction."""
    path = f"{at}.{key}"
    if path in given and given[path] != value:
        raise Contradiction(f"--config says {path} = {given[path]!r}, the tensors say {value!r}")
    cfg_part[key] = value


def _flatten(d, at=""):
    out = {}
    for k, v in d.items():
        p = f"{at}.{k}" if at else k
        if isinstance(v, dict):
            out.update(_flatten(v, p))
        else:
            out[p] = v
    return out


def infer_config(state, base, given=None):
    """(config, notes) for a state dict with SPEC §8 names; `base` is a full config whose
    non-shape entries are used; `given` the user's own --config entries (flattened dotted
    keys), which the shapes must not contradict."""
    given = _flatten(given or {})
    cfg = copy.deepcopy(base)
    notes = []
    has_motion = "encoder.down.0.c1.weight" in state
    has_policy = "policy.net.0.weight" in state
    if not has_motion:
        cfg.pop("motion", None)
    if not has_policy:
        cfg.pop("policy", None)
    if has_motion:
        m = cfg["motion"]
        d = _shape(state, "encoder.down.0.c1.weight")[0]
        if "path_encoder.down.0.c1.weight" in state:
            # The trajectory path (README *Two paths*): its features follow E's in the latent.
            w = _shape(state, "path_encoder.down.0.c1.weight")[0]
            m["path"] = m.get("path") or {}
            _set(m["path"], "latent_dim", w, "motion.path", given)
            d += w
        else:
            m.pop("path", None)
        _set(m, "latent_dim", d, "motion", given)
        for part in ("encoder", "noisy_encoder"):
            e = m[part]
            _set(e, "in_features", _shape(state, f"{part}.down.0.c1.weight")[1], f"motion.{part}", given)
            _set(e, "down_blocks", _count(state, part + ".down.{}.c1.weight"), f"motion.{part}", given)
            _transformer(state, e["transformer"], f"{part}.tf.layers.{{}}.", f"motion.{part}.transformer", given)
        dec = m["decoder"]
        _set(dec, "up_blocks", _count(state, "decoder.up.{}.c1.weight"), "motion.decoder", given)
        _set(dec, "out_features", _shape(state, "decoder.proj.weight")[0], "motion.decoder", given)
        _transformer(state, dec["transformer"], "decoder.tf.layers.{}.", "motion.decoder.transformer", given)
        s = m["scene_encoder"]
        chans, k = [], 0
        while f"scene_encoder.net.{2 * k}.weight" in state:
            chans.append(_shape(state, f"scene_encoder.net.{2 * k}.weight")[0])
            k += 1
        _set(s, "channels", chans, "motion.scene_encoder", given)
        _set(s, "out_features", _shape(state, "scene_encoder.fc.weight")[0], "motion.scene_encoder", given)
        den = m["denoiser"]
        steps, t_dim = _shape(state, "denoiser.t_emb.weight")
        _set(den, "t_embed_dim", t_dim, "motion.denoiser", given)
        _set(den, "film", "denoiser.film.0.weight" in state, "motion.denoiser", given)
        _transformer(state, den["transformer"], "denoiser.layers.{}.", "motion.denoiser.transformer", given)
        _set(m, "joints", _shape(state, "mean_pose")[0], "motion", given)
        dif = m["diffusion"]
        _set(dif, "train_steps", steps, "motion.diffusion", given)
        if "schedule.alphas_cumprod" in state:
            ab = state["schedule.alphas_cumprod"].double()
            b0 = float(1 - ab[0])
            b1 = float(1 - ab[-1] / ab[-2]) if len(ab) > 1 else b0
            # The engine runs the file's ᾱ table; these two are the config's description of it.
            dif["beta_start"], dif["beta_end"] = round(b0, 10), round(b1, 10)
        # Not in any shape: the window follows from the latent tokens of base.
        window = m["latent_tokens"] << m["encoder"]["down_blocks"]
        if "motion.window" in given and given["motion.window"] != window:
            m["window"] = given["motion.window"]
        else:
            m["window"] = window
        if len(cfg.get("joint_order", [])) != m["joints"]:
            notes.append(f"joint_order from --config/SPEC has {len(cfg.get('joint_order', []))} names for "
                         f"{m['joints']} joints")
        ts = dif["inference_timesteps"]
        if ts and max(ts) >= steps:
            raise Contradiction(f"inference_timesteps {ts} (from --config or SPEC) reach past the "
                                f"{steps} training steps the tensors hold; give motion.diffusion.inference_timesteps")
        notes.append("from --config or SPEC defaults (no tensor holds them): heads, activation, norm_first, "
                     "layer_norm_eps, window / latent_tokens, inference_timesteps, start, scene grid, "
                     "voxel_size, origin, occupancy values, joint_order")
    if has_policy:
        p = cfg["policy"]
        tok = []
        while f"policy.cm.{2 * len(tok)}.weight" in state:
            tok.append(_shape(state, f"policy.cm.{2 * len(tok)}.weight")[0])
        _set(p, "token_mlp", tok, "policy", given)
        _set(p, "latent_dim", _shape(state, "policy.cm.0.weight")[1], "policy", given)
        widths = []
        while f"policy.net.{2 * len(widths)}.weight" in state:
            widths.append(_shape(state, f"policy.net.{2 * len(widths)}.weight")[0])
        y = widths[-1]
        _set(p, "hidden", widths[:-1], "policy", given)
        controls = p["controls"]
        if y % controls:
            raise Contradiction(f"policy output {y} is not a multiple of policy.controls {controls}")
        _set(p, "horizon", y // controls, "policy", given)
        first_in = _shape(state, "policy.net.0.weight")[1]
        t_out = tok[-1]
        tokens = (first_in - t_out - policy_state_features(p) - y - 1) / t_out
        if tokens != int(tokens) or tokens < 1:
            raise Contradiction(f"policy.net.0 reads {first_in} features, which no latent token count gives")
        _set(p, "latent_tokens", int(tokens), "policy", given)
        notes.append("policy: controls, euler_steps and token_mlp_final_relu from --config or SPEC defaults")
    return cfg, notes


def _transformer(state, t, fmt, at, given):
    layers = _count(state, fmt + "linear1.weight")
    _set(t, "layers", layers, at, given)
    if layers:
        ff, dm = _shape(state, fmt.format(0) + "linear1.weight")
        _set(t, "ff", ff, at, given)
        _set(t, "d_model", dm, at, given)
        if dm % t["heads"]:
            raise Contradiction(f"{at}.heads = {t['heads']} (from --config or SPEC) does not divide the "
                                f"tensors' d_model {dm}; give {at}.heads")


def merge(base, overrides, reference, at=""):
    """`base` with `overrides` laid over it (nested); a key the reference config does not have
    is an error naming it."""
    out = copy.deepcopy(base)
    for k, v in overrides.items():
        path = f"{at}.{k}" if at else k
        # An optional key (one SPEC's defaults leave out, e.g. motion.path) is known too.
        if k not in reference and path not in OPTIONAL_KEYS:
            raise ValueError(f"unknown config key {path!r} (see weights/config.schema.json)")
        ref = reference[k] if k in reference else OPTIONAL_SECTIONS.get(path)
        if isinstance(v, dict) and isinstance(ref, dict):
            out[k] = merge(out.get(k, {}), v, ref, path)
        else:
            out[k] = copy.deepcopy(v)
    return out


def is_number(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
