"""The model configuration: a plain dict, stored in checkpoints and engine files.

Every dimension lives here; the engine reads the same dict from the weights file and refuses a
file whose tensors disagree with it.
"""

import copy

SMPL_JOINTS = [
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist",
]

FORMAT_VERSION = 1


def _transformer(d_model, layers, heads, ff, activation):
    return {
        "d_model": d_model,
        "layers": layers,
        "heads": heads,
        "ff": ff,
        "activation": activation,  # "relu" | "gelu" (erf) | "gelu_tanh"
        "norm_first": False,  # PyTorch's default post-norm
        "layer_norm_eps": 1e-5,
        "dropout": 0.1,  # training only
    }


def default_config():
    """The paper's sizes (supplementary §I) with the SPEC's decisions."""
    joints, window, latent = 22, 48, 128
    steps = 100
    return {
        "format_version": FORMAT_VERSION,
        "joint_order": list(SMPL_JOINTS),
        "motion": {
            "joints": joints,
            "window": window,
            "latent_dim": latent,
            "latent_tokens": window // 4,
            # E: clean joints; E_B: filled joints ++ per-joint visibility mask (SPEC §2).
            "encoder": {"in_features": 3 * joints, "down_blocks": 2,
                        "transformer": _transformer(latent, 6, 8, 4 * latent, "relu")},
            "noisy_encoder": {"in_features": 3 * joints + joints, "down_blocks": 2,
                              "transformer": _transformer(latent, 6, 8, 4 * latent, "relu")},
            "decoder": {"out_features": 3 * joints, "up_blocks": 2,
                        "transformer": _transformer(latent, 6, 8, 4 * latent, "relu")},
            "scene_encoder": {
                "grid": [32, 32, 16],
                "voxel_size": 0.125,
                "origin": [-2.0, -2.0, 0.0],
                "channels": [8, 16, 32],
                "out_features": latent,
                "values": {"occupied": 1.0, "unknown": 0.0, "free": -1.0},
            },
            "denoiser": {
                "t_embed_dim": 256,
                "transformer": _transformer(256, 10, 8, 1024, "gelu"),
                "film": True,
            },
            "diffusion": {
                "train_steps": steps,
                "beta_schedule": "linear",
                "beta_start": 1e-4,
                "beta_end": 2e-2,
                "prediction": "x0",
                "clip_x0": False,
                "inference_timesteps": list(range(90, -1, -10)),
                # x_start = √ᾱ_t0·z_noisy + √(1−ᾱ_t0)·ε ("noisy_latent") or ε ("pure_noise").
                "start": "noisy_latent",
            },
        },
        "policy": {
            "latent_dim": latent,
            "latent_tokens": window // 4,
            "horizon": 20,
            "controls": 3,  # [thrust, pitch ref, roll ref]
            "token_mlp": [64, 32, 8],
            "token_mlp_final_relu": True,
            "hidden": [256, 128, 64],
            "euler_steps": 10,
        },
    }


def small_config():
    """A smaller model of other sizes (every dimension differs) for fast tests."""
    cfg = default_config()
    m = cfg["motion"]
    m["latent_dim"] = 64
    for part, heads, layers in (("encoder", 4, 2), ("noisy_encoder", 4, 2), ("decoder", 2, 1)):
        m[part]["transformer"] = _transformer(64, layers, heads, 96, "relu")
    m["decoder"]["transformer"]["norm_first"] = True
    m["scene_encoder"].update({"grid": [12, 10, 6], "voxel_size": 0.25, "origin": [-1.5, -1.25, 0.0],
                               "channels": [4, 6, 10], "out_features": 64})
    m["denoiser"] = {"t_embed_dim": 40, "transformer": _transformer(96, 3, 6, 200, "gelu"), "film": True}
    m["denoiser"]["transformer"]["norm_first"] = True
    m["diffusion"]["train_steps"] = 50
    m["diffusion"]["inference_timesteps"] = [45, 30, 15, 0]
    cfg["policy"].update({"latent_dim": 64, "horizon": 8, "token_mlp": [24, 12, 5],
                          "token_mlp_final_relu": False, "hidden": [48, 40, 20], "euler_steps": 6})
    return cfg


def with_path(cfg, width):
    """`cfg` with the trajectory path (README *Two paths*): `width` latent features beside
    the pose's, so `motion.latent_dim` (what the denoiser, E_S's z_S and the policy see) grows
    by `width`; E's, E_B's and D's transformers keep their width."""
    cfg = copy.deepcopy(cfg)
    m = cfg["motion"]
    m["path"] = {"latent_dim": width}
    m["latent_dim"] += width
    m["scene_encoder"]["out_features"] = m["latent_dim"]
    if "policy" in cfg:
        cfg["policy"]["latent_dim"] = m["latent_dim"]
    return cfg


def with_down_blocks(cfg, k):
    """`cfg` with `k` stride-2 blocks in E and E_B and `k` up blocks in D (and in the path
    modules, which follow them): `window / 2^k` latent tokens. SPEC §2 has k = 2 (12 tokens);
    the policy's z_noisy tokens follow."""
    cfg = copy.deepcopy(cfg)
    m = cfg["motion"]
    if k < 0 or m["window"] % (1 << k):
        raise ValueError(f"{k} down blocks: the window of {m['window']} frames is not a multiple of 2^{k}")
    for part in ("encoder", "noisy_encoder"):
        m[part]["down_blocks"] = k
    m["decoder"]["up_blocks"] = k
    m["latent_tokens"] = m["window"] >> k
    if "policy" in cfg:
        cfg["policy"]["latent_tokens"] = m["latent_tokens"]
    return cfg


def policy_state_features(p):
    """goal 3, velocity 3, pitch, roll (SPEC §4), and with this project's `human_position`
    extension the vector from the MAV to the human (3)."""
    return 3 + 3 + 1 + 1 + (3 if p.get("human_position", False) else 0)


def policy_input_features(p):
    """[cm(z_noisy) flattened, cs(z_S), goal 3, velocity 3, pitch, roll, (to_human 3), y, t]
    (SPEC §8)."""
    tok = p["token_mlp"][-1]
    return p["latent_tokens"] * tok + tok + policy_state_features(p) + p["controls"] * p["horizon"] + 1


def copy_config(cfg):
    return copy.deepcopy(cfg)
