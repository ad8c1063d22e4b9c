//! One launcher per kernel family in `shaders/`. Each checks the shapes of what it is given,
//! specialises its pipeline with `override` constants, and records dispatches into a
//! [`Program`](crate::gpu::Program). Layouts are row-major and channels-last throughout.

pub mod attention;
pub mod conv1d;
pub mod conv3d;
pub mod elementwise;
pub mod embedding;
pub mod film;
pub mod layer_norm;
pub mod linear;
pub mod pool;
pub mod probe;
pub mod random;
pub mod sampler;
pub mod upsample;

use crate::error::{Error, Result};
use crate::gpu::Tensor;

/// Activation fused into linear and convolution kernels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    /// Identity.
    None,
    /// max(x, 0).
    Relu,
    /// PyTorch's exact GELU, x·Φ(x), with erf approximated to ~1.5e-7.
    Gelu,
    /// GELU's tanh approximation (PyTorch `approximate="tanh"`).
    GeluTanh,
    /// x·σ(x).
    Silu,
}

impl Activation {
    pub(crate) fn code(self) -> u32 {
        match self {
            Activation::None => 0,
            Activation::Relu => 1,
            Activation::Gelu => 2,
            Activation::GeluTanh => 3,
            Activation::Silu => 4,
        }
    }
}

/// A FiLM fused into a kernel's epilogue: y ← y · (1 + γ) + β with `gamma_beta`
/// `[1 or samples, 2·width]` = `[γ | β]`, one row per sample of `rows_per_sample` rows (or one
/// row for all), as `film::record` computes it.
#[derive(Clone, Copy)]
pub struct Film<'a> {
    /// `[γ | β]` rows.
    pub gamma_beta: &'a Tensor,
    /// Rows of the output per sample (the tokens).
    pub rows_per_sample: usize,
}

impl Film<'_> {
    /// Check against an output of `rows` × `width`; returns the rows of γβ (1 or samples).
    pub(crate) fn check(&self, op: &str, rows: usize, width: usize) -> Result<usize> {
        let t = self.rows_per_sample;
        if t == 0 || !rows.is_multiple_of(t) {
            return Err(Error::shape(
                op,
                format!("FiLM over {rows} rows with {t} rows per sample"),
            ));
        }
        let gb_rows = self.gamma_beta.numel() / (2 * width).max(1);
        if (gb_rows != 1 && gb_rows != rows / t) || gb_rows * 2 * width != self.gamma_beta.numel() {
            return Err(Error::shape(
                op,
                format!(
                    "FiLM γβ {} has {} values: must be [1 or {}, {}]",
                    self.gamma_beta.name(),
                    self.gamma_beta.numel(),
                    rows / t,
                    2 * width
                ),
            ));
        }
        Ok(gb_rows)
    }
}

/// A grid of `groups` workgroups spread over x and y so no dimension exceeds 65 535; shaders
/// flatten it back as `gid.x + gid.y · num_workgroups.x · 64`.
pub(crate) fn grid_1d(groups: u32) -> [u32; 3] {
    let x = groups.clamp(1, 65_535);
    [x, groups.div_ceil(x), 1]
}

/// Workgroups of 64 that cover `n` invocations.
pub(crate) fn groups_of_64(n: usize) -> u32 {
    n.div_ceil(64) as u32
}

/// Check that `t` holds `n` values, whatever its shape.
pub(crate) fn expect_numel(op: &str, role: &str, t: &Tensor, n: usize) -> Result<()> {
    if t.numel() != n {
        return Err(Error::shape(
            op,
            format!(
                "{role} ({}) must hold {n} values, got shape {:?} ({} values)",
                t.name(),
                t.shape(),
                t.numel()
            ),
        ));
    }
    Ok(())
}

/// Outputs must not alias inputs (a storage buffer cannot be read-only and read-write in one
/// dispatch).
pub(crate) fn expect_distinct(op: &str, out: &Tensor, inputs: &[&Tensor]) -> Result<()> {
    for t in inputs {
        if t.same_storage(out) {
            return Err(Error::shape(
                op,
                format!(
                    "output {} shares its buffer with input {}; use a separate output",
                    out.name(),
                    t.name()
                ),
            ));
        }
    }
    Ok(())
}

/// Repack a PyTorch weight `[N, K·taps]` (output channel major) into vec4 columns:
/// `out[(r · N4 + j) · 4 + c] = w[(4j + c) · R + r]` for r < R = K·taps, zero past N.
pub(crate) fn repack_columns(w: &[f32], n: usize, r: usize) -> Vec<f32> {
    let n4 = n.div_ceil(4);
    let mut out = vec![0.0f32; r * n4 * 4];
    for o in 0..n {
        for i in 0..r {
            out[(i * n4 + o / 4) * 4 + o % 4] = w[o * r + i];
        }
    }
    out
}

/// A bias padded to a multiple of 4 (zeros when there is none).
pub(crate) fn pad_bias(b: Option<&[f32]>, n: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; n.div_ceil(4) * 4];
    if let Some(b) = b {
        out[..n].copy_from_slice(b);
    }
    out
}

/// Check a host weight slice's length.
pub(crate) fn expect_len(op: &str, role: &str, got: usize, shape: &[usize]) -> Result<()> {
    let want: usize = shape.iter().product();
    if got != want {
        return Err(Error::shape(
            op,
            format!("{role} must have shape {shape:?} ({want} values), got {got} values"),
        ));
    }
    Ok(())
}

/// Columns `from..to` of a row-major `[rows, cols]` matrix (a linear layer's input slice, to
/// split a layer over a concatenated input).
pub(crate) fn columns(w: &[f32], rows: usize, cols: usize, from: usize, to: usize) -> Vec<f32> {
    (0..rows)
        .flat_map(|r| w[r * cols + from..r * cols + to].iter().copied())
        .collect()
}
