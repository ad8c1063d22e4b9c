//! Layer norm over the last dimension, optionally fused with a residual add
//! (`shaders/layer_norm.wgsl`).

use super::{expect_distinct, expect_len, expect_numel, grid_1d, groups_of_64, Film};
use crate::error::Result;
use crate::gpu::{Binding, Gpu, PipelineKey, Program, Tensor};

/// `y = LN(x [+ residual]) · g + b` over rows of `dim` values.
pub struct LayerNorm {
    name: String,
    dim: usize,
    eps: f32,
    gamma: Tensor,
    beta: Tensor,
}

impl LayerNorm {
    /// Upload the affine parameters (`weight`, `bias`, each `[dim]`).
    pub fn new(
        gpu: &Gpu,
        name: &str,
        weight: &[f32],
        bias: &[f32],
        dim: usize,
        eps: f32,
    ) -> Result<Self> {
        expect_len(name, "weight", weight.len(), &[dim])?;
        expect_len(name, "bias", bias.len(), &[dim])?;
        Ok(LayerNorm {
            name: name.into(),
            dim,
            eps,
            gamma: Tensor::from_f32(gpu, &format!("{name}.weight"), &[dim], weight)?,
            beta: Tensor::from_f32(gpu, &format!("{name}.bias"), &[dim], bias)?,
        })
    }

    /// Record `y = LN(x + residual)` (or `LN(x)` without a residual) over `rows` rows.
    pub fn record(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        x: &Tensor,
        residual: Option<&Tensor>,
        y: &Tensor,
        rows: usize,
    ) -> Result<()> {
        self.record_film(gpu, program, x, residual, None, y, rows)
    }

    /// Record `y = FiLM(LN(x + residual))`: with `film`, y ← y · (1 + γ) + β after the norm
    /// (it needs the residual).
    #[allow(clippy::too_many_arguments)]
    pub fn record_film(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        x: &Tensor,
        residual: Option<&Tensor>,
        film: Option<Film<'_>>,
        y: &Tensor,
        rows: usize,
    ) -> Result<()> {
        let n = rows * self.dim;
        expect_numel(&self.name, "input", x, n)?;
        expect_numel(&self.name, "output", y, n)?;
        expect_distinct(&self.name, y, &[x])?;
        if let Some(r) = residual {
            expect_numel(&self.name, "residual", r, n)?;
            expect_distinct(&self.name, y, &[r])?;
        }
        let entry = if residual.is_some() {
            "add_layer_norm"
        } else {
            "layer_norm"
        };
        let mut key = PipelineKey::new("layer_norm", entry)
            .with("ROWS", rows as u32)
            .with("D", self.dim as u32)
            .with("EPS", self.eps);
        let mut bindings = vec![
            Binding::Tensor(x),
            Binding::Tensor(&self.gamma),
            Binding::Tensor(&self.beta),
            Binding::Tensor(y),
        ];
        if let Some(r) = residual {
            bindings.push(Binding::Tensor(r));
            let gb = match film {
                Some(f) => {
                    let gb_rows = f.check(&self.name, rows, self.dim)?;
                    expect_distinct(&self.name, y, &[f.gamma_beta])?;
                    key = key
                        .with("HAS_FILM", true)
                        .with("FILM_T", f.rows_per_sample as u32)
                        .with("FILM_ROWS", gb_rows as u32);
                    f.gamma_beta
                }
                None => &self.gamma,
            };
            bindings.push(Binding::Tensor(gb));
        } else if film.is_some() {
            return Err(crate::Error::shape(
                &self.name,
                "FiLM is fused only into the norm with a residual",
            ));
        }
        program.dispatch(
            gpu,
            self.name.clone(),
            key,
            &bindings,
            grid_1d(groups_of_64(rows)),
        )
    }
}
