//! Elementwise add, scale and broadcast add, and copies of column blocks
//! (`shaders/elementwise.wgsl`).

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

/// Record `y = [a ‖ b]` by rows: `a` `[rows, ca]` and `b` `[rows, cb]` side by side in `y`
/// `[rows, ca + cb]` (two latents' features concatenated per token).
#[allow(clippy::too_many_arguments)]
pub fn record_concat(
    gpu: &Gpu,
    program: &mut Program,
    label: &str,
    a: &Tensor,
    b: &Tensor,
    y: &Tensor,
    rows: usize,
    ca: usize,
    cb: usize,
) -> Result<()> {
    if ca == 0 || cb == 0 {
        return Err(Error::shape(
            label,
            format!("concatenates {ca} and {cb} columns; both must be ≥ 1"),
        ));
    }
    expect_numel(label, "a", a, rows * ca)?;
    expect_numel(label, "b", b, rows * cb)?;
    expect_numel(label, "output", y, rows * (ca + cb))?;
    expect_distinct(label, y, &[a, b])?;
    let n = rows * (ca + cb);
    let key = PipelineKey::new("elementwise", "concat")
        .with("N", n as u32)
        .with("C", ca as u32)
        .with("C2", cb as u32);
    program.dispatch(
        gpu,
        label,
        key,
        &[Binding::Tensor(a), Binding::Tensor(b), Binding::Tensor(y)],
        grid_1d(groups_of_64(n)),
    )
}

/// Record `y[r, c] = a[r, offset + c]` for `a` `[rows, cols]` and `y` `[rows, width]`: a block
/// of columns (one latent's features of a concatenation).
#[allow(clippy::too_many_arguments)]
pub fn record_slice(
    gpu: &Gpu,
    program: &mut Program,
    label: &str,
    a: &Tensor,
    y: &Tensor,
    rows: usize,
    cols: usize,
    offset: usize,
    width: usize,
) -> Result<()> {
    if width == 0 || offset + width > cols {
        return Err(Error::shape(
            label,
            format!("columns {offset}..{} of {cols}", offset + width),
        ));
    }
    expect_numel(label, "a", a, rows * cols)?;
    expect_numel(label, "output", y, rows * width)?;
    expect_distinct(label, y, &[a])?;
    let n = rows * width;
    let key = PipelineKey::new("elementwise", "slice")
        .with("N", n as u32)
        .with("C", cols as u32)
        .with("C2", width as u32)
        .with("OFF", offset as u32);
    program.dispatch(
        gpu,
        label,
        key,
        &[Binding::Tensor(a), Binding::Unused, Binding::Tensor(y)],
        grid_1d(groups_of_64(n)),
    )
}
