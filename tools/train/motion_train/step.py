"""One training step's losses for each stage, and the validation of a run."""

import numpy as np
import torch
import torch.nn.functional as F

from .data import grid_values
from .losses import acc_loss, ae_loss, bone_loss, foot_loss, make_schedule, vel_loss
from .norm import decode, denormalise, encode, encode_noisy, normalise, normalise_path, path_xy, pose_matrix
from .stages import DECODED_SCALE, FEATURES, J


def ae_losses(r, b):
    """The autoencoder stage: L2 + velocity + bone length (+ acceleration) of D(E(x)); with a
    path, the pose and the path on their own losses (their gradients are clipped apart)."""
    a, parts, norm = r.a, r.parts, r.norm
    tgt = b["target"].to(r.dev).reshape(-1, r.window, FEATURES)
    z = parts["encoder"](normalise(tgt, norm))
    if not r.path:
        rec = denormalise(parts["decoder"](z), norm)
        return ae_loss(rec, tgt, a.lambda_vel, a.lambda_bone, a.lambda_acc)
    # The autoencoder loss on the pose without the trajectory; position and velocity L2
    # (+ acceleration) on the pelvis's x, y.
    pose = tgt @ pose_matrix().to(tgt).T
    total, info = ae_loss(denormalise(parts["decoder"](z), norm), pose, a.lambda_vel, a.lambda_bone,
                          a.lambda_acc)
    xy = path_xy(parts["path_decoder"](parts["path_encoder"](normalise_path(tgt, norm))), norm)
    xy_true = tgt.reshape(-1, r.window, J, 3)[:, :, 0, :2]
    lpp, lpv = F.mse_loss(xy, xy_true), vel_loss(xy, xy_true)
    total = total + lpp + a.lambda_vel * lpv
    if a.lambda_acc:
        total = total + a.lambda_acc * acc_loss(xy, xy_true)
    info.update(loss=total.item(), loss_path_pos=lpp.item(), loss_path_vel=lpv.item())
    return total, info


def scene_latents(r, grids, train):
    """z_S of a batch's grids. E_S is most of a step's cost on a CPU: in training, the first
    --scene-batch samples (a random subset) keep their scene, the others are trained as
    scene-unknown (what `track` without --scene gives) through one shared unknown grid."""
    enc = r.parts["scene_encoder"]
    k = min(r.a.scene_batch, len(grids)) if train else len(grids)
    if k == len(grids):
        return enc(grids)
    unknown = torch.full_like(grids[:1], r.cfg["motion"]["scene_encoder"]["values"]["unknown"])
    zs = enc(torch.cat([grids[:k], unknown]))
    return torch.cat([zs[:k], zs[k:].expand(len(grids) - k, -1)])


def diffusion_losses(r, b, train=True):
    """The diffusion stage: the denoiser's x0 against E(clean) in latent L2, z_noisy against
    E(clean), and the decoded motion's position, velocity, foot-contact and bone terms (+
    acceleration), in decimetres."""
    a, parts, norm, model, dev, ab = r.a, r.parts, r.norm, r.model, r.dev, r.ab
    tgt = b["target"].to(dev).reshape(-1, r.window, FEATURES)
    with torch.no_grad():
        model.encoder.eval()
        if r.path:
            model.path_encoder.eval()
        z0 = encode(model, tgt, norm)
    zn = encode_noisy(model, b["observation"].to(dev), norm, parts["noisy_encoder"], parts.get("noisy_path_encoder"))
    zs = scene_latents(r, grid_values(b["grid"].to(dev), r.cfg), train)
    t = torch.randint(0, r.train_steps, (tgt.shape[0],), device=dev)
    eps = torch.randn_like(z0)
    x_t = make_schedule(ab, t, z0, eps)
    diff = r.cfg["motion"]["diffusion"]
    if train and a.start_prob > 0 and diff["start"] == "noisy_latent":
        # The sampler's first step sees √ᾱ_t0·z_noisy + √(1−ᾱ_t0)·ε (SPEC §3), not a noised
        # z0: train that step as it runs.
        t0 = diff["inference_timesteps"][0]
        sel = torch.rand(tgt.shape[0], device=dev) < a.start_prob
        start = ab[t0].sqrt() * zn + (1 - ab[t0]).sqrt() * eps
        x_t = torch.where(sel[:, None, None], start, x_t)
        t = torch.where(sel, torch.full_like(t, t0), t)
    x0 = parts["denoiser"](x_t, zn, t, zs)
    dec = parts.get("decoder", model.decoder)
    path_dec = parts.get("path_decoder", getattr(model, "path_decoder", None))
    if "decoder" not in parts:
        dec.eval()
        if path_dec is not None:
            path_dec.eval()
    rec = decode(model, x0, norm, dec, path_dec)
    ll = F.mse_loss(x0, z0) / r.z_var
    # z_noisy should be an estimate of z0, since the sampler starts from it.
    la = F.mse_loss(zn, z0) / r.z_var
    rec_d, tgt_d = rec * DECODED_SCALE, tgt * DECODED_SCALE
    lp = F.mse_loss(rec_d, tgt_d)
    lv, lf, lb = vel_loss(rec_d, tgt_d), foot_loss(rec_d, tgt_d, thresh=0.1 * DECODED_SCALE), bone_loss(rec_d, tgt_d)
    total = (ll + a.lambda_align * la + a.lambda_pos * lp + a.lambda_vel * lv + a.lambda_foot * lf
             + a.lambda_bone * lb)
    info = {"loss_latent": ll.item(), "loss_align": la.item(), "loss_pos": lp.item(),
            "loss_vel": lv.item(), "loss_foot": lf.item(), "loss_bone": lb.item()}
    if a.lambda_acc:
        lacc = acc_loss(rec_d, tgt_d)
        total = total + a.lambda_acc * lacc
        info["loss_acc"] = lacc.item()
    return total, {"loss": total.item(), **info}


def stage_loss(r, b, train=True):
    """(loss, its terms) of the run's stage on batch `b`."""
    return ae_losses(r, b) if r.a.stage == "ae" else diffusion_losses(r, b, train)


def validate(r):
    """(position loss, and for the diffusion stage the whole sampler's mean joint error in mm)
    on 512 validation samples; None without validation data."""
    if r.val is None:
        return None
    model, dev, norm, cfg = r.model, r.dev, r.norm, r.cfg
    for mod in r.parts.values():
        mod.eval()
    g = torch.Generator().manual_seed(123)
    idx = torch.randperm(len(r.val["target"]), generator=g)[:512]
    out, sampled = [], []
    with torch.no_grad():
        for k in range(0, len(idx), 128):
            b = {key: v[idx[k:k + 128]] for key, v in r.val.items()}
            out.append(stage_loss(r, b, False)[1]["loss_pos"])
            if r.a.stage == "diffusion":
                # The whole sampler, as the engine runs it.
                from humanflow_ref import sample_latent
                zn = encode_noisy(model, b["observation"].to(dev), norm)
                zs = model.scene_encoder(grid_values(b["grid"].to(dev), cfg))
                steps = len(cfg["motion"]["diffusion"]["inference_timesteps"])
                noise = torch.randn((steps + 1,) + tuple(zn.shape), generator=g).to(dev)
                rec = decode(model, sample_latent(model, zn, zs, noise), norm)
                tgt = b["target"].to(dev).reshape(rec.shape)
                err = (rec - tgt).reshape(-1, r.window, J, 3).norm(dim=-1).mean()
                sampled.append(1000 * err.item())
    for mod in r.parts.values():
        mod.train()
    return float(np.mean(out)), (float(np.mean(sampled)) if sampled else None)
