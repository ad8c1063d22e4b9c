//! Linear layer with fused bias and activation (`shaders/linear.wgsl`).

use super::{
    expect_distinct, expect_len, expect_numel, pad_bias, repack_columns, Activation, Film,
};
use crate::error::{Error, Result};
use crate::gpu::{Binding, Gpu, PipelineKey, Program, Tensor};

/// What a linear kernel adds after its product (`shaders/prelude/linear_epilogue.wgsl`): an
/// addend `[rows, out]` and a row addend `[period, out]` repeating every `period` rows (both
/// before the activation), and a FiLM after it.
#[derive(Clone, Copy, Default)]
pub struct Epilogue<'a> {
    /// `[rows, out]`, added before the activation.
    pub addend: Option<&'a Tensor>,
    /// (`[period, out]`, period): row r gets row r mod period, before the activation.
    pub row_addend: Option<(&'a Tensor, usize)>,
    /// y · (1 + γ) + β after the activation.
    pub film: Option<Film<'a>>,
}

/// `y = act(x · Wᵀ + b)` with W `[out, in]` as in PyTorch, repacked at load for vec4 access.
pub struct Linear {
    name: String,
    in_features: usize,
    out_features: usize,
    activation: Activation,
    w4: Tensor,
    bias4: Tensor,
    tiling: Tiling,
    subgroups: bool,
    f16: bool,
}

/// The register tile of one invocation of the linear kernel (see `shaders/linear.wgsl`):
/// `rows` rows (1..=8) × `cols4` vec4 column groups (1..=2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tiling {
    /// Rows per invocation.
    pub rows: u32,
    /// vec4 column groups per invocation.
    pub cols4: u32,
}

impl Tiling {
    /// The tile for a layer of `out_features` on an adapter: 4×4 on GPUs; 8×4 on CPU adapters
    /// (lavapipe), where loads dominate and more rows per loaded weight pay (measured with
    /// `cargo bench --bench kernels`: 8×4 ran 1.2–1.3× faster than 4×4 and than 6×8 at the
    /// denoiser's shapes). `out_features` is there for tiles that depend on the layer's width.
    pub fn for_layer(gpu: &Gpu, out_features: usize) -> Self {
        let _ = out_features;
        if gpu.is_software() {
            Tiling { rows: 8, cols4: 1 }
        } else {
            Tiling { rows: 4, cols4: 1 }
        }
    }
}

/// Upload repacked vec4 weights (`repack_columns` layout) as the weights preludes read them:
/// f16 where the adapter and [`crate::gpu::F16Weights`] say so (then true), else f32.
pub(crate) fn upload_weights4(gpu: &Gpu, name: &str, w4: &[f32]) -> Result<(Tensor, bool)> {
    if !gpu.f16_weights_for(w4) {
        return Ok((Tensor::from_f32(gpu, name, &[w4.len()], w4)?, false));
    }
    // Pairs of f16 in u32 words (little-endian, as WGSL's array<vec4<f16>> reads them).
    crate::gpu::check_finite(name, w4)?;
    let words: Vec<u32> = w4
        .chunks(2)
        .map(|p| {
            let lo = half::f16::from_f32(p[0]).to_bits() as u32;
            let hi = half::f16::from_f32(p[1]).to_bits() as u32;
            lo | (hi << 16)
        })
        .collect();
    Ok((Tensor::from_u32(gpu, name, &[words.len()], &words)?, true))
}

impl Linear {
    /// Upload a layer. `weight` is PyTorch's `[out, in]`, `bias` `[out]` or none.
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
            return Err(Error::shape(
                name,
                "a linear layer needs in and out features ≥ 1",
            ));
        }
        let w4 = repack_columns(weight, out_features, in_features);
        let b4 = pad_bias(bias, out_features);
        let (w4, f16) = upload_weights4(gpu, &format!("{name}.weight"), &w4)?;
        Ok(Linear {
            f16,
            name: name.into(),
            in_features,
            out_features,
            activation,
            w4,
            bias4: Tensor::from_f32(gpu, &format!("{name}.bias"), &[b4.len()], &b4)?,
            tiling: Tiling::for_layer(gpu, out_features),
            // Measured faster on lavapipe (`cargo bench --bench kernels`); GPUs keep the plain
            // kernel, whose weight reads coalesce and whose x reads are cheap broadcasts there.
            subgroups: gpu.report().subgroups && gpu.is_software(),
        })
    }

    /// Choose the tile (tests cover several; benchmarks tune them).
    pub fn with_tiling(mut self, tiling: Tiling) -> Result<Self> {
        if !(1..=8).contains(&tiling.rows) || !(1..=2).contains(&tiling.cols4) {
            return Err(Error::shape(
                &self.name,
                format!("tile {tiling:?} outside rows 1..=8, cols4 1..=2"),
            ));
        }
        self.tiling = tiling;
        Ok(self)
    }

    /// The tile in use.
    pub fn tiling(&self) -> Tiling {
        self.tiling
    }

    /// Use (or not) the subgroup variant (`shaders/linear_subgroup.wgsl`, rows per invocation
    /// from the tile, one vec4 column group); errors where the adapter has no subgroups.
    pub fn with_subgroups(mut self, gpu: &Gpu, on: bool) -> Result<Self> {
        if on && !gpu.report().subgroups {
            return Err(Error::shape(
                &self.name,
                "the adapter has no subgroup operations",
            ));
        }
        self.subgroups = on;
        Ok(self)
    }

    /// Whether the weights are stored as f16 on the GPU ([`crate::gpu::F16Weights`]).
    pub fn uses_f16(&self) -> bool {
        self.f16
    }

    /// Whether the subgroup variant runs.
    pub fn uses_subgroups(&self) -> bool {
        self.subgroups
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
        self.record_with_addend(gpu, program, x, None, y, rows)
    }

    /// Record `y = act(x · Wᵀ + b + addend)`, the addend `[rows, out]` added before the
    /// activation (a residual, or a precomputed part of a concatenated input).
    pub fn record_with_addend(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        x: &Tensor,
        addend: Option<&Tensor>,
        y: &Tensor,
        rows: usize,
    ) -> Result<()> {
        let epilogue = Epilogue {
            addend,
            ..Epilogue::default()
        };
        self.record_fused(gpu, program, x, epilogue, y, rows)
    }

    /// Record `y = FiLM(act(x · Wᵀ + b + addend + row addend))`: the addends before the
    /// activation, the FiLM (y · (1 + γ) + β) after it.
    pub fn record_fused(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        x: &Tensor,
        epilogue: Epilogue<'_>,
        y: &Tensor,
        rows: usize,
    ) -> Result<()> {
        let Epilogue {
            addend,
            row_addend,
            film,
        } = epilogue;
        if let Some((r, period)) = row_addend {
            if period == 0 || !rows.is_multiple_of(period) {
                return Err(Error::shape(
                    &self.name,
                    format!("row addend of period {period} over {rows} rows"),
                ));
            }
            expect_numel(&self.name, "row addend", r, period * self.out_features)?;
            expect_distinct(&self.name, y, &[r])?;
        }
        expect_numel(&self.name, "input", x, rows * self.in_features)?;
        expect_numel(&self.name, "output", y, rows * self.out_features)?;
        expect_distinct(&self.name, y, &[x])?;
        if let Some(a) = addend {
            expect_numel(&self.name, "addend", a, rows * self.out_features)?;
            expect_distinct(&self.name, y, &[a])?;
        }
        // FiLM with the rows of its γβ (1 or one per sample).
        let film = match film {
            Some(f) => {
                expect_distinct(&self.name, y, &[f.gamma_beta])?;
                Some((f, f.check(&self.name, rows, self.out_features)?))
            }
            None => None,
        };
        if rows == 0 {
            return Ok(());
        }
        let film_binding = Binding::Tensor(film.map_or(&self.bias4, |(f, _)| f.gamma_beta));
        let row_binding = Binding::Tensor(row_addend.map_or(&self.bias4, |(r, _)| r));
        let n4 = self.out_features.div_ceil(4) as u32;
        let k4 = self.in_features.is_multiple_of(4);
        let (plain, subgroup) = if self.f16 {
            ("linear_f16", "linear_subgroup_f16")
        } else {
            ("linear", "linear_subgroup")
        };
        // The activation and the epilogue, shared by both kernel variants; the shape and the
        // epilogue's periods go in a uniform (`LinearShape` of shaders/prelude/linear_epilogue.wgsl),
        // so layers of every shape share a pipeline.
        let key = |shader, entry| {
            let mut key = PipelineKey::new(shader, entry)
                .with("ACT", self.activation.code())
                .with("HAS_ADDEND", addend.is_some());
            if film.is_some() {
                key = key.with("HAS_FILM", true);
            }
            if row_addend.is_some() {
                key = key.with("HAS_ROW_ADDEND", true);
            }
            key
        };
        let shape: [u32; 6] = [
            rows as u32,
            self.out_features as u32,
            self.in_features as u32,
            film.map_or(1, |(f, _)| f.rows_per_sample as u32),
            film.map_or(1, |(_, gb_rows)| gb_rows as u32),
            row_addend.map_or(1, |(_, period)| period as u32),
        ];
        let shape = Binding::Uniform(bytemuck::cast_slice(&shape));
        let Tiling { rows: r, cols4 } = self.tiling;
        if self.subgroups {
            let key = key(subgroup, "main").with("ROWS", r);
            let addend = Binding::Tensor(addend.unwrap_or(&self.bias4));
            return program.dispatch(
                gpu,
                self.name.clone(),
                key,
                &[
                    Binding::Tensor(x),
                    Binding::Tensor(&self.w4),
                    Binding::Tensor(&self.bias4),
                    Binding::Tensor(y),
                    Binding::Unused,
                    addend,
                    film_binding,
                    row_binding,
                    shape,
                ],
                [n4.div_ceil(64), (rows as u32).div_ceil(r), 1],
            );
        }
        let entry = if k4 {
            "columns_in_lanes_k4"
        } else {
            "columns_in_lanes"
        };
        let key = key(plain, entry).with("ROWS", r).with("COLS4", cols4);
        let addend = Binding::Tensor(addend.unwrap_or(&self.bias4));
        let grid = [n4.div_ceil(64 * cols4), (rows as u32).div_ceil(r), 1];
        program.dispatch(
            gpu,
            self.name.clone(),
            key,
            &if k4 {
                [
                    Binding::Unused,
                    Binding::Tensor(&self.w4),
                    Binding::Tensor(&self.bias4),
                    Binding::Tensor(y),
                    Binding::Tensor(x),
                    addend,
                    film_binding,
                    row_binding,
                    shape,
                ]
            } else {
                [
                    Binding::Tensor(x),
                    Binding::Tensor(&self.w4),
                    Binding::Tensor(&self.bias4),
                    Binding::Tensor(y),
                    Binding::Unused,
                    addend,
                    film_binding,
                    row_binding,
                    shape,
                ]
            },
            grid,
        )
    }
}
