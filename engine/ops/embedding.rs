//! Sinusoidal positional encoding and embedding-table lookup (`shaders/embedding.wgsl`).

use super::{expect_distinct, expect_numel, grid_1d, groups_of_64};
use crate::error::Result;
use crate::gpu::{Binding, Gpu, PipelineKey, Program, Tensor};

/// Record `y[b, t, d] = x[b, t, d] + PE(t, d)` over `[batch, seq, dim]`.
#[allow(clippy::too_many_arguments)]
pub fn record_add_positional(
    gpu: &Gpu,
    program: &mut Program,
    label: &str,
    x: &Tensor,
    y: &Tensor,
    batch: usize,
    seq: usize,
    dim: usize,
) -> Result<()> {
    expect_numel(label, "input", x, batch * seq * dim)?;
    expect_numel(label, "output", y, batch * seq * dim)?;
    expect_distinct(label, y, &[x])?;
    let key = PipelineKey::new("embedding", "add_positional")
        .with("B", batch as u32)
        .with("T", seq as u32)
        .with("D", dim as u32);
    program.dispatch(
        gpu,
        label,
        key,
        &[Binding::Tensor(x), Binding::Tensor(y)],
        grid_1d(groups_of_64(batch * seq * dim)),
    )
}

/// Record `y[r, :] = table[index[r], :]` for `index` (u32) of `[rows]` into a table of
/// `[table_rows, dim]`. An index past the table yields NaN rows (callers validate indices when
/// they write them; the kernel never clamps).
#[allow(clippy::too_many_arguments)]
pub fn record_gather_rows(
    gpu: &Gpu,
    program: &mut Program,
    label: &str,
    table: &Tensor,
    index: &Tensor,
    y: &Tensor,
    table_rows: usize,
    dim: usize,
) -> Result<()> {
    let rows = index.numel();
    expect_numel(label, "table", table, table_rows * dim)?;
    expect_numel(label, "output", y, rows * dim)?;
    expect_distinct(label, y, &[table, index])?;
    let key = PipelineKey::new("embedding", "gather_rows")
        .with("B", rows as u32)
        .with("D", dim as u32)
        .with("TABLE_ROWS", table_rows as u32);
    program.dispatch(
        gpu,
        label,
        key,
        &[
            Binding::Unused,
            Binding::Tensor(y),
            Binding::Tensor(table),
            Binding::Tensor(index),
        ],
        grid_1d(groups_of_64(rows * dim)),
    )
}
