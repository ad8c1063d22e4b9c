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
    rows_per_invocation: u32,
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
            rows_per_invocation: 4,
        })
    }

    /// Choose how many rows each invocation computes (1..=8; benchmarks tune this).
    pub fn with_rows_per_invocation(mut self, rows: u32) -> Self {
        self.rows_per_invocation = rows.clamp(1, 8);
        self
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
        let rpi = self.rows_per_invocation;
        let key = PipelineKey::new("linear", "main")
            .with("M", rows as u32)
            .with("N", self.out_features as u32)
            .with("K", self.in_features as u32)
            .with("ACT", self.activation.code())
            .with("ROWS", rpi);
        let gx = (self.out_features.div_ceil(4) as u32).div_ceil(64);
        let gy = (rows as u32).div_ceil(rpi);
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
            [gx, gy, 1],
        )
    }
}
