#!/usr/bin/env python3
"""The training code for real, on a tiny config for a few steps (CI; never full training).

    python tools/train/test_train.py HUMANFLOW_BINARY DATA_DIR OUT_DIR

Writes training material for three clips with the engine (`humanflow make-train-data`), runs
the autoencoder probe (`ae_probe.py`) on it, trains both stages of the `tiny` preset, checks
that each loss falls, that a restart resumes, that the exported weights equal the
training-time network (normalisation folded into the first and last convolutions), and that
`humanflow verify` passes on the export. Prints 'N passed, M failed'.
"""

import json
import shutil
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

import torch  # noqa: E402

import ae_probe  # noqa: E402
import train  # noqa: E402
from humanflow_ref import HumanFlow  # noqa: E402

import train_checks  # noqa: E402
from train_checks import check, export_and_verify, losses  # noqa: E402
from test_train_parts import path_part, policy_part, tokens_part, torchrun_part  # noqa: E402


def main():
    binary, data, out = sys.argv[1], sys.argv[2], sys.argv[3]
    os.makedirs(out, exist_ok=True)
    split = json.load(open(os.path.join(ROOT, "weights/splits/bandai.json")))
    clips = [c for c in split["train"] if "walk" in c][:3]
    tiny_split = dict(split, train=clips)
    split_path = os.path.join(out, "split.json")
    json.dump(tiny_split, open(split_path, "w"))
    shards = os.path.join(out, "data")
    subprocess.run([binary, "make-train-data", "--data", data, "--split", split_path, "--stride", "8",
                    "--variants", "2", "--clips-per-shard", "2", "-o", shards], check=True)
    check("make-train-data wrote shards", len(os.listdir(shards)) >= 1, str(os.listdir(shards)))
    probe = ae_probe.main(["--data", shards, "--val-data", shards, "--subset", "8", "--steps", "30",
                           "--warmup", "3", "--batch", "8", "--layers", "1", "--threads", "2"])
    check("the autoencoder probe runs and its subset error falls", probe[-1][1] < 0.7 * probe[0][1],
          f"{probe[0][1]:.1f} → {probe[-1][1]:.1f} mm")
    first = probe
    probe = ae_probe.main(["--data", shards, "--val-data", shards, "--subset", "8", "--steps", "30",
                           "--warmup", "3", "--batch", "8", "--layers", "1", "--threads", "2", "--centre",
                           "--eps", "1e-12", "--final-norm"])
    check("the probe with centred inputs and a final LayerNorm runs and its subset error falls", probe[-1][1] < 0.7 * probe[0][1],
          f"{probe[0][1]:.1f} → {probe[-1][1]:.1f} mm")
    probe = ae_probe.main(["--data", shards, "--val-data", shards, "--subset", "8", "--steps", "30",
                           "--warmup", "3", "--batch", "8", "--layers", "1", "--threads", "2", "--pose-only",
                           "--zero-init"])
    # Without the trajectory, the untrained decoder's output (near the windows' mean) is already
    # within the pose's spread of them.
    check("the probe on windows without their trajectory runs, and starts far nearer them",
          len(probe) == 2 and probe[0][2] < 0.3 * first[0][2], f"{probe[0][2]:.1f} against {first[0][2]:.1f} mm")
    probe = ae_probe.main(["--data", shards, "--val-data", shards, "--subset", "8", "--steps", "20",
                           "--warmup", "3", "--batch", "8", "--layers", "0", "--threads", "2", "--pose-first", "10",
                           "--pose-loss"])
    check("the probe's curriculum without transformer layers, on the pose loss, runs", [r[0] for r in probe] == [0, 20],
          str(probe))
    probe = ae_probe.main(["--data", shards, "--val-data", shards, "--subset", "8", "--steps", "30",
                           "--warmup", "3", "--batch", "8", "--layers", "1", "--threads", "2",
                           "--split-trajectory", "32", "--lr", "1e-2"])
    check("the two-path probe (--split-trajectory) runs and its subset error falls", probe[-1][1] < 0.7 * probe[0][1],
          f"{probe[0][1]:.1f} → {probe[-1][1]:.1f} mm")
    moved = ae_probe.without_trajectory(torch.zeros(3, 48 * 66), torch.tensor([1.0, 2.0, 0.0]), seed=4)
    moved = moved.reshape(3, 48, 22, 3)
    check("--offset moves every joint of a window by one horizontal offset",
          (moved - moved[:, :1, :1]).abs().max() == 0 and moved[..., 2].abs().max() == 0
          and moved[:, 0, 0, :2].abs().min() > 0, str(moved[:, 0, 0]))
    pose = ae_probe.without_trajectory(torch.arange(2 * 48 * 66, dtype=torch.float32).reshape(2, 48 * 66))
    pose = pose.reshape(2, 48, 22, 3)
    check("without_trajectory puts every frame's pelvis at x = y = 0 and keeps its height and the pose",
          pose[:, :, 0, :2].abs().max() == 0 and pose[0, 5, 0, 2] == 5 * 66 + 2
          and pose[1, 7, 4, 1] == (48 + 7) * 66 + 13 - ((48 + 7) * 66 + 1), str(pose[1, 7, 4]))
    run = os.path.join(out, "run")
    common = ["--data", shards, "--run-dir", run, "--preset", "tiny", "--batch", "16", "--log-every", "5",
              "--threads", "2", "--lr", "2e-3", "--warmup", "5", "--mean-pose", split_path]
    train.main(["--stage", "ae", "--steps", "40"] + common)
    ae = losses(run, "ae")
    check("autoencoder loss falls", ae[-1] < 0.5 * ae[0], f"{ae[0]:.4f} → {ae[-1]:.4f}")
    train.main(["--stage", "ae", "--steps", "50"] + common)
    ck = torch.load(os.path.join(run, "ae.pt"), weights_only=True)
    check("a restart resumes from the checkpoint", ck["step"] == 50, f"step {ck['step']}")
    engine_file = os.path.join(out, "tiny.safetensors")
    train.main(["--stage", "diffusion", "--steps", "40", "--train-decoder", "--export", engine_file] + common)
    df = losses(run, "diffusion")
    check("diffusion loss falls", df[-1] < 0.8 * df[0], f"{df[0]:.4f} → {df[-1]:.4f}")

    # The exported (folded) network equals the training-time one with its normalisation.
    ck = torch.load(os.path.join(run, "diffusion.pt"), weights_only=True)
    cfg, norm = ck["config"], ck["norm"]
    raw = HumanFlow(cfg)
    raw.load_state_dict(ck["model"])
    folded = HumanFlow(cfg)
    folded.load_state_dict(torch.load(os.path.join(run, "model.pt"), weights_only=True)["state_dict"])
    raw.eval(), folded.eval()
    batch = train.load_shards(shards)
    x = batch["target"][:4].reshape(4, 48, 66)
    obs = batch["observation"][:4]

    def fold_error(norm, folded):
        """Largest difference between the trainer's network with `norm` and the folded one, on
        D(E(x)) in metres and on E_B(obs); and the trainer's D(E(x))."""
        with torch.no_grad():
            a = train.denormalise(raw.decoder(raw.encoder(train.normalise(x, norm))), norm)
            b = folded.decoder(folded.encoder(x))
            za = raw.noisy_encoder(torch.cat([train.normalise(obs[..., :66], norm), obs[..., 66:]], -1))
            zb = folded.noisy_encoder(obs)
        return max((a - b).abs().max().item(), (za - zb).abs().max().item()), a

    err, _ = fold_error(norm, folded)
    check("exported weights equal the trained network", err < 1e-4, f"max abs difference {err:.2e}")

    # The pelvis-relative normalisation (ae_probe.py --relative) folds exactly too, and unfolds back.
    rel = train.norm_stats(batch, relative=True)
    check("the relative normalisation is not the per-axis one",
          (rel["out_std"] - norm["out_std"]).abs().max().item() > 1e-3)
    folded_rel = HumanFlow(cfg)
    folded_rel.load_state_dict(train.folded_state(raw, rel))
    folded_rel.eval()
    err, a = fold_error(rel, folded_rel)
    check("relative normalisation folds exactly", err < 1e-4, f"max abs difference {err:.2e}")
    # Unfolded back (as --resume-from-export does), the trainer's network computes the same
    # (compared by what it computes: the folded f32 bias sums metres-sized terms).
    unfolded = HumanFlow(cfg)
    unfolded.load_state_dict(train.unfolded_state(train.folded_state(raw, rel), rel))
    unfolded.eval()
    with torch.no_grad():
        c = train.denormalise(unfolded.decoder(unfolded.encoder(train.normalise(x, rel))), rel)
    d = (a - c).abs().max().item()
    check("relative normalisation unfolds back", d < 1e-4, f"max abs difference {d:.2e} m")

    # A new machine goes on from the committed engine file alone.
    run2 = os.path.join(out, "run2")
    os.makedirs(run2)
    json.dump(cfg, open(os.path.join(run2, "config.json"), "w"))
    common2 = [x if x != run else run2 for x in common]
    train.main(["--stage", "diffusion", "--steps", "45", "--train-decoder", "--resume-from-export", engine_file] + common2)
    ck2 = torch.load(os.path.join(run2, "diffusion.pt"), weights_only=True)
    check("a run seeded from the export goes on at its step", ck2["step"] == 45, f"step {ck2['step']}")
    seeded = HumanFlow(cfg)
    seeded.load_state_dict(torch.load(os.path.join(run2, "ae.pt"), weights_only=True)["model"])
    d = max((seeded.state_dict()[k] - v).abs().max().item() for k, v in ck["model"].items()
            if k.startswith(("encoder.", "noisy_encoder.", "decoder.", "scene_encoder.", "denoiser.")))
    check("the seeded weights are the trained ones (folding undone)", d < 1e-5, f"max abs difference {d:.2e}")

    # A fine-tune seeded from the export with E_B and E_S frozen exports them bit for bit as the
    # file had them (not folded again from the unfolded copy), so a policy's latents stay.
    run4 = os.path.join(out, "run4")
    os.makedirs(run4)
    json.dump(cfg, open(os.path.join(run4, "config.json"), "w"))
    tuned = os.path.join(out, "tiny-frozen.safetensors")
    # Seeded from an f16 copy (as the shipped default is stored): there the round trip through
    # the unfolded f32 weights does not give the file's values back.
    from safetensors import safe_open
    from safetensors.torch import save_file
    import export as exporter
    seed16 = os.path.join(out, "tiny-f16.safetensors")
    f32 = exporter.keep_f32(cfg)
    with safe_open(engine_file, "pt") as f:
        save_file({k: f.get_tensor(k) if k in f32 else f.get_tensor(k).half()
                   for k in f.keys()}, seed16, metadata=f.metadata())
    common4 = [x if x != run else run4 for x in common]
    train.main(["--stage", "diffusion", "--steps", "45", "--train-decoder", "--resume-from-export", seed16,
                "--freeze", "noisy_encoder,scene_encoder", "--export", tuned] + common4)
    with safe_open(seed16, "pt") as f0, safe_open(tuned, "pt") as f1:
        held = [k for k in f0.keys() if k.startswith(("noisy_encoder.", "scene_encoder.")) or k == "mean_pose"]
        same = [k for k in held if torch.equal(f0.get_tensor(k).float(), f1.get_tensor(k))]
        moved = [k for k in f0.keys() if k.startswith("denoiser.")
                 and not torch.equal(f0.get_tensor(k).float(), f1.get_tensor(k))]
    check("a frozen fine-tune exports E_B, E_S and the mean pose bit for bit as its seed file",
          held and len(same) == len(held) and moved, f"{len(same)} of {len(held)} held tensors equal, "
          f"{len(moved)} denoiser tensors trained")

    # Re-fitting the diffusion stage onto another autoencoder starts from the given run's E_B,
    # E_S and denoiser (here the same autoencoder, one step at a negligible learning rate).
    run3 = os.path.join(out, "run3")
    os.makedirs(run3)
    json.dump(cfg, open(os.path.join(run3, "config.json"), "w"))
    shutil.copy(os.path.join(run, "ae.pt"), os.path.join(run3, "ae.pt"))
    common3 = [x if x != run else run3 for x in common]
    common3[common3.index("--lr") + 1] = "1e-12"
    train.main(["--stage", "diffusion", "--steps", "1",
                "--init-diffusion-from", os.path.join(run, "diffusion.pt")] + common3)
    ck3 = torch.load(os.path.join(run3, "diffusion.pt"), weights_only=True)
    d3 = max((ck3["model"][k] - v).abs().max().item() for k, v in ck["model"].items()
             if k.startswith(("noisy_encoder.", "scene_encoder.", "denoiser.")))
    check("--init-diffusion-from starts from the given run's diffusion stage", d3 < 1e-6, f"max abs difference {d3:.2e}")

    _, stderr = export_and_verify(binary, run, engine_file, os.path.join(out, "tiny"), "motion model")
    check("the export carries a training record", "no training record" not in stderr, stderr.strip()[:200])
    torchrun_part(binary, shards, out, split_path)
    path_part(binary, shards, out, split_path)
    tokens_part(binary, shards, out, split_path)
    policy_part(binary, data, out, engine_file, split_path)
    print(f"{train_checks.passed} passed, {train_checks.failed} failed")
    return 1 if train_checks.failed else 0


if __name__ == "__main__":
    sys.exit(main())
