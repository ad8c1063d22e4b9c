"""The trainer's normalisation of joint features and its folding into the engine's weights, and
the encoders and decoder in metres."""

import torch

from .stages import FEATURES, J


def relative_matrix(sign=-1.0):
    """The FEATURES × FEATURES matrix that maps one frame's joints to the pelvis-relative representation
    (the pelvis; every other joint minus the pelvis), or back with `sign` +1."""
    a = torch.eye(FEATURES, dtype=torch.float64)
    for j in range(1, J):
        for c in range(3):
            a[3 * j + c, c] = sign
    return a


def pose_matrix():
    """The FEATURES × FEATURES matrix that takes one frame's joints to the pose without the trajectory:
    every joint's x and y less the pelvis's (the pelvis's own x, y become 0; heights kept)."""
    a = torch.eye(FEATURES, dtype=torch.float64)
    for j in range(J):
        for c in range(2):
            a[3 * j + c, c] -= 1.0
    return a


def path_matrices():
    """(A, B) of the trajectory path: A keeps one frame's pelvis x, y (features 0, 1, the
    others 0); B adds features 0, 1 to every joint's x, y."""
    a = torch.zeros(FEATURES, FEATURES, dtype=torch.float64)
    a[0, 0] = a[1, 1] = 1.0
    b = torch.zeros(FEATURES, FEATURES, dtype=torch.float64)
    for j in range(J):
        for c in range(2):
            b[3 * j + c, c] = 1.0
    return a, b


def _stats(r, per_axis):
    """Input scale (RMS per axis over joints, or per feature) and output mean/std per feature."""
    if per_axis:
        s_in = r.reshape(-1, J, 3).pow(2).mean(dim=0).mean(dim=0).sqrt().repeat(J)
    else:
        s_in = r.pow(2).mean(dim=0).sqrt()
    return s_in.clamp(min=1e-3).float(), r.mean(0).float(), r.std(0).clamp(min=1e-3).float()


def norm_stats(data, relative=False, path=False):
    """The trainer's normalisation of one frame's FEATURES (3 J) joint features ([`normalise`],
    [`denormalise`]). Per axis (the default): E's and E_B's inputs scaled by their RMS per axis
    (about 0, so that zero padding of the first convolution stays exact when folded), D's
    outputs by the mean/std of every feature. `relative`: the same per feature, in the
    pelvis-relative representation ([`relative_matrix`]), so that the pose within the body gets
    its own scale beside the trajectory. `path` (a model with `motion.path`): E, E_B and D in
    the pose without the trajectory ([`pose_matrix`], per axis), and the path modules on the
    pelvis's x, y ([`path_matrices`]; `path_*` entries). All fold exactly into the first and
    last convolutions ([`folded_state`]), so the engine file holds plain modules either way."""
    x = data["target"].reshape(-1, FEATURES).double()
    if path:
        s_in, mean, std = _stats(x @ pose_matrix().T, per_axis=True)
        xy = x[:, :2]
        one, zero = torch.ones(64), torch.zeros(64)
        return {"in_scale": s_in, "out_mean": mean, "out_std": std, "relative": torch.tensor([0.0]),
                "path": torch.tensor([1.0]),
                "path_in_scale": torch.cat([xy.pow(2).mean(0).sqrt().clamp(min=1e-3).float(), one]),
                "path_out_mean": torch.cat([xy.mean(0).float(), zero]),
                "path_out_std": torch.cat([xy.std(0).clamp(min=1e-3).float(), one])}
    if relative:
        s_in, mean, std = _stats(x @ relative_matrix(-1.0).T, per_axis=False)
    else:
        s_in, mean, std = _stats(x, per_axis=True)
    return {"in_scale": s_in, "out_mean": mean, "out_std": std, "relative": torch.tensor([float(relative)])}


def has_path(norm):
    return "path" in norm and float(norm["path"].reshape(-1)[0]) > 0


def norm_matrices(norm):
    """(A, B): the map of one frame's joints into the normalisation's representation and back
    (identities unless `relative`; records written before it had none). With a path, A is
    [`pose_matrix`] and B the identity: D's output is the pose, the path decoder's is added."""
    if has_path(norm):
        return pose_matrix().float(), torch.eye(FEATURES)
    if "relative" in norm and float(norm["relative"].reshape(-1)[0]) > 0:
        return relative_matrix(-1.0).float(), relative_matrix(1.0).float()
    eye = torch.eye(FEATURES)
    return eye, eye


def normalise(x, norm):
    """E's input (or the joint part of E_B's) in the trainer's units: `[..., FEATURES]` → same."""
    a, _ = norm_matrices(norm)
    return (x @ a.to(x).T) / norm["in_scale"].to(x)


def denormalise(y, norm):
    """D's output from the trainer's units to metres: `[..., FEATURES]` → same."""
    _, b = norm_matrices(norm)
    return (y * norm["out_std"].to(y) + norm["out_mean"].to(y)) @ b.to(y).T


def normalise_path(x, norm):
    """The path encoders' input (the joint part): the pelvis's x, y scaled, the rest 0."""
    a, _ = path_matrices()
    return (x @ a.to(x).T) / norm["path_in_scale"].to(x)


def path_xy(y, norm):
    """The path decoder's output in metres: the pelvis's x, y `[..., 2]`."""
    return (y * norm["path_out_std"].to(y) + norm["path_out_mean"].to(y))[..., :2]


def denormalise_path(y, norm):
    """The path decoder's output in metres as it adds to D's: the pelvis's x, y on every joint
    (B of [`path_matrices`]) `[..., FEATURES]`."""
    _, b = path_matrices()
    return (y * norm["path_out_std"].to(y) + norm["path_out_mean"].to(y)) @ b.to(y).T


def with_mask(joints_in, obs):
    return torch.cat([joints_in, obs[..., FEATURES:]], dim=-1)


def encode(model, x, norm):
    """z = E(x) in the trainer's units (the engine's `encode` on the folded weights)."""
    z = model.encoder(normalise(x, norm))
    if has_path(norm):
        z = torch.cat([z, model.path_encoder(normalise_path(x, norm))], dim=-1)
    return z


def encode_noisy(model, obs, norm, enc=None, path_enc=None):
    """z_noisy = E_B(observation) in the trainer's units; `enc`, `path_enc` replace the model's
    (DDP wrappers)."""
    enc = enc or model.noisy_encoder
    z = enc(with_mask(normalise(obs[..., :FEATURES], norm), obs))
    if has_path(norm):
        path_enc = path_enc or model.noisy_path_encoder
        z = torch.cat([z, path_enc(with_mask(normalise_path(obs[..., :FEATURES], norm), obs))], dim=-1)
    return z


def decode(model, z, norm, dec=None, path_dec=None):
    """D(z) in metres `[..., FEATURES]` (the engine's `decode` on the folded weights)."""
    dec = dec or model.decoder
    if not has_path(norm):
        return denormalise(dec(z), norm)
    d = model.decoder.proj.in_channels
    path_dec = path_dec or model.path_decoder
    return denormalise(dec(z[..., :d]), norm) + denormalise_path(path_dec(z[..., d:]), norm)


def folded_state(model, norm):
    """The state dict with the normalisation folded into E's and E_B's first convolution and
    D's last one (and the path modules' with a path): the engine file holds plain modules.
    Exact: every map is linear in the joint channels (no offset on the inputs, so zero padding
    stays zero). Computed in f64."""
    return _fold(model.state_dict(), norm, forward=True)


def unfolded_state(sd, norm):
    """[`folded_state`] undone: the trainer's modules from an engine file's tensors (through
    the maps' pseudo-inverses: the trainer's weights on input features its maps zero, and its
    outputs they drop, come back as 0, which changes nothing the modules compute)."""
    return _fold(sd, norm, forward=False)


def _fold(state, norm, forward):
    sd = {k: v.clone() for k, v in state.items()}
    a, b = (m.double() for m in norm_matrices(norm))
    groups = [(("encoder", "noisy_encoder"), "decoder", a, b,
               *(norm[k].double() for k in ("in_scale", "out_mean", "out_std")))]
    if has_path(norm):
        pa, pb = path_matrices()
        groups.append((("path_encoder", "noisy_path_encoder"), "path_decoder", pa, pb,
                       *(norm[k].double() for k in ("path_in_scale", "path_out_mean", "path_out_std"))))
    for encoders, decoder, a, b, s_in, mean, std in groups:
        a_inv, b_inv = torch.linalg.pinv(a), torch.linalg.pinv(b)
        for part in encoders:
            key = f"{part}.down.0.c1.weight"
            w = sd[key][:, :FEATURES, :].double()
            if forward:
                w = torch.einsum("ock,ci->oik", w / s_in[None, :, None], a)
            else:
                w = torch.einsum("oik,ic->ock", w, a_inv) * s_in[None, :, None]
            sd[key][:, :FEATURES, :] = w.to(sd[key].dtype)
        wk, bk = f"{decoder}.proj.weight", f"{decoder}.proj.bias"
        w, bias = sd[wk].double(), sd[bk].double()
        if forward:
            w, bias = torch.einsum("ic,cdk->idk", b, w * std[:, None, None]), b @ (bias * std + mean)
        else:
            w, bias = torch.einsum("ci,idk->cdk", b_inv, w) / std[:, None, None], (b_inv @ bias - mean) / std
        sd[wk], sd[bk] = w.to(sd[wk].dtype), bias.to(sd[bk].dtype)
    return sd
