//! FiLM conditioning (`shaders/film.wgsl`).

use super::{expect_distinct, expect_numel, grid_1d, groups_of_64};
use crate::error::Result;
use crate::gpu::{Binding, Gpu, PipelineKey, Program, Tensor};

/// Record `y[b,t,:] = h[b,t,:] ⊙ (1 + γ[b]) + β[b]` where `gamma_beta[b] = [γ | β]`, either
/// `[batch, 2·dim]` or `[1, 2·dim]` (one conditioning for every sample).
#[allow(clippy::too_many_arguments)]
pub fn record(
    gpu: &Gpu,
    program: &mut Program,
    label: &str,
    h: &Tensor,
    gamma_beta: &Tensor,
    y: &Tensor,
    batch: usize,
    seq: usize,
    dim: usize,
) -> Result<()> {
    expect_numel(label, "input", h, batch * seq * dim)?;
    let gb_rows = if gamma_beta.numel() == 2 * dim {
        1
    } else {
        batch
    };
    expect_numel(label, "gamma_beta", gamma_beta, gb_rows * 2 * dim)?;
    expect_numel(label, "output", y, batch * seq * dim)?;
    expect_distinct(label, y, &[h, gamma_beta])?;
    let key = PipelineKey::new("film", "main")
        .with("B", batch as u32)
        .with("T", seq as u32)
        .with("D", dim as u32)
        .with("GB_ROWS", gb_rows as u32);
    program.dispatch(
        gpu,
        label,
        key,
        &[
            Binding::Tensor(h),
            Binding::Tensor(gamma_beta),
            Binding::Tensor(y),
        ],
        grid_1d(groups_of_64(batch * seq * dim)),
    )
}
