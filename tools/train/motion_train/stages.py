"""What the trainer trains: the skeleton's joints and feet, the modules of each stage, and the
model configs by name."""

from humanflow_ref.config import default_config, small_config  # noqa: F401


PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19]
FEET = [7, 8, 10, 11]  # ankles, toes
# Joints of the skeleton (SPEC §1, SMPL-22) and features of a frame; a run's config must agree.
J = len(PARENTS)
FEATURES = 3 * J
STAGES = {"ae": ("encoder", "decoder"), "diffusion": ("noisy_encoder", "scene_encoder", "denoiser")}
# With `motion.path`, each stage also trains the path's modules of the same role.
PATH_STAGES = {"ae": ("path_encoder", "path_decoder"), "diffusion": ("noisy_path_encoder",)}


def stage_modules(stage, path):
    """The modules a stage trains (with a path, the path's too)."""
    return list(STAGES[stage]) + (list(PATH_STAGES[stage]) if path else [])


# Decoded-motion terms of the diffusion stage are computed in decimetres, so that they weigh
# about as much as the latent term (which is divided by the latent variance).
DECODED_SCALE = 10.0


def presets():
    """Model configs by name. `cpu` is the shipped default: the paper's autoencoder and scene
    grid, a narrower and shallower denoiser and a lighter scene encoder, sized to train on two
    CPU cores in a few hours (see weights/README.md)."""
    cpu = default_config()
    m = cpu["motion"]
    m["denoiser"]["transformer"].update({"layers": 6, "ff": 512})
    m["scene_encoder"]["channels"] = [4, 8, 16]
    # Measured on this data (250–400 steps of the autoencoder): pre-norm layers without dropout
    # reach a 10× lower loss than PyTorch's post-norm default with dropout 0.1, and run 1.6×
    # faster on the CPU.
    for part in ("encoder", "noisy_encoder", "decoder"):
        m[part]["transformer"].update({"norm_first": True, "dropout": 0.0})
    m["denoiser"]["transformer"].update({"norm_first": True, "dropout": 0.0})
    # For tests: every dimension small, but SPEC §2's grid (what make-train-data writes).
    tiny = small_config()
    spec_grid = default_config()["motion"]["scene_encoder"]
    tiny["motion"]["scene_encoder"].update({k: spec_grid[k] for k in ("grid", "voxel_size", "origin")})
    tiny["motion"]["scene_encoder"]["channels"] = [2, 3, 4]
    return {"paper": default_config(), "cpu": cpu, "tiny": tiny}
