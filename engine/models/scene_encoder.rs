//! The scene encoder E_S (SPEC §2): Conv3d + ReLU layers over the human-centric occupancy grid,
//! global average pooling, a linear projection to z_S.

use crate::error::Result;
use crate::gpu::{Gpu, Program, Tensor};
use crate::models::load;
use crate::ops::{conv3d::Conv3d, linear::Linear, pool, Activation};
use crate::weights::config::SceneConfig;
use crate::weights::manifest::SceneSpec;
use crate::weights::Weights;

/// E_S.
pub struct SceneEncoder {
    grid: [usize; 3],
    convs: Vec<Conv3d>,
    fc: Linear,
    out_features: usize,
}

impl SceneEncoder {
    /// Load E_S (`spec`).
    pub fn load(gpu: &Gpu, w: &Weights, spec: &SceneSpec, cfg: &SceneConfig) -> Result<Self> {
        Ok(SceneEncoder {
            grid: cfg.grid,
            convs: spec
                .convs
                .iter()
                .map(|c| load::conv3d(gpu, w, c, Activation::Relu))
                .collect::<Result<_>>()?,
            fc: load::linear(gpu, w, &spec.fc, Activation::None)?,
            out_features: cfg.out_features,
        })
    }

    /// The grid's voxels along x, y, z.
    pub fn grid(&self) -> [usize; 3] {
        self.grid
    }

    /// Record `z_S = E_S(grid)` for grids `[batch, X, Y, Z]` (PyTorch's `[batch, 1, X, Y, Z]`);
    /// returns z_S `[batch, out_features]`.
    pub fn record(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        grid: &Tensor,
        batch: usize,
    ) -> Result<Tensor> {
        let voxels: usize = self.grid.iter().product();
        let mut h = grid.clone();
        for conv in &self.convs {
            let out = Tensor::scratch(
                gpu,
                "scene_encoder.conv",
                &[batch, voxels, conv.out_channels()],
            );
            conv.record(gpu, program, &h, &out, batch, self.grid)?;
            h = out;
        }
        let c = self.convs.last().map_or(1, |c| c.out_channels());
        let scratch = Tensor::scratch(
            gpu,
            "scene_encoder.pool.scratch",
            &[pool::scratch_len(batch, voxels, c)],
        );
        let pooled = Tensor::scratch(gpu, "scene_encoder.pool", &[batch, c]);
        pool::record_global_average(
            gpu,
            program,
            "scene_encoder.pool",
            &h,
            &scratch,
            &pooled,
            batch,
            voxels,
            c,
        )?;
        let z = Tensor::scratch(gpu, "scene_encoder.z", &[batch, self.out_features]);
        self.fc.record(gpu, program, &pooled, &z, batch)?;
        Ok(z)
    }
}
