//! Global average pooling, in two barrier-free stages (`shaders/pool.wgsl`).

use super::{expect_distinct, expect_numel, grid_1d, groups_of_64};
use crate::error::{Error, Result};
use crate::gpu::{Binding, Gpu, PipelineKey, Program, Tensor};

/// Voxels summed by one invocation of the first stage.
pub const CHUNK: usize = 256;

/// Scratch the pooling of `[batch, positions, channels]` needs: `[batch, chunks, channels]`.
pub fn scratch_len(batch: usize, positions: usize, channels: usize) -> usize {
    batch * positions.div_ceil(CHUNK) * channels
}

/// Record `y[b, c] = mean_v x[b, v, c]`; `scratch` holds [`scratch_len`] values.
#[allow(clippy::too_many_arguments)]
pub fn record_global_average(
    gpu: &Gpu,
    program: &mut Program,
    label: &str,
    x: &Tensor,
    scratch: &Tensor,
    y: &Tensor,
    batch: usize,
    positions: usize,
    channels: usize,
) -> Result<()> {
    if positions == 0 {
        return Err(Error::shape(label, "cannot average over zero positions"));
    }
    expect_numel(label, "input", x, batch * positions * channels)?;
    expect_numel(
        label,
        "scratch",
        scratch,
        scratch_len(batch, positions, channels),
    )?;
    expect_numel(label, "output", y, batch * channels)?;
    expect_distinct(label, y, &[x, scratch])?;
    expect_distinct(label, scratch, &[x])?;
    let key = |entry| {
        PipelineKey::new("pool", entry)
            .with("B", batch as u32)
            .with("V", positions as u32)
            .with("C", channels as u32)
            .with("CHUNK", CHUNK as u32)
    };
    program.dispatch(
        gpu,
        format!("{label}.partial"),
        key("partial_sums"),
        &[Binding::Tensor(x), Binding::Tensor(scratch)],
        grid_1d(groups_of_64(scratch_len(batch, positions, channels))),
    )?;
    program.dispatch(
        gpu,
        format!("{label}.finish"),
        key("finish"),
        &[
            Binding::Unused,
            Binding::Unused,
            Binding::Tensor(scratch),
            Binding::Tensor(y),
        ],
        [groups_of_64(batch * channels), 1, 1],
    )
}
