"""A run's start: the processes, the config fixed at the first start, the model with the
stage's modules to train (or to hold frozen), the optimizer, a resumed checkpoint, and the
training material with its normalisation."""

import json
import os
import sys
from types import SimpleNamespace

import torch

from humanflow_ref import HumanFlow
from humanflow_ref.config import with_down_blocks, with_path
from humanflow_ref.model import path_width

from .data import Batches, load_shards
from .engine_files import seed_run_from_export, seed_tensors
from .norm import encode, has_path, norm_stats
from .stages import FEATURES, J, PATH_STAGES, STAGES, presets, stage_modules


def processes(a):
    """torch.distributed under torchrun (one process per GPU, or gloo on CPU): (distributed,
    rank, world); threads, seed and device set."""
    distributed = "WORLD_SIZE" in os.environ and int(os.environ["WORLD_SIZE"]) > 1
    rank = 0
    if distributed:
        torch.distributed.init_process_group("nccl" if a.device.startswith("cuda") else "gloo")
        rank = torch.distributed.get_rank()
        if a.device.startswith("cuda"):
            a.device = f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}"
            torch.cuda.set_device(a.device)
    if a.threads:
        torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed + rank)
    world = torch.distributed.get_world_size() if distributed else 1
    return distributed, rank, world


def write_json(obj, path):
    """`obj` as JSON at `path`, atomically (another rank never reads half a file)."""
    json.dump(obj, open(path + ".tmp", "w"), indent=1)
    os.replace(path + ".tmp", path)


def run_config(a, rank, distributed):
    """The run's config: its config.json, else the preset with the flags' path and down blocks
    (written by rank 0 at the first start; every rank reads it after a barrier, so that none
    reads it while rank 0 writes); a --beta-end change is written into it."""
    cfg_path = os.path.join(a.run, "config.json")
    if not os.path.exists(cfg_path):
        # Every rank builds it (so that a bad flag stops every rank alike), rank 0 writes it.
        cfg = presets()[a.preset]
        cfg.pop("policy", None)
        if a.path:
            cfg = with_path(cfg, a.path)
        if a.down_blocks is not None:
            try:
                cfg = with_down_blocks(cfg, a.down_blocks)
            except ValueError as e:
                raise SystemExit(f"--down-blocks: {e}")
        if rank == 0:
            write_json(cfg, cfg_path)
    if distributed:
        torch.distributed.barrier()
    cfg = json.load(open(cfg_path))
    if a.beta_end is not None and cfg["motion"]["diffusion"]["beta_end"] != a.beta_end:
        # A schedule change is a config change: it goes into config.json, hence into every
        # checkpoint and engine file from now on (the engine runs the file's ᾱ table).
        print(f"diffusion beta_end {cfg['motion']['diffusion']['beta_end']} → {a.beta_end}", flush=True)
        cfg["motion"]["diffusion"]["beta_end"] = a.beta_end
        if rank == 0:
            write_json(cfg, cfg_path)
    if cfg["motion"]["joints"] != J:
        raise SystemExit(f"{cfg_path}: motion.joints {cfg['motion']['joints']}, but the trainer's skeleton "
                         f"(SPEC §1) has {J} joints")
    have = path_width(cfg["motion"])
    if a.path and a.path != have:
        raise SystemExit(f"--path {a.path}: {cfg_path} (fixed at the run's first start) has "
                         + (f"a path of {have} features" if have else "no trajectory path"))
    if a.down_blocks is not None and a.down_blocks != cfg["motion"]["encoder"]["down_blocks"]:
        raise SystemExit(f"--down-blocks {a.down_blocks}: {cfg_path} (fixed at the run's first start) has "
                         f"{cfg['motion']['encoder']['down_blocks']} ({cfg['motion']['latent_tokens']} latent tokens)")
    return cfg, cfg_path


def noisy_encoders_from_clean(model, path):
    """E_B starts as E: the same weights on the joint channels, zero on the mask channels (and
    the noisy path encoder as the path encoder)."""
    for clean, noisy in [("encoder", "noisy_encoder")] + ([("path_encoder", "noisy_path_encoder")] if path else []):
        src, dst = getattr(model, clean).state_dict(), getattr(model, noisy).state_dict()
        for k, v in src.items():
            if dst[k].shape == v.shape:
                dst[k] = v.clone()
            else:
                w = torch.zeros_like(dst[k])
                w[:, :v.shape[1]] = v
                dst[k] = w
        getattr(model, noisy).load_state_dict(dst)


def modules(a, cfg, path):
    """The stage's modules to train, and those it holds frozen (--freeze)."""
    names = stage_modules(a.stage, path)
    if a.stage == "diffusion" and a.train_decoder:
        names += ["decoder"] + (["path_decoder"] if path else [])
    frozen = [n for n in a.freeze.split(",") if n]
    for n in frozen:
        if n not in names:
            raise SystemExit(f"--freeze {n}: not a module the {a.stage} stage trains (it trains {', '.join(names)})")
    return [n for n in names if n not in frozen], frozen


def model_at_start(a, cfg, cfg_path, ckpt_path, path, rank):
    """The model before any checkpoint of this stage is loaded: the mean pose, the run seeded
    from an export, the autoencoder under the diffusion stage, E_B from E, and E_B, E_S and the
    denoiser from another run (--init-diffusion-from)."""
    model = HumanFlow(cfg)
    if a.mean_pose:
        mp = json.load(open(a.mean_pose))["mean_pose"]
        model.mean_pose.copy_(torch.tensor(mp, dtype=torch.float32))
    if a.resume_from_export and not os.path.exists(ckpt_path):
        seed_run_from_export(a.resume_from_export, a.run, cfg)
    if a.stage != "diffusion" or os.path.exists(ckpt_path):
        return model
    ae = os.path.join(a.run, "ae.pt")
    if not os.path.exists(ae):
        raise SystemExit(f"{ae}: train the autoencoder first (--stage ae)")
    model.load_state_dict(torch.load(ae, map_location="cpu", weights_only=True)["model"])
    noisy_encoders_from_clean(model, path)
    if a.init_diffusion_from:
        src = torch.load(a.init_diffusion_from, map_location="cpu", weights_only=True)
        if src.get("config", cfg)["motion"] != cfg["motion"]:
            raise SystemExit(f"{a.init_diffusion_from}: its motion config differs from {cfg_path}")
        sd = src["model"]
        for part in stage_modules("diffusion", path):
            getattr(model, part).load_state_dict(
                {k[len(part) + 1:]: v for k, v in sd.items() if k.startswith(part + ".")})
        if rank == 0:
            print(f"diffusion stage starts from {a.init_diffusion_from} (step {src.get('step')})", flush=True)
    return model


def resume(a, model, opt, ckpt_path, frozen, cfg, rank):
    """The stage's checkpoint, where there is one: the model, the optimizer (unless the frozen
    set changed), the step and the minutes trained."""
    if not os.path.exists(ckpt_path):
        if a.mean_pose is None and a.stage == "ae" and rank == 0:
            print("warning: no --mean-pose; the weights' mean_pose stays zero", file=sys.stderr)
        return 0, 0.0
    ck = torch.load(ckpt_path, map_location="cpu", weights_only=True)
    model.load_state_dict(ck["model"])
    was = [n for n in (ck.get("args") or {}).get("freeze", "").split(",") if n]
    if ck.get("optimizer") is not None and was != frozen:
        # The optimizer's parameter list is another one: its moments do not carry over.
        if rank == 0:
            print(f"note: {ckpt_path} froze [{', '.join(was)}] and this start freezes "
                  f"[{', '.join(frozen)}], so the optimizer starts afresh", flush=True)
    elif ck.get("optimizer") is not None:
        opt.load_state_dict(ck["optimizer"])
    step, elapsed = ck["step"], ck.get("elapsed", 0.0)
    # The schedule is the config's (a checkpoint from before a schedule change holds the old one).
    from humanflow_ref.model import Schedule
    model.schedule.alphas_cumprod.copy_(Schedule(cfg["motion"]["diffusion"]).alphas_cumprod)
    if rank == 0:
        print(f"resumed {ckpt_path} at step {step} ({elapsed / 60:.1f} min trained)", flush=True)
    return step, elapsed


def normalisation(a, model, data, ckpt_path, path, window, dev):
    """The run's normalisation statistics (a checkpoint's, else the training material's), with
    the latent variance the diffusion stage divides its latent terms by."""
    norm = None
    for ck_file in (ckpt_path, os.path.join(a.run, "ae.pt")):
        if os.path.exists(ck_file):
            norm = torch.load(ck_file, map_location="cpu", weights_only=True).get("norm")
            break
    if norm is None:
        norm = norm_stats(data, path=path)
    if has_path(norm) != path:
        raise SystemExit(f"{a.run}: the checkpoint's normalisation and config.json disagree on the trajectory path")
    if a.stage == "diffusion" and "latent_var" not in norm:
        with torch.no_grad():
            model.encoder.eval()
            z = encode(model, data["target"][:512].reshape(-1, window, FEATURES).to(dev), norm)
            norm["latent_var"] = z.var().reshape(1).cpu()
    return norm


def setup(a):
    """Everything a run's loop needs, as one namespace."""
    distributed, rank, world = processes(a)
    dev = torch.device(a.device)
    os.makedirs(a.run, exist_ok=True)
    cfg, cfg_path = run_config(a, rank, distributed)
    window = cfg["motion"]["window"]
    path = path_width(cfg["motion"]) > 0
    ckpt_path = os.path.join(a.run, f"{a.stage}.pt")
    names, frozen = modules(a, cfg, path)
    model = model_at_start(a, cfg, cfg_path, ckpt_path, path, rank)
    params = [p for n in names for p in getattr(model, n).parameters()]
    for p in model.parameters():
        p.requires_grad_(False)
    for p in params:
        p.requires_grad_(True)
    opt = torch.optim.AdamW(params, lr=a.lr, weight_decay=a.weight_decay)
    # Gradients are clipped per group: in the autoencoder stage with a path, the pose's modules
    # and the path's apart, so that neither scales the other's step.
    clip_groups = [params]
    if a.stage == "ae" and path:
        clip_groups = [[p for n in group for p in getattr(model, n).parameters()]
                       for group in (STAGES["ae"], PATH_STAGES["ae"])]
    step, elapsed = resume(a, model, opt, ckpt_path, frozen, cfg, rank)
    model.to(dev)
    # Frozen modules still run in the losses (no dropout or batch statistics, so train mode
    # leaves them as they are).
    parts = {n: getattr(model, n) for n in names + frozen}
    if distributed:
        # Every rank starts from rank 0's weights; gradients are averaged after each backward.
        for p in params:
            torch.distributed.broadcast(p.data, 0)
    data = load_shards(a.data, a.max_shards)
    norm = normalisation(a, model, data, ckpt_path, path, window, dev)
    ramp = a.ramp if a.ramp is not None else a.steps // 2
    r = SimpleNamespace(
        a=a, cfg=cfg, dev=dev, rank=rank, world=world, distributed=distributed, path=path,
        window=window, model=model, parts=parts, params=params, opt=opt, clip_groups=clip_groups,
        frozen=frozen, held=seed_tensors(a.run, frozen), ckpt_path=ckpt_path,
        log_path=os.path.join(a.run, "log.jsonl"), step=step, elapsed=elapsed, norm=norm,
        z_var=norm["latent_var"].to(dev) if "latent_var" in norm else None,
        data=data, val=load_shards(a.val_data, a.max_shards) if a.val_data else None,
        batches=Batches(data, a.batch, ramp, a.strength_floor, a.seed + step, rank),
        ab=model.schedule.alphas_cumprod.to(dev), train_steps=cfg["motion"]["diffusion"]["train_steps"])
    if rank == 0:
        n = sum(p.numel() for p in params)
        print(f"stage {a.stage}: {len(data['target'])} samples, {n / 1e6:.2f} M trainable parameters, "
              f"batch {a.batch}{f' per rank, {world} ranks' if world > 1 else ''}, steps {step}→{a.steps}", flush=True)
    return r
