//! Counter-based normal random numbers on the GPU (`shaders/random.wgsl`): Philox4x32-10 and
//! Box–Muller. [`crate::reference::philox4x32_10`] is the same generator on the host.

use super::{grid_1d, groups_of_64};
use crate::error::Result;
use crate::gpu::{Binding, Gpu, PipelineKey, Program, Tensor};

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    seed_lo: u32,
    seed_hi: u32,
    stream: u32,
    n: u32,
}

/// Record a fill of `y` with standard normals from (`seed`, `stream`): element i is a pure
/// function of (seed, stream, i), so every step of a sampler can use its own stream without any
/// upload.
pub fn record_fill_normal(
    gpu: &Gpu,
    program: &mut Program,
    label: &str,
    y: &Tensor,
    seed: u64,
    stream: u32,
) -> Result<()> {
    let n = y.numel();
    let params = Params {
        seed_lo: seed as u32,
        seed_hi: (seed >> 32) as u32,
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
        ],
        grid_1d(groups_of_64(n.div_ceil(4))),
    )
}
