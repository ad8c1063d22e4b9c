"""The losses of the two stages' terms: bone length, velocity, acceleration, foot contact, the
autoencoder's loss, and the diffusion forward process."""

import torch.nn.functional as F

from .stages import FEET, J, PARENTS


def joints(x):
    return x.reshape(x.shape[0], x.shape[1], J, 3)


def bone_loss(pred, gt):
    p, g = joints(pred), joints(gt)
    child = list(range(1, J))
    par = PARENTS[1:]
    lp = (p[:, :, child] - p[:, :, par]).norm(dim=-1)
    lg = (g[:, :, child] - g[:, :, par]).norm(dim=-1)
    return F.mse_loss(lp, lg)


def vel_loss(pred, gt):
    return F.mse_loss(pred[:, 1:] - pred[:, :-1], gt[:, 1:] - gt[:, :-1])


def acc_loss(pred, gt):
    """L2 of the second differences (per frame², in the windows' units)."""
    def a(x):
        return x[:, 2:] - 2 * x[:, 1:-1] + x[:, :-2]
    return F.mse_loss(a(pred), a(gt))


def ae_loss(rec, tgt, lambda_vel=1.0, lambda_bone=0.1, lambda_acc=0.0):
    """The autoencoder stage's loss: position L2 + λ_vel·velocity + λ_bone·bone length
    (+ λ_acc·acceleration, not in the paper; off by default) (a term whose λ is 0 is left out
    of the total). Returns the total and every term as floats."""
    lp, lv, lb = F.mse_loss(rec, tgt), vel_loss(rec, tgt), bone_loss(rec, tgt)
    total = lp
    if lambda_vel:
        total = total + lambda_vel * lv
    if lambda_bone:
        total = total + lambda_bone * lb
    terms = {"loss_pos": lp.item(), "loss_vel": lv.item(), "loss_bone": lb.item()}
    if lambda_acc:
        la = acc_loss(rec, tgt)
        total = total + lambda_acc * la
        terms["loss_acc"] = la.item()
    return total, {"loss": total.item(), **terms}


def foot_loss(pred, gt, fps=10.0, thresh=0.1):
    """Predicted foot velocity where the ground-truth foot is in contact (slower than thresh)."""
    p, g = joints(pred)[:, :, FEET], joints(gt)[:, :, FEET]
    vp = (p[:, 1:] - p[:, :-1]) * fps
    vg = ((g[:, 1:] - g[:, :-1]) * fps).norm(dim=-1)
    contact = (vg < thresh).float()[..., None]
    return (vp.pow(2) * contact).mean()


def make_schedule(ab, t, x0, noise):
    a = ab[t].view(-1, 1, 1)
    return a.sqrt() * x0 + (1 - a).sqrt() * noise
