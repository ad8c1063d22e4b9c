//! Roofline probes (`shaders/probe.wgsl`): a pure-FMA kernel and a vec4 copy, so benchmarks can
//! state each kernel as a fraction of what the adapter does at best.

use super::grid_1d;
use crate::error::{Error, Result};
use crate::gpu::{Binding, Gpu, PipelineKey, Program, Tensor};

/// Record the FMA probe over `invocations` (a multiple of 64) with `iterations` rounds of
/// `chains` (1..=8) independent vec4 FMAs; `sink` must hold a multiple of 4 values. Returns the
/// flops it performs.
pub fn record_fma(
    gpu: &Gpu,
    program: &mut Program,
    sink: &Tensor,
    invocations: usize,
    iterations: u32,
    chains: u32,
) -> Result<f64> {
    if !(1..=8).contains(&chains) {
        return Err(Error::shape(
            "fma_probe",
            format!("chains must be 1..=8, got {chains}"),
        ));
    }
    if !sink.numel().is_multiple_of(4) || sink.numel() == 0 {
        return Err(Error::shape(
            "fma_probe",
            "sink must hold a non-zero multiple of 4 values",
        ));
    }
    let key = PipelineKey::new("probe", "fma_probe")
        .with("ITER", iterations)
        .with("N4", (sink.numel() / 4) as u32)
        .with("CHAINS", chains);
    program.dispatch(
        gpu,
        "fma_probe",
        key,
        &[Binding::Unused, Binding::Tensor(sink)],
        grid_1d(invocations.div_ceil(64) as u32),
    )?;
    Ok(invocations as f64 * iterations as f64 * chains as f64 * 4.0 * 2.0)
}

/// Record a copy of `x` into `y` (same size, a multiple of 4 values). Returns bytes moved.
pub fn record_copy(gpu: &Gpu, program: &mut Program, x: &Tensor, y: &Tensor) -> Result<f64> {
    if x.numel() != y.numel() || !x.numel().is_multiple_of(4) {
        return Err(Error::shape(
            "copy",
            "x and y must hold the same multiple of 4 values",
        ));
    }
    let n4 = x.numel() / 4;
    let key = PipelineKey::new("probe", "copy").with("N4", n4 as u32);
    program.dispatch(
        gpu,
        "copy",
        key,
        &[Binding::Tensor(x), Binding::Tensor(y)],
        grid_1d(n4.div_ceil(64) as u32),
    )?;
    Ok(2.0 * x.bytes() as f64)
}
