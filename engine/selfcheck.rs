//! A quick kernel self-check on the current adapter: a few kernels on fresh random data against
//! the f64 references. `humanflow info --self-check` runs it.

use crate::error::Result;
use crate::gpu::{Gpu, Program, Tensor};
use crate::ops::{
    attention, conv3d::Conv3d, layer_norm::LayerNorm, linear::Linear, random, Activation,
};
use crate::reference;
use crate::rng::Rng;

/// One line of the self-check.
#[derive(Debug, Clone)]
pub struct CheckResult {
    /// What was checked.
    pub name: String,
    /// Largest scaled error (see [`reference::compare`]).
    pub error: f64,
    /// Tolerance it must stay under.
    pub tolerance: f64,
}

impl CheckResult {
    /// Whether it passed.
    pub fn passed(&self) -> bool {
        self.error <= self.tolerance
    }
}

fn run_one(
    gpu: &Gpu,
    program: &Program,
    out: &Tensor,
    want: &[f64],
    name: &str,
    tolerance: f64,
) -> Result<CheckResult> {
    out.poison(gpu);
    program.run(gpu)?;
    let got = out.read_f32(gpu)?;
    let (_, error, _) = reference::compare(&got, want);
    Ok(CheckResult {
        name: name.into(),
        error,
        tolerance,
    })
}

/// Run the self-check; `seed` picks the data.
pub fn run(gpu: &Gpu, seed: u64) -> Result<Vec<CheckResult>> {
    let mut rng = Rng::new(seed);
    let mut results = Vec::new();

    let (m, k, n) = (13, 257, 130);
    let x = rng.vec(m * k, -1.0, 1.0);
    let w = rng.vec(n * k, -0.1, 0.1);
    let b = rng.vec(n, -0.1, 0.1);
    let lin = Linear::new(gpu, "linear", &w, Some(&b), k, n, Activation::Gelu)?;
    let xt = Tensor::from_f32(gpu, "x", &[m, k], &x)?;
    let yt = Tensor::zeros(gpu, "y", &[m, n]);
    let mut p = Program::new();
    lin.record(gpu, &mut p, &xt, &yt, m)?;
    let want = reference::linear(&x, &w, Some(&b), m, k, n, Activation::Gelu);
    results.push(run_one(
        gpu,
        &p,
        &yt,
        &want,
        "linear 13×257·257×130 + GELU",
        1e-5,
    )?);

    let d = 250;
    let x = rng.vec(m * d, -2.0, 2.0);
    let r = rng.vec(m * d, -2.0, 2.0);
    let g = rng.vec(d, 0.5, 1.5);
    let be = rng.vec(d, -0.5, 0.5);
    let ln = LayerNorm::new(gpu, "layer_norm", &g, &be, d, 1e-5)?;
    let xt = Tensor::from_f32(gpu, "x", &[m, d], &x)?;
    let rt = Tensor::from_f32(gpu, "r", &[m, d], &r)?;
    let yt = Tensor::zeros(gpu, "y", &[m, d]);
    let mut p = Program::new();
    ln.record(gpu, &mut p, &xt, Some(&rt), &yt, m)?;
    let want = reference::layer_norm(&x, Some(&r), &g, &be, m, d, 1e-5);
    results.push(run_one(
        gpu,
        &p,
        &yt,
        &want,
        "add + layer norm 13×250",
        1e-5,
    )?);

    let (bt, t, h, dh) = (3, 13, 8, 32);
    let qkv = rng.vec(bt * t * 3 * h * dh, -1.0, 1.0);
    let qt = Tensor::from_f32(gpu, "qkv", &[bt * t, 3 * h * dh], &qkv)?;
    let ot = Tensor::zeros(gpu, "o", &[bt * t, h * dh]);
    let mut p = Program::new();
    attention::record(gpu, &mut p, "attention", &qt, &ot, bt, t, h, dh)?;
    let want = reference::attention(&qkv, bt, t, h, dh);
    results.push(run_one(
        gpu,
        &p,
        &ot,
        &want,
        "attention 3×8 heads×13×32",
        1e-5,
    )?);

    let grid = [9, 7, 5];
    let (ci, co) = (3, 10);
    let vox = grid.iter().product::<usize>();
    let x = rng.vec(2 * vox * ci, -1.0, 1.0);
    let w = rng.vec(co * ci * 27, -0.2, 0.2);
    let b = rng.vec(co, -0.1, 0.1);
    let conv = Conv3d::new(gpu, "conv3d", &w, Some(&b), ci, co, Activation::Relu)?;
    let xt = Tensor::from_f32(gpu, "x", &[2, vox, ci], &x)?;
    let yt = Tensor::zeros(gpu, "y", &[2, vox, co]);
    let mut p = Program::new();
    conv.record(gpu, &mut p, &xt, &yt, 2, grid)?;
    let want = reference::conv3d(&x, &w, Some(&b), 2, grid, ci, co, Activation::Relu);
    results.push(run_one(gpu, &p, &yt, &want, "conv3d 9×7×5, 3→10", 1e-5)?);

    let yt = Tensor::zeros(gpu, "noise", &[1001]);
    let mut p = Program::new();
    let st = random::seed_tensor(gpu, seed);
    random::record_fill_normal(gpu, &mut p, "normal", &yt, &st, 7)?;
    let want = reference::normals(seed, 7, 1001);
    results.push(run_one(gpu, &p, &yt, &want, "philox normals ×1001", 5e-6)?);
    Ok(results)
}
