//! 3-D convolution (kernel 3, padding 1), channels last, fused bias and ReLU
//! (`shaders/conv3d.wgsl`).

use super::{
    expect_distinct, expect_len, expect_numel, groups_of_64, pad_bias, repack_columns, Activation,
};
use crate::error::{Error, Result};
use crate::gpu::{Binding, Gpu, PipelineKey, Program, Tensor};

/// A Conv3d(k=3, p=1, s=1) with PyTorch's weight `[out, in, 3, 3, 3]`, applied to
/// channels-last grids `[batch, X, Y, Z, in]`.
pub struct Conv3d {
    name: String,
    in_channels: usize,
    out_channels: usize,
    activation: Activation,
    w4: Tensor,
    bias4: Tensor,
}

impl Conv3d {
    /// Upload a layer.
    pub fn new(
        gpu: &Gpu,
        name: &str,
        weight: &[f32],
        bias: Option<&[f32]>,
        in_channels: usize,
        out_channels: usize,
        activation: Activation,
    ) -> Result<Self> {
        expect_len(
            name,
            "weight",
            weight.len(),
            &[out_channels, in_channels, 3, 3, 3],
        )?;
        if let Some(b) = bias {
            expect_len(name, "bias", b.len(), &[out_channels])?;
        }
        if !matches!(activation, Activation::None | Activation::Relu) {
            return Err(Error::shape(
                name,
                format!("conv3d fuses none or ReLU, not {activation:?}"),
            ));
        }
        // [out, in, 27] → rows r = tap·in + ci.
        let mut by_tap = vec![0.0f32; weight.len()];
        for o in 0..out_channels {
            for ci in 0..in_channels {
                for tap in 0..27 {
                    by_tap[o * 27 * in_channels + tap * in_channels + ci] =
                        weight[(o * in_channels + ci) * 27 + tap];
                }
            }
        }
        let w4 = repack_columns(&by_tap, out_channels, 27 * in_channels);
        let b4 = pad_bias(bias, out_channels);
        Ok(Conv3d {
            name: name.into(),
            in_channels,
            out_channels,
            activation,
            w4: Tensor::from_f32(gpu, &format!("{name}.weight"), &[w4.len()], &w4)?,
            bias4: Tensor::from_f32(gpu, &format!("{name}.bias"), &[b4.len()], &b4)?,
        })
    }

    /// Output channels.
    pub fn out_channels(&self) -> usize {
        self.out_channels
    }

    /// Record the convolution of `x` `[batch, X, Y, Z, in]` into `y` `[batch, X, Y, Z, out]`.
    pub fn record(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        x: &Tensor,
        y: &Tensor,
        batch: usize,
        grid: [usize; 3],
    ) -> Result<()> {
        let voxels = grid[0] * grid[1] * grid[2];
        if voxels == 0 {
            return Err(Error::shape(&self.name, format!("empty grid {grid:?}")));
        }
        expect_numel(&self.name, "input", x, batch * voxels * self.in_channels)?;
        expect_numel(&self.name, "output", y, batch * voxels * self.out_channels)?;
        expect_distinct(&self.name, y, &[x])?;
        let key = PipelineKey::new("conv3d", "main")
            .with("B", batch as u32)
            .with("X", grid[0] as u32)
            .with("Y", grid[1] as u32)
            .with("Z", grid[2] as u32)
            .with("C_IN", self.in_channels as u32)
            .with("C_OUT", self.out_channels as u32)
            .with("ACT", self.activation.code());
        let columns = batch * grid[0] * grid[1] * grid[2].div_ceil(8);
        let groups = groups_of_64(columns);
        let gx = groups.clamp(1, 65_535);
        let co4 = self.out_channels.div_ceil(4) as u32;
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
            [gx, co4, groups.div_ceil(gx)],
        )
    }
}
