//! 1-D convolution over time, channels last, fused bias and activation (`shaders/conv1d.wgsl`).

use super::{expect_distinct, expect_len, expect_numel, pad_bias, repack_columns, Activation};
use crate::error::{Error, Result};
use crate::gpu::{Binding, Gpu, PipelineKey, Program, Tensor};

/// A Conv1d layer with PyTorch's weight `[out, in, kernel]`, applied to `[batch, length, in]`.
pub struct Conv1d {
    name: String,
    in_channels: usize,
    out_channels: usize,
    kernel: usize,
    stride: usize,
    padding: usize,
    activation: Activation,
    w4: Tensor,
    bias4: Tensor,
}

impl Conv1d {
    /// Upload a layer.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        gpu: &Gpu,
        name: &str,
        weight: &[f32],
        bias: Option<&[f32]>,
        in_channels: usize,
        out_channels: usize,
        kernel: usize,
        stride: usize,
        padding: usize,
        activation: Activation,
    ) -> Result<Self> {
        expect_len(
            name,
            "weight",
            weight.len(),
            &[out_channels, in_channels, kernel],
        )?;
        if let Some(b) = bias {
            expect_len(name, "bias", b.len(), &[out_channels])?;
        }
        if !matches!(activation, Activation::None | Activation::Relu) {
            return Err(Error::shape(
                name,
                format!("conv1d fuses none or ReLU, not {activation:?}"),
            ));
        }
        if kernel == 0 || stride == 0 {
            return Err(Error::shape(name, "kernel and stride must be ≥ 1"));
        }
        // [out, in, k] → rows r = k·in + ci of vec4 columns over out.
        let mut by_tap = vec![0.0f32; weight.len()];
        for o in 0..out_channels {
            for ci in 0..in_channels {
                for k in 0..kernel {
                    by_tap[o * kernel * in_channels + k * in_channels + ci] =
                        weight[(o * in_channels + ci) * kernel + k];
                }
            }
        }
        let w4 = repack_columns(&by_tap, out_channels, kernel * in_channels);
        let b4 = pad_bias(bias, out_channels);
        Ok(Conv1d {
            name: name.into(),
            in_channels,
            out_channels,
            kernel,
            stride,
            padding,
            activation,
            w4: Tensor::from_f32(gpu, &format!("{name}.weight"), &[w4.len()], &w4)?,
            bias4: Tensor::from_f32(gpu, &format!("{name}.bias"), &[b4.len()], &b4)?,
        })
    }

    /// Output length for an input of `length` positions.
    pub fn out_length(&self, length: usize) -> Option<usize> {
        let padded = length + 2 * self.padding;
        (padded >= self.kernel).then(|| (padded - self.kernel) / self.stride + 1)
    }

    /// Output channels.
    pub fn out_channels(&self) -> usize {
        self.out_channels
    }

    /// Record the convolution of `x` `[batch, length, in]` into `y` `[batch, out_length, out]`.
    pub fn record(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        x: &Tensor,
        y: &Tensor,
        batch: usize,
        length: usize,
    ) -> Result<()> {
        let lo = self.out_length(length).ok_or_else(|| {
            Error::shape(
                &self.name,
                format!(
                    "input length {length} is shorter than the kernel {}",
                    self.kernel
                ),
            )
        })?;
        expect_numel(&self.name, "input", x, batch * length * self.in_channels)?;
        expect_numel(&self.name, "output", y, batch * lo * self.out_channels)?;
        expect_distinct(&self.name, y, &[x])?;
        let key = PipelineKey::new("conv1d", "main")
            .with("B", batch as u32)
            .with("L_IN", length as u32)
            .with("L_OUT", lo as u32)
            .with("C_IN", self.in_channels as u32)
            .with("C_OUT", self.out_channels as u32)
            .with("KS", self.kernel as u32)
            .with("S", self.stride as u32)
            .with("P", self.padding as u32)
            .with("ACT", self.activation.code());
        let gx = (self.out_channels.div_ceil(4) as u32).div_ceil(64);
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
            [gx, (batch * lo) as u32, 1],
        )
    }
}
