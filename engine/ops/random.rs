//! Counter-based normal random numbers on the GPU (`shaders/random.wgsl`): Philox4x32-10 and
//! Box–Muller. [`crate::reference::philox4x32_10`] is the same generator on the host.

use super::{expect_numel, grid_1d, groups_of_64};
use crate::error::Result;
use crate::gpu::{Binding, Gpu, PipelineKey, Program, Tensor};

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    stream: u32,
    n: u32,
}

/// A seed in a GPU buffer (two u32), read by [`record_fill_normal`]; rewrite it with
/// [`set_seed`] to draw new noise from an already planned program.
pub fn seed_tensor(gpu: &Gpu, seed: u64) -> Tensor {
    Tensor::from_u32(gpu, "seed", &[2], &[seed as u32, (seed >> 32) as u32]).expect("two values")
}

/// Write a new seed into a [`seed_tensor`].
pub fn set_seed(gpu: &Gpu, seed_tensor: &Tensor, seed: u64) -> Result<()> {
    seed_tensor.write_u32(gpu, &[seed as u32, (seed >> 32) as u32])
}

/// Record a fill of `y` with standard normals from (seed, `stream`): element i is a pure
/// function of (seed, stream, i), so every step of a sampler can use its own stream without any
/// upload.
pub fn record_fill_normal(
    gpu: &Gpu,
    program: &mut Program,
    label: &str,
    y: &Tensor,
    seed: &Tensor,
    stream: u32,
) -> Result<()> {
    let n = y.numel();
    expect_numel(label, "seed", seed, 2)?;
    let params = Params {
        stream,
        n: n as u32,
    };
    program.dispatch(
        gpu,
        label,
        PipelineKey::new("random", "fill_normal"),
        &[
            Binding::Uniform(bytemuck::bytes_of(&params)),
            Binding::Tensor(y),
            Binding::Tensor(seed),
        ],
        grid_1d(groups_of_64(n.div_ceil(4))),
    )
}
