"""The samplers (SPEC §3, §4): DDPM with x0-prediction on a subset of timesteps, and the
policy's Euler flow integration."""

import torch


def ddpm_coefficients(alphas_cumprod, t, s):
    """Step t → s (s = −1 after t = 0, ᾱ_{−1} = 1): (c_x0, c_xt, σ) in float64."""
    ab = alphas_cumprod.to(torch.float64)
    ab_t = ab[t]
    ab_s = ab[s] if s >= 0 else torch.tensor(1.0, dtype=torch.float64)
    alpha = ab_t / ab_s
    beta = 1 - alpha
    c_x0 = ab_s.sqrt() * beta / (1 - ab_t)
    c_xt = alpha.sqrt() * (1 - ab_s) / (1 - ab_t)
    sigma = ((1 - ab_s) / (1 - ab_t) * beta).clamp(min=0).sqrt()
    return float(c_x0), float(c_xt), float(sigma)


@torch.no_grad()
def sample_latent(model, z_noisy, z_scene, noise):
    """Run the whole loop. `noise` [≥ 1 + steps, S, T', d]: row 0 starts the chain, row i + 1 is
    added after step i when that step adds noise. Returns the final x̂0 [S, T', d]."""
    m = model.cfg["motion"]
    diff = m["diffusion"]
    ts = diff["inference_timesteps"]
    ab = model.schedule.alphas_cumprod
    t0 = ts[0]
    if diff["start"] == "noisy_latent":
        x = ab[t0].sqrt() * z_noisy + (1 - ab[t0]).sqrt() * noise[0]
    elif diff["start"] == "pure_noise":
        x = noise[0].clone()
    else:
        raise ValueError(f"unknown start rule {diff['start']!r}")
    x0 = None
    for i, t in enumerate(ts):
        tt = torch.full((x.shape[0],), t, dtype=torch.long)
        x0 = model.denoiser(x, z_noisy, tt, z_scene)
        s = ts[i + 1] if i + 1 < len(ts) else -1
        c_x0, c_xt, sigma = ddpm_coefficients(ab, t, s)
        x = c_x0 * x0 + c_xt * x
        if t > 0:
            x = x + sigma * noise[i + 1]
    return x0


@torch.no_grad()
def policy_act(model, z_noisy, z_scene, goal, velocity, pitch, roll, y0, to_human=None):
    """Euler-integrate dy/dt = v(y, t, o) from t = 0 to 1 in `euler_steps` steps and
    de-normalise: controls [B, horizon, controls]. `to_human` [B, 3] for a policy with
    `human_position`."""
    p = model.cfg["policy"]
    n = p["euler_steps"]
    cond = model.policy.condition(z_noisy, z_scene, goal, velocity, pitch, roll, to_human)
    y = y0
    for k in range(n):
        t = torch.full((y.shape[0],), k / n, dtype=y.dtype)
        y = y + (1.0 / n) * model.policy(cond, y, t)
    y = y * model.policy_norm.y_std + model.policy_norm.y_mean
    return y.reshape(y.shape[0], p["horizon"], p["controls"])
