//! Headless adapter and device creation.
//!
//! The adapter is chosen by wgpu's standard variables: `WGPU_BACKEND` (e.g. `vulkan`, `gl`),
//! `WGPU_POWER_PREF` (`low`/`high`) through wgpu's own parsers, and `WGPU_ADAPTER_NAME` (a
//! case-insensitive substring of the adapter name). wgpu's `initialize_adapter_from_env` panics
//! when the name matches nothing, so the name filter is applied here to return a typed error that
//! lists what was found instead. When no hardware adapter is available the software (fallback)
//! adapter is taken, e.g. Mesa's lavapipe.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use crate::error::{Error, Result};
use crate::gpu::pipelines::{PipelineCache, PipelineKey};

/// How to pick the adapter. [`GpuOptions::from_env`] reads the standard wgpu variables.
#[derive(Debug, Clone)]
pub struct GpuOptions {
    /// Backends to enumerate.
    pub backends: wgpu::Backends,
    /// Power preference handed to wgpu.
    pub power_preference: wgpu::PowerPreference,
    /// Case-insensitive substring the adapter name must contain.
    pub adapter_name: Option<String>,
    /// Ask for timestamp queries when the adapter has them (for benchmarks and stage timing).
    pub timestamps: bool,
    /// When the linear layers keep their weights as f16 on the GPU (adapters with shader-f16).
    pub f16_weights: F16Weights,
}

/// When linear layers store their weights as f16 on the GPU (half the memory and bandwidth;
/// products and sums stay f32). Needs the adapter's shader-f16 feature; without it every layer
/// is f32 whatever this says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum F16Weights {
    /// Always f32.
    Never,
    /// Where every weight of the layer is exactly an f16 value (an f16 engine file): lossless,
    /// the same results as f32 storage. The default.
    Exact,
    /// Every layer, rounding f32 weights to f16 (lossy; `tests/f16.rs` states the error).
    Always,
}

impl F16Weights {
    /// From `HUMANFLOW_F16_WEIGHTS` (`never`, `exact`, `always`); unset or unknown is `Exact`.
    pub fn from_env() -> Self {
        match std::env::var("HUMANFLOW_F16_WEIGHTS").as_deref() {
            Ok("never") => F16Weights::Never,
            Ok("always") => F16Weights::Always,
            _ => F16Weights::Exact,
        }
    }
}

impl GpuOptions {
    /// Options from `WGPU_BACKEND`, `WGPU_POWER_PREF` and `WGPU_ADAPTER_NAME`.
    pub fn from_env() -> Self {
        GpuOptions {
            backends: wgpu::Backends::from_env().unwrap_or(wgpu::Backends::all()),
            power_preference: wgpu::PowerPreference::from_env().unwrap_or_default(),
            adapter_name: std::env::var("WGPU_ADAPTER_NAME")
                .ok()
                .filter(|s| !s.is_empty()),
            timestamps: true,
            f16_weights: F16Weights::from_env(),
        }
    }
}

impl Default for GpuOptions {
    fn default() -> Self {
        Self::from_env()
    }
}

/// What `humanflow info` prints: the adapter and the limits that matter for the kernels.
#[derive(Debug, Clone)]
pub struct AdapterReport {
    /// wgpu's adapter info (name, backend, driver, device type).
    pub info: wgpu::AdapterInfo,
    /// Limits of the created device.
    pub limits: wgpu::Limits,
    /// Whether timestamp queries are enabled (at pass boundaries).
    pub timestamps: bool,
    /// Whether timestamps can be written between dispatches inside one pass.
    pub timestamps_inside_passes: bool,
    /// Nanoseconds per timestamp tick.
    pub timestamp_period_ns: f32,
    /// Whether subgroup operations are enabled.
    pub subgroups: bool,
    /// Whether f16 shader types are enabled (shader-f16), for f16 weight storage.
    pub shader_f16: bool,
    /// When linear layers store f16 weights (only where `shader_f16`).
    pub f16_weights: F16Weights,
}

impl std::fmt::Display for AdapterReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let i = &self.info;
        let l = &self.limits;
        writeln!(f, "adapter      {}", i.name)?;
        writeln!(f, "backend      {:?}", i.backend)?;
        writeln!(f, "device type  {:?}", i.device_type)?;
        writeln!(f, "driver       {} {}", i.driver, i.driver_info)?;
        writeln!(f, "vendor/dev   {:#06x}/{:#06x}", i.vendor, i.device)?;
        writeln!(
            f,
            "timestamps   {} (inside passes: {}, period {} ns)",
            self.timestamps, self.timestamps_inside_passes, self.timestamp_period_ns
        )?;
        writeln!(f, "subgroups    {}", self.subgroups)?;
        writeln!(
            f,
            "shader-f16   {} (f16 weights: {:?})",
            self.shader_f16, self.f16_weights
        )?;
        writeln!(
            f,
            "max storage buffer binding  {} MiB",
            l.max_storage_buffer_binding_size / (1 << 20)
        )?;
        writeln!(
            f,
            "max buffer size             {} MiB",
            l.max_buffer_size / (1 << 20)
        )?;
        writeln!(
            f,
            "max storage buffers/stage   {}",
            l.max_storage_buffers_per_shader_stage
        )?;
        writeln!(
            f,
            "max workgroup size          {}×{}×{} ({} invocations)",
            l.max_compute_workgroup_size_x,
            l.max_compute_workgroup_size_y,
            l.max_compute_workgroup_size_z,
            l.max_compute_invocations_per_workgroup
        )?;
        writeln!(
            f,
            "max workgroups per dim      {}",
            l.max_compute_workgroups_per_dimension
        )?;
        write!(
            f,
            "workgroup storage           {} KiB",
            l.max_compute_workgroup_storage_size / 1024
        )
    }
}

/// A device, its queue, and the caches every op shares. Cheap to share by reference.
pub struct Gpu {
    /// The wgpu device.
    pub device: wgpu::Device,
    /// The wgpu queue.
    pub queue: wgpu::Queue,
    report: AdapterReport,
    modules: Mutex<HashMap<&'static str, Arc<wgpu::ShaderModule>>>,
    pipelines: PipelineCache,
    /// wgpu errors raised outside an error scope (the default handler would panic), and
    /// tensors refused for the adapter's limits: drained into an [`Error::Gpu`] by
    /// [`Gpu::check_errors`] (every program run and plan does).
    errors: Arc<Mutex<Vec<String>>>,
}

fn describe(a: &wgpu::Adapter) -> String {
    let i = a.get_info();
    format!("{} ({:?}, {:?})", i.name, i.backend, i.device_type)
}

impl Gpu {
    /// Create a headless device with options from the environment.
    pub fn new() -> Result<Self> {
        Self::with_options(&GpuOptions::from_env())
    }

    /// Create a headless device.
    pub fn with_options(opts: &GpuOptions) -> Result<Self> {
        pollster::block_on(Self::create(opts))
    }

    async fn create(opts: &GpuOptions) -> Result<Self> {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
        desc.backends = opts.backends;
        let instance = wgpu::Instance::new(desc);
        let adapters = instance.enumerate_adapters(opts.backends).await;
        let found = if adapters.is_empty() {
            "none".to_string()
        } else {
            adapters.iter().map(describe).collect::<Vec<_>>().join("; ")
        };
        let wanted = format!(
            "backends {:?}, power {:?}, name {}",
            opts.backends,
            opts.power_preference,
            opts.adapter_name
                .as_deref()
                .map(|n| format!("containing {n:?}"))
                .unwrap_or_else(|| "any".into())
        );
        let adapter = if let Some(name) = &opts.adapter_name {
            let needle = name.to_lowercase();
            adapters
                .into_iter()
                .find(|a| a.get_info().name.to_lowercase().contains(&needle))
        } else {
            let preferred = instance
                .request_adapter(&wgpu::RequestAdapterOptions {
                    power_preference: opts.power_preference,
                    force_fallback_adapter: false,
                    compatible_surface: None,
                    apply_limit_buckets: false,
                })
                .await
                .ok();
            match preferred {
                Some(a) => Some(a),
                None => instance
                    .request_adapter(&wgpu::RequestAdapterOptions {
                        power_preference: opts.power_preference,
                        force_fallback_adapter: true,
                        compatible_surface: None,
                        apply_limit_buckets: false,
                    })
                    .await
                    .ok(),
            }
        };
        let adapter = adapter.ok_or(Error::NoAdapter { wanted, found })?;
        let info = adapter.get_info();
        let have = adapter.features();
        let mut features = wgpu::Features::empty();
        if opts.timestamps && have.contains(wgpu::Features::TIMESTAMP_QUERY) {
            features |= wgpu::Features::TIMESTAMP_QUERY;
            if have.contains(
                wgpu::Features::TIMESTAMP_QUERY_INSIDE_PASSES
                    | wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS,
            ) {
                features |= wgpu::Features::TIMESTAMP_QUERY_INSIDE_PASSES
                    | wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS;
            }
        }
        // Subgroup operations serve the linear kernel's subgroup variant where the adapter has them.
        if have.contains(wgpu::Features::SUBGROUP) {
            features |= wgpu::Features::SUBGROUP;
        }
        // f16 types serve f16 weight storage in the linear kernels.
        if opts.f16_weights != F16Weights::Never && have.contains(wgpu::Features::SHADER_F16) {
            features |= wgpu::Features::SHADER_F16;
        }
        // Ask for the adapter's own limits: weights of the larger configs need big bindings.
        let limits = adapter.limits();
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("humanflow"),
                required_features: features,
                required_limits: limits.clone(),
                experimental_features: wgpu::ExperimentalFeatures::disabled(),
                memory_hints: wgpu::MemoryHints::Performance,
                trace: wgpu::Trace::Off,
            })
            .await
            .map_err(|source| Error::Device {
                adapter: info.name.clone(),
                source,
            })?;
        let report = AdapterReport {
            info,
            limits: device.limits(),
            timestamps: features.contains(wgpu::Features::TIMESTAMP_QUERY),
            timestamps_inside_passes: features
                .contains(wgpu::Features::TIMESTAMP_QUERY_INSIDE_PASSES),
            timestamp_period_ns: queue.get_timestamp_period(),
            subgroups: features.contains(wgpu::Features::SUBGROUP),
            shader_f16: features.contains(wgpu::Features::SHADER_F16),
            f16_weights: opts.f16_weights,
        };
        let errors = Arc::new(Mutex::new(Vec::new()));
        let sink = errors.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut v) = sink.lock() {
                v.push(e.to_string());
            }
        }));
        Ok(Gpu {
            device,
            queue,
            report,
            modules: Mutex::new(HashMap::new()),
            pipelines: PipelineCache::default(),
            errors,
        })
    }

    /// The adapter and limits.
    pub fn report(&self) -> &AdapterReport {
        &self.report
    }

    /// Adapter name.
    pub fn adapter_name(&self) -> &str {
        &self.report.info.name
    }

    /// Whether this is a CPU (software) adapter such as lavapipe.
    pub fn is_software(&self) -> bool {
        self.report.info.device_type == wgpu::DeviceType::Cpu
    }

    /// The compiled module of a shader in [`crate::shaders`], compiled once.
    pub fn module(&self, name: &'static str) -> Arc<wgpu::ShaderModule> {
        let mut modules = self.modules.lock().expect("shader cache poisoned");
        modules
            .entry(name)
            .or_insert_with(|| {
                let source = crate::shaders::source(name)
                    .unwrap_or_else(|| panic!("shader {name} is not in the shader registry"));
                Arc::new(
                    self.device
                        .create_shader_module(wgpu::ShaderModuleDescriptor {
                            label: Some(name),
                            source: wgpu::ShaderSource::Wgsl(source.into()),
                        }),
                )
            })
            .clone()
    }

    /// A compute pipeline for `key`, created on first use and cached.
    pub fn pipeline(&self, key: PipelineKey) -> Arc<wgpu::ComputePipeline> {
        self.pipelines.get_or_create(self, key)
    }

    /// Whether a linear layer with these (vec4-packed) weights stores them as f16: the adapter
    /// has shader-f16 and [`F16Weights`] allows it for these values.
    pub fn f16_weights_for(&self, weights: &[f32]) -> bool {
        let r = &self.report;
        r.shader_f16
            && match r.f16_weights {
                F16Weights::Never => false,
                F16Weights::Always => weights.iter().all(|v| half::f16::from_f32(*v).is_finite()),
                F16Weights::Exact => weights
                    .iter()
                    .all(|&v| half::f16::from_f32(v).to_f32() == v),
            }
    }

    /// The specialised pipelines created so far, per shader (each one is a compile on the
    /// adapter's first dispatch of it).
    pub fn pipeline_counts(&self) -> Vec<(&'static str, usize)> {
        self.pipelines.counts()
    }

    /// The most bytes one tensor may hold on this adapter: its buffer and its storage binding
    /// limits, whichever is lower.
    pub fn max_tensor_bytes(&self) -> u64 {
        let l = &self.report.limits;
        l.max_buffer_size.min(l.max_storage_buffer_binding_size)
    }

    /// Record a problem found while creating GPU objects (reported by the next
    /// [`Gpu::check_errors`]).
    pub(crate) fn record_error(&self, message: String) {
        if let Ok(mut v) = self.errors.lock() {
            v.push(message);
        }
    }

    /// Every wgpu error raised since the last check (outside an error scope), and every tensor
    /// refused for the adapter's limits, as one [`Error::Gpu`] naming `during`; Ok when none.
    pub fn check_errors(&self, during: &str) -> Result<()> {
        let found: Vec<String> = match self.errors.lock() {
            Ok(mut v) => std::mem::take(&mut *v),
            Err(_) => vec!["the GPU error log is poisoned".into()],
        };
        if found.is_empty() {
            return Ok(());
        }
        Err(Error::Gpu {
            during: during.into(),
            message: found.join("; "),
        })
    }

    pub fn wait(&self) -> Result<()> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| Error::Gpu {
                during: "wait".into(),
                message: e.to_string(),
            })
    }
}
