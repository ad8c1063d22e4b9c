"""The trainer's command line."""

import argparse

from .stages import STAGES


def parse_args(argv=None, description=None):
    """The flags of `tools/train/train.py`."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--stage", choices=list(STAGES), required=True)
    ap.add_argument("--data", required=True, help="folder of training shards")
    ap.add_argument("--val-data", help="folder of validation shards (loss reported)")
    ap.add_argument("--run-dir", "--run", dest="run", required=True,
                    help="run folder (checkpoints, log, curves); spell it --run-dir under torchrun")
    ap.add_argument("--preset", default="cpu", choices=["cpu", "paper", "tiny"])
    ap.add_argument("--mean-pose", help="split JSON whose mean_pose goes into the weights")
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--lr", type=float, default=5e-4)
    ap.add_argument("--weight-decay", type=float, default=1e-2)
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--ramp", type=int, default=None, help="steps of the strength schedule (default: half of --steps)")
    ap.add_argument("--strength-floor", type=float, default=0.3)
    ap.add_argument("--lambda-vel", type=float, default=1.0)
    ap.add_argument("--lambda-foot", type=float, default=0.1)
    ap.add_argument("--lambda-bone", type=float, default=0.1)
    ap.add_argument("--lambda-acc", type=float, default=0.0,
                    help="weight of an acceleration (second-difference) L2 beside the velocity term, on the "
                         "autoencoder's output and the diffusion stage's decoded motion (not in the paper)")
    ap.add_argument("--path", type=int, default=0, metavar="W",
                    help="a new run's model gets the trajectory path of W latent features (README, Two paths)")
    ap.add_argument("--down-blocks", type=int, default=None, metavar="K",
                    help="a new run's E, E_B and D get K stride-2 / up blocks: 48 / 2^K latent tokens "
                         "(SPEC §2: 2, 12 tokens; README, Latent tokens)")
    ap.add_argument("--lambda-pos", type=float, default=1.0, help="decoded position L2 (diffusion stage)")
    ap.add_argument("--clip", type=float, default=5.0, help="gradient-norm clipping")
    ap.add_argument("--lambda-align", type=float, default=1.0,
                    help="diffusion stage: weight of ‖E_B(observation) − E(clean)‖² / latent variance")
    ap.add_argument("--start-prob", type=float, default=0.3,
                    help="diffusion stage: fraction of samples trained at the sampler's first step from its z_noisy start")
    ap.add_argument("--beta-end", type=float, default=None,
                    help="change the run's linear β schedule end (written into its config)")
    ap.add_argument("--train-decoder", action="store_true",
                    help="diffusion stage: also fine-tune D on the decoded losses (D then decodes what the denoiser gives it)")
    ap.add_argument("--freeze", default="",
                    help="diffusion stage: comma-separated modules of the stage kept as they are (e.g. "
                         "noisy_encoder,noisy_path_encoder,scene_encoder, so that a policy trained on this "
                         "model's z_noisy and z_S still reads the same latents)")
    ap.add_argument("--scene-batch", type=int, default=1 << 30,
                    help="diffusion stage: samples per batch that keep their scene grid (the rest see an unknown grid)")
    ap.add_argument("--resume-from-export",
                    help="engine file written by this trainer (.safetensors[.gz]): start the run from it when the run folder has no checkpoint")
    ap.add_argument("--init-diffusion-from", metavar="CKPT",
                    help="start the diffusion stage's E_B, E_S and denoiser from another run's diffusion.pt "
                         "(e.g. after retraining the autoencoder) instead of E_B = E and fresh E_S, denoiser")
    ap.add_argument("--ckpt-minutes", type=float, default=5.0)
    ap.add_argument("--log-every", type=int, default=25)
    ap.add_argument("--val-every", type=int, default=500)
    ap.add_argument("--max-shards", type=int, default=None)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--export", help="engine file to write from the latest weights (tools/export.py)")
    ap.add_argument("--max-minutes", type=float, default=None, help="stop (with a checkpoint) after this long")
    return ap.parse_args(argv)
