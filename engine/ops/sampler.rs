//! Sampler updates (`shaders/sampler.wgsl`): the DDPM posterior step, the DDPM start, and the
//! flow-matching Euler step. Coefficients are fixed when the step is recorded.

use super::{expect_distinct, expect_numel, grid_1d, groups_of_64};
use crate::error::Result;
use crate::gpu::{Binding, Gpu, PipelineKey, Program, Tensor};

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Coefficients {
    c_x0: f32,
    c_xt: f32,
    sigma: f32,
    n: u32,
}

/// The DDPM coefficients of one step from t to s (SPEC §3): mean = c_x0·x̂0 + c_xt·x_t, and the
/// standard deviation σ of the added noise (0 when t = 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DdpmStep {
    /// Coefficient of x̂0: √ᾱ_s·β/(1−ᾱ_t).
    pub c_x0: f32,
    /// Coefficient of x_t: √α·(1−ᾱ_s)/(1−ᾱ_t).
    pub c_xt: f32,
    /// √((1−ᾱ_s)/(1−ᾱ_t)·β), or 0 when no noise is added.
    pub sigma: f32,
}

impl DdpmStep {
    /// Coefficients from ᾱ_t and ᾱ_s (ᾱ_{−1} = 1), computed in f64.
    pub fn new(alpha_bar_t: f64, alpha_bar_s: f64, add_noise: bool) -> Self {
        let alpha = alpha_bar_t / alpha_bar_s;
        let beta = 1.0 - alpha;
        let c_x0 = alpha_bar_s.sqrt() * beta / (1.0 - alpha_bar_t);
        let c_xt = alpha.sqrt() * (1.0 - alpha_bar_s) / (1.0 - alpha_bar_t);
        let var = (1.0 - alpha_bar_s) / (1.0 - alpha_bar_t) * beta;
        DdpmStep {
            c_x0: c_x0 as f32,
            c_xt: c_xt as f32,
            sigma: if add_noise {
                var.max(0.0).sqrt() as f32
            } else {
                0.0
            },
        }
    }
}

/// Record `out = c_x0·x0 + c_xt·xt + σ·eps`.
#[allow(clippy::too_many_arguments)]
pub fn record_ddpm_posterior(
    gpu: &Gpu,
    program: &mut Program,
    label: &str,
    step: DdpmStep,
    x0: &Tensor,
    xt: &Tensor,
    eps: &Tensor,
    out: &Tensor,
) -> Result<()> {
    let n = out.numel();
    for (role, t) in [("x0", x0), ("xt", xt), ("eps", eps)] {
        expect_numel(label, role, t, n)?;
    }
    expect_distinct(label, out, &[x0, xt, eps])?;
    let k = Coefficients {
        c_x0: step.c_x0,
        c_xt: step.c_xt,
        sigma: step.sigma,
        n: n as u32,
    };
    program.dispatch(
        gpu,
        label,
        PipelineKey::new("sampler", "ddpm_posterior"),
        &[
            Binding::Uniform(bytemuck::bytes_of(&k)),
            Binding::Tensor(x0),
            Binding::Tensor(xt),
            Binding::Tensor(eps),
            Binding::Tensor(out),
        ],
        grid_1d(groups_of_64(n)),
    )
}

/// Record the start of sampling, `out = √ᾱ·z + √(1−ᾱ)·eps`.
pub fn record_ddpm_start(
    gpu: &Gpu,
    program: &mut Program,
    label: &str,
    alpha_bar: f64,
    z: &Tensor,
    eps: &Tensor,
    out: &Tensor,
) -> Result<()> {
    let n = out.numel();
    expect_numel(label, "z", z, n)?;
    expect_numel(label, "eps", eps, n)?;
    expect_distinct(label, out, &[z, eps])?;
    let k = Coefficients {
        c_x0: alpha_bar.sqrt() as f32,
        c_xt: 0.0,
        sigma: (1.0 - alpha_bar).max(0.0).sqrt() as f32,
        n: n as u32,
    };
    program.dispatch(
        gpu,
        label,
        PipelineKey::new("sampler", "ddpm_start"),
        &[
            Binding::Uniform(bytemuck::bytes_of(&k)),
            Binding::Tensor(z),
            Binding::Unused,
            Binding::Tensor(eps),
            Binding::Tensor(out),
        ],
        grid_1d(groups_of_64(n)),
    )
}

/// Record the Euler step `out = y + dt·v`.
pub fn record_euler_step(
    gpu: &Gpu,
    program: &mut Program,
    label: &str,
    dt: f32,
    v: &Tensor,
    y: &Tensor,
    out: &Tensor,
) -> Result<()> {
    let n = out.numel();
    expect_numel(label, "v", v, n)?;
    expect_numel(label, "y", y, n)?;
    expect_distinct(label, out, &[v, y])?;
    let k = Coefficients {
        c_x0: dt,
        c_xt: 1.0,
        sigma: 0.0,
        n: n as u32,
    };
    program.dispatch(
        gpu,
        label,
        PipelineKey::new("sampler", "euler_step"),
        &[
            Binding::Uniform(bytemuck::bytes_of(&k)),
            Binding::Tensor(v),
            Binding::Tensor(y),
            Binding::Unused,
            Binding::Tensor(out),
        ],
        grid_1d(groups_of_64(n)),
    )
}
