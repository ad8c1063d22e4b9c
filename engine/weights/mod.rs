//! Weights files: safetensors with every tensor under its SPEC §8 name and the configuration in
//! the metadata. Loading validates everything — format, configuration, and each tensor's name,
//! dtype and shape against the configuration — and reports every problem at once.

pub mod config;
pub mod manifest;

use std::collections::BTreeMap;
use std::path::Path;

use safetensors::{Dtype, SafeTensors};

pub use config::{Config, MotionConfig, PolicyConfig, TransformerConfig};
pub use manifest::{Affine, Manifest, TensorSpec};

use crate::error::{Error, Result};

/// The `format` metadata value of engine files.
pub const FORMAT: &str = "humanflow";

/// A host-side tensor read from a file.
#[derive(Debug, Clone)]
pub struct HostTensor {
    /// Shape.
    pub shape: Vec<usize>,
    /// Values.
    pub data: Vec<f32>,
}

/// A validated weights file in host memory.
#[derive(Debug, Clone)]
pub struct Weights {
    file: String,
    config: Config,
    manifest: Manifest,
    tensors: BTreeMap<String, HostTensor>,
    metadata: BTreeMap<String, String>,
}

/// A file's name and bytes; gzip-compressed files (`.safetensors.gz`) are decompressed.
pub(crate) fn read_file(path: &Path) -> Result<(String, Vec<u8>)> {
    let file = path.display().to_string();
    let io = |source| Error::Io {
        file: file.clone(),
        source,
    };
    let bytes = crate::io::read_file(path).map_err(|m| io(std::io::Error::other(m)))?;
    Ok((file, bytes))
}

/// Little-endian f32 values of a tensor's bytes.
pub(crate) fn f32_values(bytes: &[u8]) -> Vec<f32> {
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

impl Weights {
    /// Read and validate a weights file (`.safetensors`, or the same gzip-compressed).
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let (file, bytes) = read_file(path.as_ref())?;
        Self::from_bytes(&file, &bytes)
    }

    /// Validate the bytes of a weights file; `file` names it in errors.
    pub fn from_bytes(file: &str, bytes: &[u8]) -> Result<Self> {
        let fail = |problems: Vec<String>| Error::Weights {
            file: file.into(),
            problems,
        };
        let (_, meta) = SafeTensors::read_metadata(bytes)
            .map_err(|e| fail(vec![format!("not a safetensors file: {e}")]))?;
        let st = SafeTensors::deserialize(bytes)
            .map_err(|e| fail(vec![format!("not a safetensors file: {e}")]))?;
        let meta = meta.metadata().clone().unwrap_or_default();
        let mut problems = Vec::new();
        match meta.get("format").map(String::as_str) {
            Some(FORMAT) => {}
            Some(other) => {
                problems.push(format!("metadata format is {other:?}, expected {FORMAT:?}"))
            }
            None => problems.push(format!(
                "no `format` metadata (expected {FORMAT:?}; was it written by tools/export.py?)"
            )),
        }
        let version = config::FORMAT_VERSION.to_string();
        match meta.get("format_version") {
            Some(v) if *v == version => {}
            Some(v) => problems.push(format!("format_version {v}, this engine reads {version}")),
            None => problems.push("no `format_version` metadata".into()),
        }
        let config: Option<Config> = match meta.get("config") {
            None => {
                problems.push("no `config` metadata".into());
                None
            }
            Some(json) => match serde_json::from_str(json) {
                Ok(c) => Some(c),
                Err(e) => {
                    problems.push(format!("config metadata does not parse: {e}"));
                    None
                }
            },
        };
        let mut tensors = BTreeMap::new();
        let mut manifest = None;
        if let Some(cfg) = &config {
            problems.extend(cfg.problems());
            // Sizes out of bounds would make the tensor list itself unbounded.
            if cfg.within_limits() {
                manifest = Some(cfg.manifest());
            }
            let expected: Vec<(String, Vec<usize>)> = manifest
                .iter()
                .flat_map(|m| m.tensors())
                .map(|t| (t.name.clone(), t.shape.clone()))
                .collect();
            let names: std::collections::HashSet<&str> =
                expected.iter().map(|(n, _)| n.as_str()).collect();
            for (name, shape) in &expected {
                match st.tensor(name) {
                    Err(_) => problems.push(format!("missing tensor {name} {shape:?}")),
                    Ok(view) => {
                        let mut ok = true;
                        if !matches!(view.dtype(), Dtype::F32 | Dtype::F16) {
                            problems.push(format!(
                                "{name} has dtype {:?}, expected F32 (or F16 storage)",
                                view.dtype()
                            ));
                            ok = false;
                        }
                        if view.shape() != shape.as_slice() {
                            problems.push(format!(
                                "shape mismatch for {name}: expected {shape:?}, got {:?}",
                                view.shape()
                            ));
                            ok = false;
                        }
                        if ok {
                            // F16 storage halves the file; the engine computes in f32.
                            let data = if view.dtype() == Dtype::F16 {
                                view.data()
                                    .chunks_exact(2)
                                    .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
                                    .collect()
                            } else {
                                f32_values(view.data())
                            };
                            if let Some(i) = data.iter().position(|v| !v.is_finite()) {
                                problems.push(format!(
                                    "{name} holds a non-finite value ({}) at flat index {i}",
                                    data[i]
                                ));
                            }
                            tensors.insert(
                                name.clone(),
                                HostTensor {
                                    shape: shape.clone(),
                                    data,
                                },
                            );
                        }
                    }
                }
            }
            let mut unexpected: Vec<String> = st
                .names()
                .into_iter()
                .filter(|n| !names.contains(*n))
                .map(|n| n.to_string())
                .collect();
            unexpected.sort();
            for n in unexpected {
                problems.push(format!("unexpected tensor {n}"));
            }
        }
        if !problems.is_empty() {
            return Err(fail(problems));
        }
        Ok(Weights {
            file: file.into(),
            config: config.expect("config parsed"),
            manifest: manifest.expect("a config within limits"),
            tensors,
            metadata: meta.into_iter().collect(),
        })
    }

    /// A metadata entry of the file (`format`, `config`, `training`, …).
    pub fn metadata(&self, key: &str) -> Option<&str> {
        self.metadata.get(key).map(String::as_str)
    }

    /// The training record the exporter wrote (`training` metadata, JSON: steps, wall-clock,
    /// data); `None` for files without one, such as the random test fixtures.
    pub fn training(&self) -> Option<&str> {
        self.metadata("training")
    }

    /// The file's name.
    pub fn file(&self) -> &str {
        &self.file
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The tensors the file holds, by part ([`Config::manifest`], built once when it was read).
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// A tensor's values (validated at load, so a missing name is a bug of the caller).
    pub fn get(&self, name: &str) -> Result<&[f32]> {
        self.tensors
            .get(name)
            .map(|t| t.data.as_slice())
            .ok_or_else(|| Error::Weights {
                file: self.file.clone(),
                problems: vec![format!("no tensor {name}")],
            })
    }

    /// A tensor with its shape.
    pub fn tensor(&self, name: &str) -> Option<&HostTensor> {
        self.tensors.get(name)
    }

    /// Number of tensors.
    pub fn len(&self) -> usize {
        self.tensors.len()
    }

    /// Whether the file holds no tensor.
    pub fn is_empty(&self) -> bool {
        self.tensors.is_empty()
    }
}
