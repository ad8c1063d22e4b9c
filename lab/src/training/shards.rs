//! Samples to safetensors shards: one file per group of clips, written under a temporary name
//! and renamed when complete, so that an interrupted run resumes by skipping finished files.

use std::collections::HashMap;
use std::path::Path;

use safetensors::tensor::TensorView;
use safetensors::Dtype;

use super::Sample;
use humanflow::motion::skeleton::J;
use humanflow::motion::window::WINDOW;

/// A named tensor to write: dtype, shape and little-endian bytes.
pub struct OutTensor {
    /// Name in the file.
    pub name: String,
    /// Element type.
    pub dtype: Dtype,
    /// Shape.
    pub shape: Vec<usize>,
    /// Little-endian bytes.
    pub bytes: Vec<u8>,
}

impl OutTensor {
    /// A float32 tensor.
    pub fn f32(name: &str, shape: Vec<usize>, v: &[f32]) -> Self {
        Self::of(
            name,
            Dtype::F32,
            shape,
            v.iter().flat_map(|x| x.to_le_bytes()).collect(),
        )
    }
    /// An int32 tensor.
    pub fn i32(name: &str, shape: Vec<usize>, v: &[i32]) -> Self {
        Self::of(
            name,
            Dtype::I32,
            shape,
            v.iter().flat_map(|x| x.to_le_bytes()).collect(),
        )
    }
    /// An int64 tensor.
    pub fn i64(name: &str, shape: Vec<usize>, v: &[i64]) -> Self {
        Self::of(
            name,
            Dtype::I64,
            shape,
            v.iter().flat_map(|x| x.to_le_bytes()).collect(),
        )
    }
    /// An int8 tensor.
    pub fn i8(name: &str, shape: Vec<usize>, v: &[i8]) -> Self {
        Self::of(name, Dtype::I8, shape, v.iter().map(|&x| x as u8).collect())
    }
    fn of(name: &str, dtype: Dtype, shape: Vec<usize>, bytes: Vec<u8>) -> Self {
        OutTensor {
            name: name.into(),
            dtype,
            shape,
            bytes,
        }
    }
}

/// Write tensors and metadata to `path` atomically (a `.partial` file renamed at the end).
pub fn write_atomic(
    path: &Path,
    tensors: &[OutTensor],
    metadata: HashMap<String, String>,
) -> crate::Result<()> {
    let write = |file: &Path, problem: String| crate::Error::Write {
        file: file.display().to_string(),
        problem,
    };
    let views = tensors
        .iter()
        .map(|t| {
            TensorView::new(t.dtype, t.shape.clone(), &t.bytes)
                .map(|v| (t.name.clone(), v))
                .map_err(|e| write(path, format!("tensor {}: {e}", t.name)))
        })
        .collect::<crate::Result<Vec<_>>>()?;
    let tmp = path.with_extension("partial");
    safetensors::serialize_to_file(views, Some(metadata), &tmp)
        .map_err(|e| write(&tmp, e.to_string()))?;
    std::fs::rename(&tmp, path).map_err(|source| crate::Error::Io {
        file: path.display().to_string(),
        source,
    })
}

/// The tensors of a shard of training samples:
/// `target` `[N, 48, 66]`, `observation` `[N, 48, 88]`, `grid` i8 `[N, X, Y, Z]`, `t_obs` i32
/// `[N]`, `strength`, `noise`, `clearance` `[N]`, `window` i32 `[N, 3]` (clip, start frame,
/// variant).
pub fn sample_tensors(samples: &[Sample], grid: [usize; 3]) -> Vec<OutTensor> {
    let n = samples.len();
    let cat = |f: &dyn Fn(&Sample) -> &[f32]| {
        samples
            .iter()
            .flat_map(|s| f(s).iter().copied())
            .collect::<Vec<f32>>()
    };
    let grids: Vec<i8> = samples
        .iter()
        .flat_map(|s| s.grid.iter().copied())
        .collect();
    let scalar = |f: &dyn Fn(&Sample) -> f32| samples.iter().map(f).collect::<Vec<f32>>();
    let window: Vec<i32> = samples
        .iter()
        .flat_map(|s| [s.clip as i32, s.start as i32, s.variant as i32])
        .collect();
    vec![
        OutTensor::f32("target", vec![n, WINDOW, 3 * J], &cat(&|s| &s.target)),
        OutTensor::f32(
            "observation",
            vec![n, WINDOW, 4 * J],
            &cat(&|s| &s.observation),
        ),
        OutTensor::i8("grid", vec![n, grid[0], grid[1], grid[2]], &grids),
        OutTensor::i32(
            "t_obs",
            vec![n],
            &samples.iter().map(|s| s.t_obs as i32).collect::<Vec<_>>(),
        ),
        OutTensor::f32("strength", vec![n], &scalar(&|s| s.strength)),
        OutTensor::f32("noise", vec![n], &scalar(&|s| s.noise)),
        OutTensor::f32("clearance", vec![n], &scalar(&|s| s.clearance.min(1e6))),
        OutTensor::i32("window", vec![n, 3], &window),
    ]
}
