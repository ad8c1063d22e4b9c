//! Nearest-neighbour upsampling over time (`shaders/upsample.wgsl`).

use super::{expect_distinct, expect_numel, grid_1d, groups_of_64};
use crate::error::{Error, Result};
use crate::gpu::{Binding, Gpu, PipelineKey, Program, Tensor};

/// Record `y[b, l, c] = x[b, l / factor, c]`: `[batch, length, channels]` → `[batch, length·factor, channels]`.
#[allow(clippy::too_many_arguments)]
pub fn record(
    gpu: &Gpu,
    program: &mut Program,
    label: &str,
    x: &Tensor,
    y: &Tensor,
    batch: usize,
    length: usize,
    channels: usize,
    factor: usize,
) -> Result<()> {
    if factor == 0 {
        return Err(Error::shape(label, "upsampling factor must be ≥ 1"));
    }
    expect_numel(label, "input", x, batch * length * channels)?;
    expect_numel(label, "output", y, batch * length * factor * channels)?;
    expect_distinct(label, y, &[x])?;
    let key = PipelineKey::new("upsample", "main")
        .with("B", batch as u32)
        .with("L", length as u32)
        .with("C", channels as u32)
        .with("FACTOR", factor as u32);
    program.dispatch(
        gpu,
        label,
        key,
        &[Binding::Tensor(x), Binding::Tensor(y)],
        grid_1d(groups_of_64(batch * length * factor * channels)),
    )
}
