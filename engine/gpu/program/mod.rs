//! A program: a flat list of prepared dispatches (pipeline + bindings + grid), recorded into
//! one compute pass and submitted at once. Models compile their whole forward pass or denoising
//! loop into one program at plan time and run it many times.
//!
//! Memory is planned by lifetime: the intermediates ([`Tensor::scratch`]) of a program are placed
//! when it is finished ([`Program::finish`], or its first run) in shared buffers, each reused by
//! intermediates whose first-to-last dispatches do not overlap; [`Program::scratch`] reports
//! what they take.

use std::sync::{Arc, OnceLock};

use wgpu::util::DeviceExt;

use super::{Gpu, PipelineKey, Tensor};
use crate::error::{Error, Result};

mod placement;

use placement::Finished;

enum Bound {
    Tensor(Tensor),
    /// The buffer and the block's length before padding.
    Uniform(wgpu::Buffer, usize),
    Unused,
}

struct Dispatch {
    label: String,
    /// The shader and entry point (for [`Program::layout_problems`]).
    kernel: (&'static str, &'static str),
    pipeline: Arc<wgpu::ComputePipeline>,
    bindings: Vec<Bound>,
    workgroups: [u32; 3],
}

/// What placing a program's intermediates gave.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ScratchReport {
    /// Intermediates placed.
    pub tensors: usize,
    /// Shared buffers they were placed in.
    pub buffers: usize,
    /// Bytes of those buffers.
    pub bytes: u64,
    /// Bytes the intermediates would take with a buffer each.
    pub unshared_bytes: u64,
}

/// A recorded sequence of dispatches.
#[derive(Default)]
pub struct Program {
    dispatches: Vec<Dispatch>,
    finished: OnceLock<std::result::Result<Finished, String>>,
}

/// One dispatch's time from timestamp queries (or host time where the adapter has none).
#[derive(Debug, Clone)]
pub struct DispatchTiming {
    /// The label the op gave the dispatch.
    pub label: String,
    /// Microseconds.
    pub micros: f64,
}

/// Per-dispatch times of one run.
#[derive(Debug, Clone)]
pub struct Timings {
    /// One entry per dispatch, in order.
    pub dispatches: Vec<DispatchTiming>,
    /// `"timestamps in one pass"`, `"timestamps, a pass per dispatch"` or `"host clock"`.
    pub source: &'static str,
}

impl Timings {
    /// Sum of the dispatch times whose label starts with `prefix`.
    pub fn total_with_prefix(&self, prefix: &str) -> f64 {
        self.dispatches
            .iter()
            .filter(|d| d.label.starts_with(prefix))
            .map(|d| d.micros)
            .sum()
    }
}

/// Argument of [`Program::dispatch`]: a tensor bound as storage, or a small uniform block.
#[derive(Clone, Copy)]
pub enum Binding<'a> {
    /// A storage buffer (read-only or read-write, as the shader declares it).
    Tensor(&'a Tensor),
    /// A uniform block, uploaded once when the dispatch is recorded.
    Uniform(&'a [u8]),
    /// A binding number the entry point does not use (entry points of one shader share the
    /// numbering; the layout of each holds only what it uses).
    Unused,
}

impl<'a> From<&'a Tensor> for Binding<'a> {
    fn from(t: &'a Tensor) -> Self {
        Binding::Tensor(t)
    }
}

impl Program {
    /// An empty program.
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of dispatches.
    pub fn len(&self) -> usize {
        self.dispatches.len()
    }

    /// Whether nothing has been recorded.
    pub fn is_empty(&self) -> bool {
        self.dispatches.is_empty()
    }

    /// Labels of the recorded dispatches, in order.
    pub fn labels(&self) -> impl Iterator<Item = &str> {
        self.dispatches.iter().map(|d| d.label.as_str())
    }

    /// Append another program's dispatches; neither may have been finished or run (their
    /// intermediates are placed once, for the whole).
    pub fn extend(&mut self, other: Program) -> Result<()> {
        if self.finished.get().is_some() || other.finished.get().is_some() {
            return Err(Error::shape(
                "program",
                "cannot extend a program that has been finished or run",
            ));
        }
        self.dispatches.extend(other.dispatches);
        Ok(())
    }

    /// Record one dispatch of pipeline `key` over `workgroups`, with `bindings` at
    /// `@group(0) @binding(0..)` in order. Called by the ops, which check shapes first.
    pub fn dispatch(
        &mut self,
        gpu: &Gpu,
        label: impl Into<String>,
        key: PipelineKey,
        bindings: &[Binding<'_>],
        workgroups: [u32; 3],
    ) -> Result<()> {
        let label = label.into();
        let max = gpu.report().limits.max_compute_workgroups_per_dimension;
        if workgroups.iter().any(|&w| w > max) {
            return Err(Error::shape(
                label,
                format!("grid {workgroups:?} exceeds the adapter's {max} workgroups per dimension"),
            ));
        }
        if self.finished.get().is_some() {
            return Err(Error::shape(
                label,
                "the program has already been finished (run); record into a new program",
            ));
        }
        let kernel = (key.shader, key.entry);
        let pipeline = gpu.pipeline(key);
        let bindings = bindings
            .iter()
            .map(|b| match b {
                Binding::Tensor(t) => Bound::Tensor((*t).clone()),
                Binding::Uniform(bytes) => {
                    let mut padded = bytes.to_vec();
                    padded.resize(bytes.len().next_multiple_of(16).max(16), 0);
                    Bound::Uniform(
                        gpu.device
                            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                                label: Some(&label),
                                contents: &padded,
                                usage: wgpu::BufferUsages::UNIFORM,
                            }),
                        bytes.len(),
                    )
                }
                Binding::Unused => Bound::Unused,
            })
            .collect();
        if workgroups.contains(&0) {
            return Ok(());
        }
        self.dispatches.push(Dispatch {
            label,
            kernel,
            pipeline,
            bindings,
            workgroups,
        });
        Ok(())
    }

    /// Every recorded dispatch against its kernel's entry point as naga reads the WGSL
    /// ([`super::reflect::entry_slots`]): each slot the entry point uses gets a binding of its
    /// kind (a tensor for a storage array, a uniform block at least as long as the shader's
    /// struct, a tensor of at least one element), and nothing is bound where it uses none. One
    /// line per problem, naming the dispatch, the kernel and the binding; empty when all agree.
    pub fn layout_problems(&self) -> Vec<String> {
        let mut out = Vec::new();
        for (i, d) in self.dispatches.iter().enumerate() {
            let (shader, entry) = d.kernel;
            let at = format!("dispatch {i} ({}, {shader}::{entry})", d.label);
            let slots = match super::reflect::entry_slots(shader, entry) {
                Ok(s) => s,
                Err(e) => {
                    out.push(format!("{at}: {e}"));
                    continue;
                }
            };
            for (b, slot) in &slots {
                let given = d.bindings.get(*b as usize);
                let problem = match (slot, given) {
                    (_, None) => Some("not given".to_string()),
                    (_, Some(Bound::Unused)) => Some("given as unused".to_string()),
                    (super::reflect::Slot::Uniform { size }, Some(Bound::Uniform(_, len))) => {
                        (*len < *size as usize).then(|| format!("a uniform block of {len} bytes"))
                    }
                    (super::reflect::Slot::Storage { stride, .. }, Some(Bound::Tensor(t))) => {
                        (t.bytes() < u64::from(*stride))
                            .then(|| format!("tensor {} of {} bytes", t.name(), t.bytes()))
                    }
                    (_, Some(Bound::Tensor(t))) => Some(format!("tensor {}", t.name())),
                    (_, Some(Bound::Uniform(_, len))) => {
                        Some(format!("a uniform block of {len} bytes"))
                    }
                };
                if let Some(p) = problem {
                    out.push(format!("{at}: binding {b} wants {slot}, got {p}"));
                }
            }
            for (b, bound) in d.bindings.iter().enumerate() {
                if !matches!(bound, Bound::Unused) && !slots.iter().any(|(s, _)| *s as usize == b) {
                    out.push(format!(
                        "{at}: binding {b} is given but the entry point does not use it"
                    ));
                }
            }
        }
        out
    }

    /// Keep a scratch tensor live to the end of the program and readable afterwards (a plan's
    /// output that a model's record function returned); other tensors are unaffected.
    pub fn keep(&mut self, t: &Tensor) {
        t.set_kept();
    }

    /// Place the intermediates and create the bind groups (done by the first run if not
    /// before); errors name the problem. Idempotent.
    pub fn finish(&self, gpu: &Gpu) -> Result<()> {
        match self.finished.get_or_init(|| self.place(gpu)) {
            Ok(_) => Ok(()),
            Err(e) => Err(Error::Gpu {
                during: "planning memory".into(),
                message: e.clone(),
            }),
        }
    }

    /// What the intermediates take once placed (`None` before [`Program::finish`] or a run).
    pub fn scratch(&self) -> Option<ScratchReport> {
        match self.finished.get() {
            Some(Ok(f)) => Some(f.scratch),
            _ => None,
        }
    }

    fn bind_groups(&self) -> &[wgpu::BindGroup] {
        match self.finished.get() {
            Some(Ok(f)) => &f.bind_groups,
            _ => &[],
        }
    }

    /// Encode every dispatch into one compute pass of `encoder` (after [`Program::finish`]).
    pub fn encode(&self, gpu: &Gpu, encoder: &mut wgpu::CommandEncoder) -> Result<()> {
        self.finish(gpu)?;
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("humanflow program"),
            timestamp_writes: None,
        });
        for (d, bg) in self.dispatches.iter().zip(self.bind_groups()) {
            pass.set_pipeline(&d.pipeline);
            pass.set_bind_group(0, bg, &[]);
            pass.dispatch_workgroups(d.workgroups[0], d.workgroups[1], d.workgroups[2]);
        }
        Ok(())
    }

    /// Submit the program without waiting.
    pub fn submit(&self, gpu: &Gpu) -> Result<()> {
        let mut enc = gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("program"),
            });
        self.encode(gpu, &mut enc)?;
        gpu.queue.submit([enc.finish()]);
        Ok(())
    }

    /// Submit and wait for completion.
    pub fn run(&self, gpu: &Gpu) -> Result<()> {
        self.finish(gpu)?;
        let scope = gpu.device.push_error_scope(wgpu::ErrorFilter::Validation);
        self.submit(gpu)?;
        let err = pollster::block_on(scope.pop());
        gpu.wait()?;
        // Errors raised while the program was recorded (outside this scope) come first.
        gpu.check_errors("planning")?;
        if let Some(e) = err {
            return Err(Error::Gpu {
                during: "program run".into(),
                message: e.to_string(),
            });
        }
        Ok(())
    }

    /// Run once and time every dispatch. Uses timestamps between dispatches inside one pass
    /// where the adapter allows it, else one pass per dispatch with pass timestamps, else the
    /// host clock around a submit+wait per dispatch.
    pub fn run_timed(&self, gpu: &Gpu) -> Result<Timings> {
        self.finish(gpu)?;
        let r = gpu.report();
        let n = self.dispatches.len();
        if n == 0 {
            return Ok(Timings {
                dispatches: vec![],
                source: "host clock",
            });
        }
        if !r.timestamps {
            let mut out = Vec::with_capacity(n);
            for (d, bg) in self.dispatches.iter().zip(self.bind_groups()) {
                let mut enc = gpu.device.create_command_encoder(&Default::default());
                {
                    let mut pass = enc.begin_compute_pass(&Default::default());
                    pass.set_pipeline(&d.pipeline);
                    pass.set_bind_group(0, bg, &[]);
                    pass.dispatch_workgroups(d.workgroups[0], d.workgroups[1], d.workgroups[2]);
                }
                let t0 = std::time::Instant::now();
                gpu.queue.submit([enc.finish()]);
                gpu.wait()?;
                out.push(DispatchTiming {
                    label: d.label.clone(),
                    micros: t0.elapsed().as_secs_f64() * 1e6,
                });
            }
            return Ok(Timings {
                dispatches: out,
                source: "host clock",
            });
        }
        let inside = r.timestamps_inside_passes;
        let count = if inside { n as u32 + 1 } else { 2 * n as u32 };
        let qs = gpu.device.create_query_set(&wgpu::QuerySetDescriptor {
            label: Some("timings"),
            ty: wgpu::QueryType::Timestamp,
            count,
        });
        let bytes = count as u64 * 8;
        let resolve = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("timings resolve"),
            size: bytes,
            usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let read = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("timings read"),
            size: bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = gpu.device.create_command_encoder(&Default::default());
        if inside {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.write_timestamp(&qs, 0);
            for (i, (d, bg)) in self.dispatches.iter().zip(self.bind_groups()).enumerate() {
                pass.set_pipeline(&d.pipeline);
                pass.set_bind_group(0, bg, &[]);
                pass.dispatch_workgroups(d.workgroups[0], d.workgroups[1], d.workgroups[2]);
                pass.write_timestamp(&qs, i as u32 + 1);
            }
        } else {
            for (i, (d, bg)) in self.dispatches.iter().zip(self.bind_groups()).enumerate() {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: None,
                    timestamp_writes: Some(wgpu::ComputePassTimestampWrites {
                        query_set: &qs,
                        beginning_of_pass_write_index: Some(2 * i as u32),
                        end_of_pass_write_index: Some(2 * i as u32 + 1),
                    }),
                });
                pass.set_pipeline(&d.pipeline);
                pass.set_bind_group(0, bg, &[]);
                pass.dispatch_workgroups(d.workgroups[0], d.workgroups[1], d.workgroups[2]);
            }
        }
        enc.resolve_query_set(&qs, 0..count, &resolve, 0);
        enc.copy_buffer_to_buffer(&resolve, 0, &read, 0, bytes);
        gpu.queue.submit([enc.finish()]);
        let slice = read.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        gpu.wait()?;
        rx.recv()
            .map_err(|e| Error::Readback {
                name: "timestamps".into(),
                message: e.to_string(),
            })?
            .map_err(|e| Error::Readback {
                name: "timestamps".into(),
                message: e.to_string(),
            })?;
        let ticks: Vec<u64> = {
            let view = slice.get_mapped_range().map_err(|e| Error::Readback {
                name: "timestamps".into(),
                message: e.to_string(),
            })?;
            bytemuck::cast_slice(&view).to_vec()
        };
        read.unmap();
        let period = r.timestamp_period_ns as f64;
        let dispatches = self
            .dispatches
            .iter()
            .enumerate()
            .map(|(i, d)| {
                let (a, b) = if inside {
                    (ticks[i], ticks[i + 1])
                } else {
                    (ticks[2 * i], ticks[2 * i + 1])
                };
                DispatchTiming {
                    label: d.label.clone(),
                    micros: b.saturating_sub(a) as f64 * period / 1e3,
                }
            })
            .collect();
        Ok(Timings {
            dispatches,
            source: if inside {
                "timestamps in one pass"
            } else {
                "timestamps, a pass per dispatch"
            },
        })
    }
}
