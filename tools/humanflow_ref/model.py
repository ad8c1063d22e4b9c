"""The HumanFlow modules (SPEC §2, §4), written to read like the paper.

Layouts: motion and latents are [batch, time, features]; the scene grid is [batch, 1, X, Y, Z].
Transformer layers are PyTorch's `nn.TransformerEncoderLayer` (batch_first), so the state-dict
names are PyTorch's (SPEC §8).
"""

import torch
from torch import nn
import torch.nn.functional as F

from .config import policy_input_features


def sinusoidal_encoding(length, dim):
    """PE(t, 2i) = sin(t / 10000^(2i/d)), PE(t, 2i+1) = cos(t / 10000^(2i/d)) (SPEC §2)."""
    pos = torch.arange(length, dtype=torch.float64)[:, None]
    pair = torch.arange(dim, dtype=torch.float64)[None, :]
    pair = pair - pair % 2
    angle = pos / torch.pow(10000.0, pair / dim)
    pe = torch.where(torch.arange(dim)[None, :] % 2 == 0, torch.sin(angle), torch.cos(angle))
    return pe.to(torch.float32)


def _activation(name):
    return {"relu": "relu", "gelu": "gelu", "gelu_tanh": lambda x: F.gelu(x, approximate="tanh")}[name]


def transformer(t):
    layer = nn.TransformerEncoderLayer(
        d_model=t["d_model"], nhead=t["heads"], dim_feedforward=t["ff"], dropout=t["dropout"],
        activation=_activation(t["activation"]), layer_norm_eps=t["layer_norm_eps"],
        batch_first=True, norm_first=t["norm_first"])
    return nn.TransformerEncoder(layer, t["layers"], enable_nested_tensor=False)


class ConvBlock(nn.Module):
    """Conv1d(k3) + ReLU, Conv1d(k1) + ReLU; stride 2 when downsampling."""

    def __init__(self, c_in, c_out, stride):
        super().__init__()
        self.c1 = nn.Conv1d(c_in, c_out, 3, stride=stride, padding=1)
        self.c2 = nn.Conv1d(c_out, c_out, 1)

    def forward(self, x):  # [B, C, L]
        return F.relu(self.c2(F.relu(self.c1(x))))


class MotionEncoder(nn.Module):
    """E and E_B: two stride-2 conv blocks (T → T/4 tokens), + PE, a transformer encoder."""

    def __init__(self, cfg_part, latent_dim):
        super().__init__()
        blocks, c = [], cfg_part["in_features"]
        for _ in range(cfg_part["down_blocks"]):
            blocks.append(ConvBlock(c, latent_dim, stride=2))
            c = latent_dim
        self.down = nn.ModuleList(blocks)
        # The trajectory path's encoder has no transformer (config `motion.path`).
        self.tf = transformer(cfg_part["transformer"]) if "transformer" in cfg_part else nn.Identity()

    def forward(self, h):  # [B, T, F_in] → [B, T/4, d]
        x = h.transpose(1, 2)
        for block in self.down:
            x = block(x)
        x = x.transpose(1, 2)
        x = x + sinusoidal_encoding(x.shape[1], x.shape[2]).to(x)
        return self.tf(x)


class UpBlock(nn.Module):
    """Nearest ×2 upsampling, Conv1d(k3, p1) + ReLU, Conv1d(k1) + ReLU."""

    def __init__(self, c):
        super().__init__()
        self.c1 = nn.Conv1d(c, c, 3, padding=1)
        self.c2 = nn.Conv1d(c, c, 1)

    def forward(self, x):  # [B, C, L] → [B, C, 2L]
        x = F.interpolate(x, scale_factor=2, mode="nearest")
        return F.relu(self.c2(F.relu(self.c1(x))))


class MotionDecoder(nn.Module):
    """D: z + PE, a transformer encoder, two up blocks (T/4 → T), Conv1d(k1) to the joints."""

    def __init__(self, cfg_part, latent_dim):
        super().__init__()
        self.tf = transformer(cfg_part["transformer"]) if "transformer" in cfg_part else nn.Identity()
        self.up = nn.ModuleList([UpBlock(latent_dim) for _ in range(cfg_part["up_blocks"])])
        self.proj = nn.Conv1d(latent_dim, cfg_part["out_features"], 1)

    def forward(self, z):  # [B, T', d] → [B, T, F]
        x = z + sinusoidal_encoding(z.shape[1], z.shape[2]).to(z)
        x = self.tf(x).transpose(1, 2)
        for block in self.up:
            x = block(x)
        return self.proj(x).transpose(1, 2)


class SceneEncoder(nn.Module):
    """E_S: three Conv3d(k3, p1) + ReLU, global average pooling, Linear → z_S."""

    def __init__(self, s):
        super().__init__()
        layers, c = [], 1
        for out in s["channels"]:
            layers += [nn.Conv3d(c, out, 3, padding=1), nn.ReLU()]
            c = out
        self.net = nn.Sequential(*layers)
        self.fc = nn.Linear(c, s["out_features"])

    def forward(self, grid):  # [B, 1, X, Y, Z] → [B, d_S]
        return self.fc(self.net(grid).mean(dim=(2, 3, 4)))


class Denoiser(nn.Module):
    """x0-prediction transformer: [x_t ‖ z_noisy] → Linear, + t embedding + PE, layers each
    followed by FiLM from z_S, Linear back to the latent size."""

    def __init__(self, m):
        super().__init__()
        den, d = m["denoiser"], m["latent_dim"]
        t = den["transformer"]
        dm = t["d_model"]
        self.inp = nn.Linear(2 * d, dm)
        self.t_emb = nn.Embedding(m["diffusion"]["train_steps"], den["t_embed_dim"])
        self.t_mlp = nn.Sequential(nn.Linear(den["t_embed_dim"], dm), nn.SiLU(), nn.Linear(dm, dm))
        self.layers = transformer(t).layers
        self.film = nn.ModuleList([nn.Linear(m["scene_encoder"]["out_features"], 2 * dm)
                                   for _ in range(t["layers"])]) if den.get("film", True) else None
        self.out = nn.Linear(dm, d)

    def forward(self, x_t, z_noisy, t, z_scene):  # [B,T',d], [B,T',d], [B], [B,d_S] → [B,T',d]
        h = self.inp(torch.cat([x_t, z_noisy], dim=-1))
        h = h + self.t_mlp(self.t_emb(t))[:, None, :]
        h = h + sinusoidal_encoding(h.shape[1], h.shape[2]).to(h)
        for i, layer in enumerate(self.layers):
            h = layer(h)
            if self.film is not None:
                gamma, beta = self.film[i](z_scene).chunk(2, dim=-1)
                h = h * (1 + gamma[:, None, :]) + beta[:, None, :]
        return self.out(h)


def _mlp(i, dims, final_relu):
    layers = []
    for n, o in enumerate(dims):
        layers.append(nn.Linear(i, o))
        if n < len(dims) - 1 or final_relu:
            layers.append(nn.ReLU())
        i = o
    return nn.Sequential(*layers)


class Policy(nn.Module):
    """Flow-matching MAV policy (SPEC §4): token MLPs on z_noisy (cm) and z_S (cs), then an MLP
    on [cm(z_noisy) flattened, cs(z_S), goal, velocity, pitch, roll, y, t] → velocity of y."""

    def __init__(self, p):
        super().__init__()
        self.cm = _mlp(p["latent_dim"], p["token_mlp"], p["token_mlp_final_relu"])
        self.cs = _mlp(p["latent_dim"], p["token_mlp"], p["token_mlp_final_relu"])
        self.human_position = bool(p.get("human_position", False))
        dims = p["hidden"] + [p["controls"] * p["horizon"]]
        layers, i = [], policy_input_features(p)
        for n, o in enumerate(dims):
            layers.append(nn.Linear(i, o))
            if n < len(dims) - 1:
                layers.append(nn.ReLU())
            i = o
        self.net = nn.Sequential(*layers)

    def condition(self, z_noisy, z_scene, goal, velocity, pitch, roll, to_human=None):
        """The part of the input that is fixed during one act() call; `to_human` [B, 3] (the
        vector from the MAV to the human) exactly when the config has `human_position`."""
        parts = [self.cm(z_noisy).flatten(1), self.cs(z_scene), goal, velocity, pitch[:, None], roll[:, None]]
        if self.human_position != (to_human is not None):
            raise ValueError("to_human is given exactly when the policy config has human_position")
        if to_human is not None:
            parts.append(to_human)
        return torch.cat(parts, dim=-1)

    def forward(self, cond, y, t):  # [B, C], [B, 3T], [B] → [B, 3T]
        return self.net(torch.cat([cond, y, t[:, None]], dim=-1))


class Schedule(nn.Module):
    def __init__(self, diffusion):
        super().__init__()
        n = diffusion["train_steps"]
        betas = torch.linspace(diffusion["beta_start"], diffusion["beta_end"], n, dtype=torch.float64)
        self.register_buffer("alphas_cumprod", torch.cumprod(1.0 - betas, 0).to(torch.float32))


class PolicyNorm(nn.Module):
    def __init__(self, y):
        super().__init__()
        self.register_buffer("y_mean", torch.zeros(y))
        self.register_buffer("y_std", torch.ones(y))


def path_width(m):
    """Width of the trajectory path's latent features (0 without `motion.path`)."""
    return m["path"]["latent_dim"] if m.get("path") else 0


def path_parts(m):
    """The path modules' configs: E's, E_B's and D's convolution blocks, no transformer."""
    return ({"in_features": m["encoder"]["in_features"], "down_blocks": m["encoder"]["down_blocks"]},
            {"in_features": m["noisy_encoder"]["in_features"], "down_blocks": m["noisy_encoder"]["down_blocks"]},
            {"out_features": m["decoder"]["out_features"], "up_blocks": m["decoder"]["up_blocks"]})


class HumanFlow(nn.Module):
    """Everything a checkpoint may hold, with SPEC §8's module names. Parts absent from the
    config (`motion`, `policy`) are absent here too.

    With `motion.path` (this project's decision, see README *Two paths*), the latent is two
    groups of features: the first `latent_dim − path.latent_dim` from E (or E_B, D: the
    transformer stacks), the last `path.latent_dim` from `path_encoder` (or
    `noisy_path_encoder`, `path_decoder`): the same convolution blocks, no transformer, on the
    same input. [`encode`], [`encode_noisy`] concatenate the two; [`decode`] sums D of the
    first group and the path decoder of the second. Without it they are E, E_B and D."""

    def __init__(self, cfg):
        super().__init__()
        self.cfg = cfg
        if "motion" in cfg:
            m = cfg["motion"]
            w = path_width(m)
            d = m["latent_dim"] - w
            self.encoder = MotionEncoder(m["encoder"], d)
            self.noisy_encoder = MotionEncoder(m["noisy_encoder"], d)
            self.decoder = MotionDecoder(m["decoder"], d)
            if w:
                pe, pn, pd = path_parts(m)
                self.path_encoder = MotionEncoder(pe, w)
                self.noisy_path_encoder = MotionEncoder(pn, w)
                self.path_decoder = MotionDecoder(pd, w)
            self.scene_encoder = SceneEncoder(m["scene_encoder"])
            self.denoiser = Denoiser(m)
            self.schedule = Schedule(m["diffusion"])
            self.register_buffer("mean_pose", torch.zeros(m["joints"], 3))
        if "policy" in cfg:
            p = cfg["policy"]
            self.policy = Policy(p)
            self.policy_norm = PolicyNorm(p["controls"] * p["horizon"])

    def has_path(self):
        return hasattr(self, "path_encoder")

    def encode(self, x):
        """z = E(x) (‖ the path encoder's), `[B, T, F]` → `[B, T', latent_dim]`."""
        z = self.encoder(x)
        return torch.cat([z, self.path_encoder(x)], dim=-1) if self.has_path() else z

    def encode_noisy(self, obs):
        """z_noisy = E_B(observation) (‖ the noisy path encoder's)."""
        z = self.noisy_encoder(obs)
        return torch.cat([z, self.noisy_path_encoder(obs)], dim=-1) if self.has_path() else z

    def decode(self, z):
        """D(z) (+ the path decoder's output), `[B, T', latent_dim]` → `[B, T, F]`."""
        if not self.has_path():
            return self.decoder(z)
        d = self.decoder.proj.in_channels
        return self.decoder(z[..., :d]) + self.path_decoder(z[..., d:])


__all__ = ["HumanFlow", "path_width", "path_parts", "MotionEncoder", "MotionDecoder", "SceneEncoder", "Denoiser", "Policy",
           "sinusoidal_encoding"]


def expected_tensors(cfg):
    """name → shape of every tensor a checkpoint of `cfg` holds (SPEC §8), derived from the
    reference modules themselves: their state dict, built on the meta device (nothing is
    allocated). tests/cli/export_tool.rs checks that the engine's own list agrees."""
    with torch.device("meta"):
        model = HumanFlow(cfg)
    return {k: list(v.shape) for k, v in model.state_dict().items()}
