"""Parts of the tiny training test (tools/train/test_train.py): training under torchrun, the
trajectory path, the 24-token model and the policy."""

import hashlib
import json
import os
import shutil
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

import torch  # noqa: E402

import train  # noqa: E402
from humanflow_ref import HumanFlow  # noqa: E402
from train_checks import check, export_and_verify, losses, refusal  # noqa: E402

def torchrun_part(binary, shards, out, split_path):
    """Data-parallel training for real: both stages under `torchrun --nproc_per_node 2` on the
    CPU (gloo), the losses falling, and the export verifying in the engine."""
    run = os.path.join(out, "run-ddp")
    engine_file = os.path.join(out, "ddp.safetensors")
    common = ["--data", shards, "--run-dir", run, "--preset", "tiny", "--batch", "8", "--log-every", "5",
              "--threads", "1", "--lr", "2e-3", "--warmup", "5", "--mean-pose", split_path]
    torchrun = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
                os.path.join(HERE, "train.py")]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    for stage, extra in (("ae", []), ("diffusion", ["--train-decoder", "--export", engine_file])):
        r = subprocess.run(torchrun + ["--stage", stage, "--steps", "25"] + extra + common,
                           env=env, capture_output=True, text=True, timeout=900)
        text = (r.stdout + r.stderr).strip()
        # A failing rank's own traceback, not only torchrun's summary after it.
        cause = text[text.find("Traceback"):][:2000] if "Traceback" in text else text[-1500:]
        check(f"torchrun: the {stage} stage runs on 2 ranks", r.returncode == 0 and "2 ranks" in r.stdout,
              cause)
        if r.returncode != 0:
            return
        got = losses(run, stage)
        check(f"torchrun: the {stage} loss falls", got[-1] < (0.5 if stage == "ae" else 0.8) * got[0],
              f"{got[0]:.4f} → {got[-1]:.4f}")
    export_and_verify(binary, run, engine_file, os.path.join(out, "ddp"), "torchrun model")


def path_part(binary, shards, out, split_path):
    """The trajectory path (`--path W`): both stages train, the pose's and the path's losses
    fall, the export folds exactly (both normalisations, into both paths' modules) and unfolds
    back, and the engine verifies it."""
    run = os.path.join(out, "run-path")
    engine_file = os.path.join(out, "tiny-path.safetensors")
    common = ["--data", shards, "--run-dir", run, "--preset", "tiny", "--batch", "16", "--log-every", "5",
              "--threads", "2", "--lr", "2e-3", "--warmup", "5", "--mean-pose", split_path]
    # The path's loss (m²) starts near 1: a higher learning rate shows its fall within 60 steps.
    fast = [x if x != "2e-3" else "1e-2" for x in common]
    train.main(["--stage", "ae", "--steps", "60", "--path", "16", "--lambda-acc", "10"] + fast)
    rows = [json.loads(x) for x in open(os.path.join(run, "log.jsonl")) if x.strip()]
    ae = [r for r in rows if r["stage"] == "ae"]
    check("with a path, the pose's and the path's losses both fall",
          ae[-1]["loss_pos"] < 0.7 * ae[0]["loss_pos"] and ae[-1]["loss_path_pos"] < 0.7 * ae[0]["loss_path_pos"],
          f"pose {ae[0]['loss_pos']:.4f} → {ae[-1]['loss_pos']:.4f}, path {ae[0]['loss_path_pos']:.4f} → "
          f"{ae[-1]['loss_path_pos']:.4f}")
    refused = refusal(lambda: train.main(["--stage", "ae", "--steps", "65", "--path", "8"] + common))
    check("a run's path width is fixed at its first start", "--path 8" in refused and "16" in refused,
          refused[:160])
    train.main(["--stage", "diffusion", "--steps", "20", "--train-decoder", "--export", engine_file] + common)
    ck = torch.load(os.path.join(run, "diffusion.pt"), weights_only=True)
    cfg, norm = ck["config"], ck["norm"]
    check("the run's config has the path", cfg["motion"].get("path") == {"latent_dim": 16}
          and cfg["motion"]["latent_dim"] == 80, str(cfg["motion"].get("path")))
    raw = HumanFlow(cfg)
    raw.load_state_dict(ck["model"])
    folded = HumanFlow(cfg)
    folded.load_state_dict(torch.load(os.path.join(run, "model.pt"), weights_only=True)["state_dict"])
    unfolded = HumanFlow(cfg)
    n2 = {k: v for k, v in norm.items() if k != "latent_var"}
    unfolded.load_state_dict(train.unfolded_state(train.folded_state(raw, n2), n2))
    for m in (raw, folded, unfolded):
        m.eval()
    batch = train.load_shards(shards)
    x = batch["target"][:4].reshape(4, 48, 66)
    obs = batch["observation"][:4]
    with torch.no_grad():
        a = train.decode(raw, train.encode(raw, x, norm), norm)
        b = folded.decode(folded.encode(x))
        za, zb = train.encode_noisy(raw, obs, norm), folded.encode_noisy(obs)
        c = train.decode(unfolded, train.encode(unfolded, x, norm), norm)
        zc = train.encode_noisy(unfolded, obs, norm)
    err = max((a - b).abs().max().item(), (za - zb).abs().max().item())
    check("with a path, exported weights equal the trained network", err < 1e-4, f"max abs difference {err:.2e}")
    err = max((a - c).abs().max().item(), (za - zc).abs().max().item())
    check("with a path, the folding unfolds back", err < 1e-4, f"max abs difference {err:.2e}")
    pose = x @ train.pose_matrix().float().T
    check("pose_matrix takes out the pelvis's x, y from every joint and keeps heights",
          pose.reshape(4, 48, 22, 3)[:, :, 0, :2].abs().max() == 0
          and bool(torch.equal(pose[..., 2::3], x[..., 2::3])))
    export_and_verify(binary, run, engine_file, os.path.join(out, "tiny_path"), "path model")
    # --freeze: the diffusion stage goes on with E_B (and its path) and E_S held, so that a
    # policy trained on this model's latents still reads the same ones.
    held = ("noisy_encoder", "noisy_path_encoder", "scene_encoder")
    before = torch.load(os.path.join(run, "diffusion.pt"), weights_only=True)["model"]
    refused = refusal(lambda: train.main(["--stage", "diffusion", "--steps", "30", "--train-decoder",
                                          "--freeze", "encoder"] + common))
    check("--freeze refuses a module the stage does not train", "--freeze encoder" in refused, refused[:160])
    train.main(["--stage", "diffusion", "--steps", "30", "--train-decoder", "--freeze", ",".join(held)] + common)
    after = torch.load(os.path.join(run, "diffusion.pt"), weights_only=True)
    changed = lambda prefix: [k for k in before if k.startswith(prefix + ".")
                              and not torch.equal(before[k], after["model"][k])]
    check("--freeze holds the frozen modules bit for bit and trains the others",
          after["step"] == 30 and all(not changed(m) for m in held)
          and changed("denoiser") and changed("decoder"),
          f"step {after['step']}, changed: " + ", ".join(f"{m} {len(changed(m))}" for m in held + ("denoiser", "decoder")))
    ck_path = os.path.join(run, "diffusion.pt")
    lr_before = torch.load(ck_path, weights_only=True)["optimizer"]["state"]
    check("a frozen run's optimizer holds only the trained modules' moments",
          len(lr_before) == sum(1 for n in ("denoiser", "decoder", "path_decoder")
                                for _ in getattr(HumanFlow(cfg), n).parameters()),
          f"{len(lr_before)} parameter states")


def tokens_part(binary, shards, out, split_path):
    """`--down-blocks 1` (twice the latent tokens, README *Latent tokens*), with a path: both
    stages train on the new token count, the run keeps it, and the engine verifies the export."""
    run = os.path.join(out, "run-tokens")
    engine_file = os.path.join(out, "tiny-tokens.safetensors")
    common = ["--data", shards, "--run-dir", run, "--preset", "tiny", "--batch", "16", "--log-every", "5",
              "--threads", "2", "--lr", "2e-3", "--warmup", "5", "--mean-pose", split_path, "--path", "16"]
    train.main(["--stage", "ae", "--steps", "20", "--down-blocks", "1"] + common)
    cfg = json.load(open(os.path.join(run, "config.json")))
    m = cfg["motion"]
    check("--down-blocks 1 gives E, E_B and D one block each and 24 latent tokens",
          (m["encoder"]["down_blocks"], m["noisy_encoder"]["down_blocks"], m["decoder"]["up_blocks"],
           m["latent_tokens"]) == (1, 1, 1, m["window"] // 2), json.dumps(m["encoder"])[:120])
    refused = refusal(lambda: train.main(["--stage", "ae", "--steps", "25", "--down-blocks", "2"] + common))
    check("a run's down blocks are fixed at its first start", "--down-blocks 2" in refused and "24 latent" in refused,
          refused[:160])
    train.main(["--stage", "diffusion", "--steps", "10", "--train-decoder", "--export", engine_file] + common)
    from safetensors import safe_open
    with safe_open(engine_file, "np") as f:
        exported = json.loads(f.metadata()["config"])["motion"]
    check("the engine file has the run's 24 tokens", (exported["latent_tokens"], exported["decoder"]["up_blocks"])
          == (m["window"] // 2, 1), str(exported["latent_tokens"]))
    export_and_verify(binary, run, engine_file, os.path.join(out, "tiny_tokens"), "24-token model")


def policy_part(binary, data, out, motion_file, split_path):
    """The policy on the tiny motion model: the engine writes expert data, the flow-matching
    trainer's loss falls, a restart resumes, and the export verifies in the engine."""
    import train_policy
    from safetensors import safe_open
    pdata = os.path.join(out, "policy-data")
    subprocess.run([binary, "make-policy-data", "--data", data, "--split", split_path, "--weights", motion_file,
                    "--items", "48", "--states", "4", "--samples", "2", "--chunk", "4", "-o", pdata], check=True)
    shards = [f for f in os.listdir(pdata) if f.endswith(".safetensors")]
    check("make-policy-data wrote shards", len(shards) >= 2, str(shards))
    prun = os.path.join(out, "policy-run")
    pfile = os.path.join(out, "tiny-policy.safetensors")
    common = ["--data", pdata, "--run-dir", prun, "--preset", "tiny", "--batch", "16", "--log-every", "10",
              "--val-every", "40", "--val-windows", "2", "--threads", "2", "--lr", "3e-3", "--warmup", "5"]

    def common_in(run):
        """`common` with another run folder in place of `prun`."""
        return [run if x == prun else x for x in common]

    train_policy.main(["--steps", "200"] + common)
    rows = [json.loads(x) for x in open(os.path.join(prun, "log.jsonl")) if x.strip()]
    fm = [r["loss"] for r in rows]
    # Each row is one batch's loss: the first three against the last three, so one noisy
    # batch at either end does not decide.
    first, last = sum(fm[:3]) / 3, sum(fm[-3:]) / 3
    check("policy flow-matching loss falls", len(fm) >= 6 and last < 0.85 * first,
          f"{first:.4f} → {last:.4f} (means of the first and last three logged batches)")
    check("policy validation is reported", any("val_act_u0" in r for r in rows))
    train_policy.main(["--steps", "210", "--export", pfile] + common)
    ck = torch.load(os.path.join(prun, "policy.pt"), weights_only=False)
    check("a policy restart resumes from the checkpoint", ck["step"] == 210, f"step {ck['step']}")
    export_and_verify(binary, prun, pfile, os.path.join(out, "tiny_policy"), "policy")

    # Items with the person in the way weigh more in the loss (--in-the-way-weight): the
    # definition on hand-made items, the flag's refusal, and a weighted run that trains and
    # records its weight.
    import policy_items
    goal = torch.tensor([[4.0, 0.0, 0.0]] * 4)
    person = torch.tensor([[2.0, 0.5, 0.0], [2.0, 1.5, 0.0], [5.0, 0.0, 0.0], [0.1, 0.0, 0.0]])
    way = policy_items.in_the_way(goal, person).tolist()
    check("in the way: on the path between the ends, not beside it, beyond the goal or at the MAV",
          way == [True, False, False, False], str(way))
    wrun = prun + "-weighted"
    msg = refusal(lambda: train_policy.main(["--steps", "10", "--in-the-way-weight", "0"] + common_in(wrun)))
    check("--in-the-way-weight 0 is refused, naming the flag", "--in-the-way-weight 0" in msg, msg)
    items = policy_items.load_shards([pdata], to_human=True)[0]
    n_way = int(policy_items.in_the_way(items["state"][:, :3], items["to_human"]).sum())
    train_policy.main(["--steps", "20", "--in-the-way-weight", "4"] + common_in(wrun))
    wrows = [json.loads(x) for x in open(os.path.join(wrun, "log.jsonl")) if x.strip()]
    wck = torch.load(os.path.join(wrun, "policy.pt"), weights_only=False)
    check("a run with --in-the-way-weight trains, finite loss, the weight in its checkpoint's args",
          wrows and all(r["loss"] == r["loss"] for r in wrows) and wck["args"]["in_the_way_weight"] == 4.0,
          f"{n_way} items in the way; losses {[round(r['loss'], 3) for r in wrows]}")

    # The export names the motion model its data came from (the manifests' digests), a rerun at
    # the last step writes the export again, and the engine refuses to fly the policy on other
    # motion weights; data of two motion models is refused at training.
    with safe_open(pfile, "np") as g:
        rec = json.loads(g.metadata()["training"])["data"].get("motion_weights") or {}
    with open(motion_file, "rb") as f:
        motion_digest = hashlib.sha256(f.read()).hexdigest()
    check("the policy's record names its motion weights", rec.get("content_sha256") == motion_digest
          and rec.get("sha256") == motion_digest, f"{rec} against {motion_digest}")
    os.remove(pfile)
    train_policy.main(["--steps", "210", "--export", pfile] + common)
    check("a run resumed at its last step exports again", os.path.exists(pfile))
    other = subprocess.run([binary, "fly", "--planner", "policy", "--episodes", "1", "--data", data,
                            "--split", split_path, "--weights", os.path.join(ROOT, "tests/fixtures/small/model.safetensors"),
                            "--policy", pfile, "-o", os.path.join(out, "fly-other")], capture_output=True, text=True)
    check("fly refuses a policy on other motion weights, naming both",
          other.returncode != 0 and "was trained on the latents of the motion weights" in other.stderr
          and motion_digest[:12] in other.stderr, other.stderr[-400:])
    # A motion model with another denoiser but the same E_B, E_S and mean pose gives the policy
    # the same latents: the record's latent-input digest (the manifests', written by the
    # engine) lets fly go on, and says why.
    manifests = [json.load(open(os.path.join(pdata, f))) for f in sorted(os.listdir(pdata))
                 if f.startswith("run-") and f.endswith(".json")]
    latent = rec.get("latent_inputs_sha256") or ""
    check("the policy's record has the manifests' latent-input digest",
          len(latent) == 64 and all(m.get("weights_latent_inputs_sha256") == latent for m in manifests),
          f"{latent!r} against {[m.get('weights_latent_inputs_sha256') for m in manifests]}")
    from safetensors.numpy import save_file
    with safe_open(motion_file, "np") as g:
        tensors, meta = {k: g.get_tensor(k) for k in g.keys()}, g.metadata()
    same_inputs, other_inputs = (os.path.join(out, n) for n in ("motion-same-inputs.safetensors",
                                                                "motion-other-inputs.safetensors"))
    den = next(k for k in sorted(tensors) if k.startswith("denoiser.") and k.endswith("weight"))
    save_file(dict(tensors, **{den: tensors[den] * 1.5}), same_inputs, metadata=meta)
    enc = next(k for k in sorted(tensors) if k.startswith("scene_encoder.") and k.endswith("weight"))
    save_file(dict(tensors, **{enc: tensors[enc] * 1.5}), other_inputs, metadata=meta)
    fly = lambda motion, name: subprocess.run(
        [binary, "fly", "--planner", "policy", "--episodes", "1", "--data", data, "--split", split_path,
         "--weights", motion, "--policy", pfile, "-o", os.path.join(out, name)], capture_output=True, text=True)
    same = fly(same_inputs, "fly-same-inputs")
    check("fly takes a policy on other motion weights with the same latent inputs, and says so",
          same.returncode == 0 and "same latent inputs" in same.stderr, same.stderr[-400:])
    changed = fly(other_inputs, "fly-other-inputs")
    check("fly refuses it where E_S differs", changed.returncode != 0
          and "was trained on the latents of the motion weights" in changed.stderr, changed.stderr[-400:])
    mixed = os.path.join(out, "policy-data-other")
    shutil.copytree(pdata, mixed)
    for f in os.listdir(mixed):
        if f.startswith("run-") and f.endswith(".json"):
            m = json.load(open(os.path.join(mixed, f)))
            m["weights_content_sha256"] = "0" * 64
            m["weights_latent_inputs_sha256"] = "0" * 64
            json.dump(m, open(os.path.join(mixed, f), "w"))
    refused = refusal(lambda: train_policy.main(["--steps", "5", "--data", pdata, mixed,
                                                 "--run-dir", prun + "-mixed", "--preset", "tiny"]))
    check("data of two motion models is refused", "different motion weights" in refused, refused[:160])

    # The past-joints ablation: the shards hold the tokens; they pad to the latent width as the
    # engine pads them, and the tiny model's 64-wide z_S is too narrow for them (refused).
    with safe_open(os.path.join(pdata, shards[0]), "np") as g:
        pj = torch.from_numpy(g.get_tensor("past_joints"))
        zn = g.get_tensor("z_noisy")
    check("the shards hold past_joints tokens", tuple(pj.shape) == (zn.shape[0], zn.shape[1], 88),
          str(tuple(pj.shape)))
    padded = train_policy.pad_past_joints(pj, 128)
    check("past joints pad with zeros to the token width",
          tuple(padded.shape[1:]) == (zn.shape[1], 128) and bool((padded[..., :88] == pj).all())
          and bool((padded[..., 88:] == 0).all()))
    pj_args = common_in(prun + "-pj")
    refused = refusal(lambda: train_policy.main(["--steps", "5", "--past-joints"] + pj_args))
    check("--past-joints refuses a latent width below 88", "fewer than the 88" in refused, refused[:120])

    # The human_position extension: the canonical window's latents and the vector to the human,
    # from the same shards; the engine reproduces it too.
    hrun = os.path.join(out, "policy-run-human")
    hfile = os.path.join(out, "tiny-policy-human.safetensors")
    hcommon = common_in(hrun) + ["--human-position"]
    train_policy.main(["--steps", "40", "--export", hfile] + hcommon)
    hcfg = json.load(open(os.path.join(hrun, "config.json")))
    check("--human-position sets the policy config", hcfg["policy"].get("human_position") is True, str(hcfg["policy"]))
    hgolden, _ = export_and_verify(binary, hrun, hfile, os.path.join(out, "tiny_policy_human"), "human_position policy")
    with safe_open(hgolden, "np") as g:
        check("the golden file holds policy.to_human", "policy.to_human" in g.keys(), str(list(g.keys())))

    # Other layer widths and depths (--hidden, --token-mlp) go into the config, and the engine
    # reads them from it: the export verifies. Malformed widths are refused, naming the flag.
    wrun = os.path.join(out, "policy-run-widths")
    wfile = os.path.join(out, "tiny-policy-widths.safetensors")
    wcommon = common_in(wrun) + ["--hidden", "36,18", "--token-mlp", "10,7,3,4"]
    train_policy.main(["--steps", "20", "--export", wfile] + wcommon)
    wcfg = json.load(open(os.path.join(wrun, "config.json")))["policy"]
    check("--hidden and --token-mlp set the policy config",
          wcfg["hidden"] == [36, 18] and wcfg["token_mlp"] == [10, 7, 3, 4], str(wcfg))
    export_and_verify(binary, wrun, wfile, os.path.join(out, "tiny_policy_widths"), "policy of other widths")
    bad = common_in(prun + "-badwidths")
    refused = refusal(lambda: train_policy.main(["--steps", "5", "--hidden", "36,0"] + bad))
    check("a malformed --hidden is refused, naming the flag", refused.startswith("--hidden '36,0'"), refused[:120])
    refused = refusal(lambda: train_policy.main(["--steps", "5", "--token-mlp", "8,x"] + bad))
    check("a malformed --token-mlp is refused, naming the flag", refused.startswith("--token-mlp '8,x'"), refused[:120])
    check("a refused width makes no run folder", not os.path.exists(prun + "-badwidths"))

