//! A whole encoder layer as one dispatch (`shaders/encoder_layer.wgsl`): one workgroup per
//! sample, the four matrices packed into one weights buffer (f32 or f16 storage, as the linear
//! kernels), the biases and norms into another, and the sample's activations in a scratch buffer
//! that the program's memory plan shares with the other layers. The seven-dispatch path of
//! [`crate::models::transformer`] is its tested reference.

use crate::error::{Error, Result};
use crate::gpu::{Binding, Gpu, PipelineKey, Program, Tensor};
use crate::models::transformer_weights::{EncoderLayerConfig, EncoderLayerWeights};
use crate::ops::linear::upload_weights4;
use crate::ops::{expect_distinct, expect_numel, repack_columns, Film};

/// Whether layers and denoising steps are recorded fused: `HUMANFLOW_FUSED` = `always`,
/// `never`, or `auto` (unset: the default), which fuses on hardware adapters and not on CPU
/// adapters. On lavapipe each workgroup (one sample) runs on one CPU thread, and the fused
/// paper-size track+forecast with 10 samples took 1.67× the kernel-by-kernel wall-clock
/// (`cargo bench --bench end_to_end`, both in one process), so `auto` keeps the unfused path
/// there; the fused plan is 55 dispatches instead of 855.
pub fn fusion_wanted(gpu: &Gpu) -> Result<bool> {
    match std::env::var("HUMANFLOW_FUSED").as_deref() {
        Err(_) | Ok("auto") => Ok(!gpu.is_software()),
        Ok("always") => Ok(true),
        Ok("never") => Ok(false),
        Ok(other) => Err(Error::Input {
            call: "HUMANFLOW_FUSED".into(),
            problem: format!("{other:?}: use always, never or auto"),
        }),
    }
}

/// One encoder layer's weights packed for the fused kernel.
pub struct FusedEncoderLayer {
    name: String,
    cfg: EncoderLayerConfig,
    w4: Tensor,
    p4: Tensor,
    f16: bool,
    /// vec4 offsets: W_QKV, W_OUT, W_L1, W_L2, then P_QKV, P_OUT, P_L1, P_L2, P_N1G, P_N1B,
    /// P_N2G, P_N2B.
    offsets: [u32; 12],
}

impl FusedEncoderLayer {
    /// Whether the fused kernel covers `cfg`: every width (d, the feed-forward, a head) a
    /// multiple of 4, so that every activation row is whole vec4s.
    pub fn supports(cfg: &EncoderLayerConfig) -> bool {
        let d = cfg.d_model;
        cfg.heads > 0
            && d.is_multiple_of(cfg.heads)
            && d.is_multiple_of(4)
            && cfg.ff.is_multiple_of(4)
            && (d / cfg.heads).is_multiple_of(4)
    }

    /// Pack and upload a layer; `None` where [`FusedEncoderLayer::supports`] says no, the
    /// adapter binds fewer than the kernel's 10 storage buffers, or the packed matrices exceed
    /// one binding.
    pub(crate) fn new(
        gpu: &Gpu,
        name: &str,
        cfg: EncoderLayerConfig,
        w: &EncoderLayerWeights,
    ) -> Result<Option<Self>> {
        if !Self::supports(&cfg) || !adapter_binds_enough(gpu) {
            return Ok(None);
        }
        let (mut weights, mut small) = (Vec::new(), Vec::new());
        let offsets = pack_layer(name, &cfg, w, &mut weights, &mut small)?;
        if 4 * weights.len() as u64 > gpu.max_tensor_bytes() {
            return Ok(None);
        }
        let (w4, f16) = upload_weights4(gpu, &format!("{name}.fused.weights"), &weights)?;
        let p4 = Tensor::from_f32(
            gpu,
            &format!("{name}.fused.vectors"),
            &[small.len()],
            &small,
        )?;
        Ok(Some(FusedEncoderLayer {
            name: name.into(),
            cfg,
            w4,
            p4,
            f16,
            offsets,
        }))
    }

    /// Whether the weights are stored as f16 on the GPU.
    pub fn uses_f16(&self) -> bool {
        self.f16
    }

    /// Floats of scratch one sample of `seq` tokens uses (`per_sample()` of the shader).
    pub fn scratch_floats(cfg: &EncoderLayerConfig, seq: usize) -> usize {
        let (d, ff, h) = (cfg.d_model, cfg.ff, cfg.heads);
        seq * (6 * d + ff) + (h * seq * seq).next_multiple_of(4)
    }

    /// Record the layer (then the FiLM, where given) on `x` `[batch·seq, d]` into `out`, one
    /// workgroup per sample.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn record(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        x: &Tensor,
        out: &Tensor,
        batch: usize,
        seq: usize,
        film: Option<Film<'_>>,
    ) -> Result<()> {
        let c = &self.cfg;
        let op = format!("{} (fused)", self.name);
        let rows = batch * seq;
        expect_numel(&op, "input", x, rows * c.d_model)?;
        expect_numel(&op, "output", out, rows * c.d_model)?;
        expect_distinct(&op, out, &[x])?;
        let film_rows = match film {
            Some(f) => {
                expect_distinct(&op, out, &[f.gamma_beta])?;
                Some(f.check(&op, rows, c.d_model)?)
            }
            None => None,
        };
        if rows == 0 {
            return Ok(());
        }
        let scratch = Tensor::scratch(
            gpu,
            &format!("{}.fused.scratch", self.name),
            &[batch * Self::scratch_floats(c, seq)],
        );
        let key = layer_key(gpu, "layer_main", c, self.f16, seq, film_rows);
        let plan = Plan::layers(c, self.offsets, seq, [1, 0, 0, (2 * c.d_model / 4) as u32]);
        let film_binding = film.map_or(&self.p4, |f| f.gamma_beta);
        program.dispatch(
            gpu,
            op,
            key,
            &[
                Binding::Tensor(x),
                Binding::Tensor(&self.w4),
                Binding::Tensor(&self.p4),
                Binding::Tensor(out),
                Binding::Tensor(&scratch),
                Binding::Tensor(film_binding),
                // The head's and tail's bindings, which `layer_main` does not have.
                Binding::Unused,
                Binding::Unused,
                Binding::Unused,
                Binding::Unused,
                Binding::Uniform(bytemuck::bytes_of(&plan)),
            ],
            [batch as u32, 1, 1],
        )
    }
}

/// Rows of a register tile: a divisor of `seq` near the linear kernels' tile (8 on CPU
/// adapters, 4 on GPUs; see `Tiling::for_layer`), so that no tile computes rows past the
/// sample's end where that is possible.
pub(crate) fn rows_per_tile(gpu: &Gpu, seq: usize) -> u32 {
    let top = if gpu.is_software() { 8 } else { 4 };
    let best = (1..=top.min(seq.max(1)))
        .rev()
        .find(|r| seq.is_multiple_of(*r))
        .unwrap_or(1);
    // A divisor far below the tile (a prime seq) loses more than a partly empty last tile.
    if best * 2 < top.min(seq) {
        top.min(seq) as u32
    } else {
        best as u32
    }
}

/// Append a layer's four matrices (transposed vec4 columns) to `weights` and its biases and
/// norms to `small`; returns the vec4 offsets W_QKV, W_OUT, W_L1, W_L2, P_QKV, P_OUT, P_L1,
/// P_L2, P_N1G, P_N1B, P_N2G, P_N2B (`shaders/encoder_layer.wgsl`) relative to the block starts.
pub(crate) fn pack_layer(
    name: &str,
    cfg: &EncoderLayerConfig,
    w: &EncoderLayerWeights,
    weights: &mut Vec<f32>,
    small: &mut Vec<f32>,
) -> Result<[u32; 12]> {
    let (d, ff) = (cfg.d_model, cfg.ff);
    let (w0, s0) = (weights.len(), small.len());
    let mut offsets = [0u32; 12];
    let matrices: [(&[f32], usize, usize); 4] = [
        (&w.in_proj_weight, 3 * d, d),
        (&w.out_proj_weight, d, d),
        (&w.linear1_weight, ff, d),
        (&w.linear2_weight, d, ff),
    ];
    for (i, (m, out, inp)) in matrices.into_iter().enumerate() {
        if m.len() != out * inp {
            return Err(Error::shape(
                name,
                format!("matrix {i} has {} values, expected {out}×{inp}", m.len()),
            ));
        }
        offsets[i] = vec4_offset(name, weights.len() - w0)?;
        weights.extend(repack_columns(m, out, inp));
    }
    let vectors: [(&[f32], usize); 8] = [
        (&w.in_proj_bias, 3 * d),
        (&w.out_proj_bias, d),
        (&w.linear1_bias, ff),
        (&w.linear2_bias, d),
        (&w.norm1.0, d),
        (&w.norm1.1, d),
        (&w.norm2.0, d),
        (&w.norm2.1, d),
    ];
    for (i, (v, n)) in vectors.into_iter().enumerate() {
        if v.len() != n {
            return Err(Error::shape(
                name,
                format!("vector {i} has {} values, expected {n}", v.len()),
            ));
        }
        offsets[4 + i] = vec4_offset(name, small.len() - s0)?;
        small.extend_from_slice(v);
    }
    Ok(offsets)
}

/// The pipeline of the fused kernel for a layer's norm placement and activation, a sequence
/// length (its register tile) and a FiLM; shapes and offsets are in the [`Plan`].
pub(crate) fn layer_key(
    gpu: &Gpu,
    entry: &'static str,
    cfg: &EncoderLayerConfig,
    f16: bool,
    seq: usize,
    film_rows: Option<usize>,
) -> PipelineKey {
    let u = |v: usize| v as u32;
    let shader = if f16 {
        "encoder_layer_f16"
    } else {
        "encoder_layer"
    };
    let mut key = PipelineKey::new(shader, entry)
        .with("NORM_FIRST", cfg.norm_first)
        .with("ACT", cfg.activation.code())
        .with("EPS", cfg.eps)
        .with("ROWS", rows_per_tile(gpu, seq));
    if let Some(gb_rows) = film_rows {
        key = key.with("HAS_FILM", true).with("FILM_ROWS", u(gb_rows));
    }
    key
}

/// The kernel's uniform `Plan` (shaders/encoder_layer.wgsl).
#[derive(Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub(crate) struct Plan {
    /// Layers, vec4 of weights per layer, vec4 of vectors per layer, vec4 per γβ row.
    pub layers: [u32; 4],
    /// On, weights, bias, unused.
    pub head: [u32; 4],
    /// On, weights, bias, add noise.
    pub tail: [u32; 4],
    /// c_x0, c_xt, σ, unused.
    pub coef: [f32; 4],
    /// T, D, H, FF.
    pub dims: [u32; 4],
    /// The vec4 offsets within a layer's blocks, as [`pack_layer`] returns them.
    pub offsets: [u32; 12],
    /// The latent width (head input, tail output), unused ×3.
    pub misc: [u32; 4],
}

impl Plan {
    /// The plan of `layers` layers of `cfg` packed at `offsets`, for `seq` tokens, without a
    /// head or a tail; γβ rows of `film_row4` vec4.
    pub(crate) fn layers(
        cfg: &EncoderLayerConfig,
        offsets: [u32; 12],
        seq: usize,
        layers: [u32; 4],
    ) -> Self {
        let u = |v: usize| v as u32;
        Plan {
            layers,
            dims: [u(seq), u(cfg.d_model), u(cfg.heads), u(cfg.ff)],
            offsets,
            ..Plan::default()
        }
    }
}

/// The fused kernel needs 10 storage buffers per stage.
pub(crate) fn adapter_binds_enough(gpu: &Gpu) -> bool {
    gpu.report().limits.max_storage_buffers_per_shader_stage >= 10
}

fn vec4_offset(name: &str, floats: usize) -> Result<u32> {
    u32::try_from(floats / 4)
        .map_err(|_| Error::shape(name, "the packed layer exceeds 2³² vec4 offsets"))
}
