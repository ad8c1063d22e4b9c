//! Compute pipelines, created once per (shader, entry point, override constants) and shared.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use super::Gpu;

/// Identifies one specialised pipeline: a shader of the registry, an entry point, and the values
/// of its `override` constants.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct PipelineKey {
    /// Shader name in [`crate::shaders`].
    pub shader: &'static str,
    /// Entry point.
    pub entry: &'static str,
    /// Override constants, by name; values are stored as f64 bits so the key hashes.
    constants: Vec<(&'static str, u64)>,
}

impl PipelineKey {
    /// Key with no override constants.
    pub fn new(shader: &'static str, entry: &'static str) -> Self {
        PipelineKey {
            shader,
            entry,
            constants: Vec::new(),
        }
    }

    /// Set an override constant (integers, floats and booleans are all passed as f64).
    pub fn with(mut self, name: &'static str, value: impl Into<f64>) -> Self {
        let bits = value.into().to_bits();
        match self.constants.iter_mut().find(|(n, _)| *n == name) {
            Some(slot) => slot.1 = bits,
            None => self.constants.push((name, bits)),
        }
        self.constants.sort_by_key(|(n, _)| *n);
        self
    }

    fn constants(&self) -> Vec<(&'static str, f64)> {
        self.constants
            .iter()
            .map(|(n, b)| (*n, f64::from_bits(*b)))
            .collect()
    }
}

#[derive(Default)]
pub(crate) struct PipelineCache {
    map: Mutex<HashMap<PipelineKey, Arc<wgpu::ComputePipeline>>>,
}

impl PipelineCache {
    pub(crate) fn counts(&self) -> Vec<(&'static str, usize)> {
        let map = self.map.lock().expect("pipeline cache poisoned");
        let mut counts: HashMap<&'static str, usize> = HashMap::new();
        for k in map.keys() {
            *counts.entry(k.shader).or_default() += 1;
        }
        let mut v: Vec<_> = counts.into_iter().collect();
        v.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(b.0)));
        v
    }

    pub(crate) fn get_or_create(&self, gpu: &Gpu, key: PipelineKey) -> Arc<wgpu::ComputePipeline> {
        if let Some(p) = self.map.lock().expect("pipeline cache poisoned").get(&key) {
            return p.clone();
        }
        let module = gpu.module(key.shader);
        let constants = key.constants();
        let label = format!("{}::{}", key.shader, key.entry);
        let pipeline = gpu
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(&label),
                layout: None,
                module: &module,
                entry_point: Some(key.entry),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants: &constants,
                    zero_initialize_workgroup_memory: false,
                },
                cache: None,
            });
        let pipeline = Arc::new(pipeline);
        self.map
            .lock()
            .expect("pipeline cache poisoned")
            .entry(key)
            .or_insert(pipeline)
            .clone()
    }
}
