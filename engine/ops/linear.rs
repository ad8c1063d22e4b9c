//! Linear layer with fused bias and activation (`shaders/linear.wgsl`).

use super::{expect_distinct, expect_len, expect_numel, pad_bias, repack_columns, Activation};
use crate::error::{Error, Result};
use crate::gpu::{Binding, Gpu, PipelineKey, Program, Tensor};

/// `y = act(x · Wᵀ + b)` with W [out, in] as in PyTorch, repacked at load for vec4 access.
pub struct Linear {
    name: String,
    in_features: usize,
    out_features: usize,
    activation: Activation,
    w4: Tensor,
    bias4: Tensor,
    tiling: Tiling,
}

/// How the linear kernel spreads its output over lanes (see `shaders/linear.wgsl`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tiling {
    /// Lanes over vec4 column groups, `rows` rows per invocation (1..=8): for GPUs.
    ColumnsInLanes {
        /// Rows per invocation.
        rows: u32,
    },
    /// Lanes over rows, `cols4` vec4 column groups per invocation (1..=8), `lanes` per
    /// workgroup: for CPU adapters (lavapipe).
    RowsInLanes {
        /// vec4 column groups per invocation.
        cols4: u32,
        /// Invocations per workgroup.
        lanes: u32,
    },
}

impl Tiling {
    /// The default for an adapter: rows in lanes on CPU adapters, columns in lanes on GPUs.
    pub fn for_adapter(gpu: &Gpu) -> Self {
        if gpu.is_software() {
            Tiling::RowsInLanes { cols4: 4, lanes: 32 }
        } else {
            Tiling::ColumnsInLanes { rows: 4 }
        }
    }
}

impl Linear {
    /// Upload a layer. `weight` is PyTorch's [out, in], `bias` [out] or none.
    pub fn new(
        gpu: &Gpu,
        name: &str,
        weight: &[f32],
        bias: Option<&[f32]>,
        in_features: usize,
        out_features: usize,
        activation: Activation,
    ) -> Result<Self> {
        expect_len(name, "weight", weight.len(), &[out_features, in_features])?;
        if let Some(b) = bias {
            expect_len(name, "bias", b.len(), &[out_features])?;
        }
        if in_features == 0 || out_features == 0 {
            return Err(Error::shape(name, "a linear layer needs in and out features ≥ 1"));
        }
        let w4 = repack_columns(weight, out_features, in_features);
        let b4 = pad_bias(bias, out_features);
        Ok(Linear {
            name: name.into(),
            in_features,
            out_features,
            activation,
            w4: Tensor::from_f32(gpu, &format!("{name}.weight"), &[w4.len()], &w4)?,
            bias4: Tensor::from_f32(gpu, &format!("{name}.bias"), &[b4.len()], &b4)?,
            tiling: Tiling::for_adapter(gpu),
        })
    }

    /// Choose the tiling (tests cover both; benchmarks tune them). Errors outside 1..=8.
    pub fn with_tiling(mut self, tiling: Tiling) -> Result<Self> {
        let (what, v) = match tiling {
            Tiling::ColumnsInLanes { rows } => ("rows per invocation", rows),
            Tiling::RowsInLanes { cols4, lanes } => {
                if !(1..=256).contains(&lanes) {
                    return Err(Error::shape(&self.name, format!("lanes per workgroup {lanes} outside 1..=256")));
                }
                ("vec4 column groups per invocation", cols4)
            }
        };
        if !(1..=8).contains(&v) {
            return Err(Error::shape(&self.name, format!("{what} {v} outside 1..=8")));
        }
        self.tiling = tiling;
        Ok(self)
    }

    /// The tiling in use.
    pub fn tiling(&self) -> Tiling {
        self.tiling
    }

    /// Input features.
    pub fn in_features(&self) -> usize {
        self.in_features
    }

    /// Output features.
    pub fn out_features(&self) -> usize {
        self.out_features
    }

    /// Record `y[rows, out] = act(x[rows, in] · Wᵀ + b)`.
    pub fn record(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        x: &Tensor,
        y: &Tensor,
        rows: usize,
    ) -> Result<()> {
        expect_numel(&self.name, "input", x, rows * self.in_features)?;
        expect_numel(&self.name, "output", y, rows * self.out_features)?;
        expect_distinct(&self.name, y, &[x])?;
        if rows == 0 {
            return Ok(());
        }
        let n4 = self.out_features.div_ceil(4) as u32;
        let key = |entry| {
            PipelineKey::new("linear", entry)
                .with("M", rows as u32)
                .with("N", self.out_features as u32)
                .with("K", self.in_features as u32)
                .with("ACT", self.activation.code())
        };
        let (key, grid) = match self.tiling {
            Tiling::ColumnsInLanes { rows: r } => (
                key("columns_in_lanes").with("ROWS", r),
                [n4.div_ceil(64), (rows as u32).div_ceil(r), 1],
            ),
            Tiling::RowsInLanes { cols4, lanes } => (
                key("rows_in_lanes").with("COLS4", cols4).with("WG", lanes),
                [(rows as u32).div_ceil(lanes), n4.div_ceil(cols4), 1],
            ),
        };
        program.dispatch(
            gpu,
            self.name.clone(),
            key,
            &[
                Binding::Tensor(x),
                Binding::Tensor(&self.w4),
                Binding::Tensor(&self.bias4),
                Binding::Tensor(y),
            ],
            grid,
        )
    }
}
