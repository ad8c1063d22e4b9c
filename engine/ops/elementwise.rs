//! Elementwise add, scale and broadcast add (`shaders/elementwise.wgsl`).

use super::{expect_distinct, expect_numel, grid_1d, groups_of_64};
use crate::error::{Error, Result};
use crate::gpu::{Binding, Gpu, PipelineKey, Program, Tensor};

/// Record `y = a + b` (same number of values).
pub fn record_add(
    gpu: &Gpu,
    program: &mut Program,
    label: &str,
    a: &Tensor,
    b: &Tensor,
    y: &Tensor,
) -> Result<()> {
    let n = a.numel();
    expect_numel(label, "b", b, n)?;
    expect_numel(label, "output", y, n)?;
    expect_distinct(label, y, &[a, b])?;
    let key = PipelineKey::new("elementwise", "add").with("N", n as u32);
    program.dispatch(
        gpu,
        label,
        key,
        &[Binding::Tensor(a), Binding::Tensor(b), Binding::Tensor(y)],
        grid_1d(groups_of_64(n)),
    )
}

/// Record `y = a · scale`.
pub fn record_scale(
    gpu: &Gpu,
    program: &mut Program,
    label: &str,
    a: &Tensor,
    scale: f32,
    y: &Tensor,
) -> Result<()> {
    let n = a.numel();
    expect_numel(label, "output", y, n)?;
    expect_distinct(label, y, &[a])?;
    let key = PipelineKey::new("elementwise", "scale")
        .with("N", n as u32)
        .with("SCALE", scale);
    program.dispatch(
        gpu,
        label,
        key,
        &[Binding::Tensor(a), Binding::Unused, Binding::Tensor(y)],
        grid_1d(groups_of_64(n)),
    )
}

/// Record `y[r, c] = a[r, c] + b[r / group, c]` for `a` of `[rows, cols]` and `b` of
/// `[rows / group, cols]`: a row vector per group of rows (e.g. per sample, over its tokens).
#[allow(clippy::too_many_arguments)]
pub fn record_add_broadcast(
    gpu: &Gpu,
    program: &mut Program,
    label: &str,
    a: &Tensor,
    b: &Tensor,
    y: &Tensor,
    rows: usize,
    cols: usize,
    group: usize,
) -> Result<()> {
    if group == 0 || !rows.is_multiple_of(group) {
        return Err(Error::shape(
            label,
            format!("{rows} rows do not split into groups of {group}"),
        ));
    }
    expect_numel(label, "a", a, rows * cols)?;
    expect_numel(label, "b", b, rows / group * cols)?;
    expect_numel(label, "output", y, rows * cols)?;
    expect_distinct(label, y, &[a, b])?;
    let key = PipelineKey::new("elementwise", "add_broadcast")
        .with("N", (rows * cols) as u32)
        .with("C", cols as u32)
        .with("GROUP", group as u32);
    program.dispatch(
        gpu,
        label,
        key,
        &[Binding::Tensor(a), Binding::Tensor(b), Binding::Tensor(y)],
        grid_1d(groups_of_64(rows * cols)),
    )
}

/// Record `y = [a, a, …, a]` (`copies` times): one sample's tensor repeated over a batch.
pub fn record_repeat(
    gpu: &Gpu,
    program: &mut Program,
    label: &str,
    a: &Tensor,
    copies: usize,
    y: &Tensor,
) -> Result<()> {
    let n = a.numel();
    expect_numel(label, "output", y, n * copies)?;
    expect_distinct(label, y, &[a])?;
    let key = PipelineKey::new("elementwise", "repeat")
        .with("N", (n * copies) as u32)
        .with("C", n as u32);
    program.dispatch(
        gpu,
        label,
        key,
        &[Binding::Tensor(a), Binding::Unused, Binding::Tensor(y)],
        grid_1d(groups_of_64(n * copies)),
    )
}
