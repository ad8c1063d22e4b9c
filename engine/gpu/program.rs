//! A program: a flat list of prepared dispatches (pipeline + bind group + grid), recorded into
//! one compute pass and submitted at once. Models compile their whole forward pass or denoising
//! loop into one program at plan time and run it many times.

use std::sync::Arc;

use wgpu::util::DeviceExt;

use super::{Gpu, PipelineKey, Tensor};
use crate::error::{Error, Result};

struct Dispatch {
    label: String,
    pipeline: Arc<wgpu::ComputePipeline>,
    bind_group: wgpu::BindGroup,
    workgroups: [u32; 3],
}

/// A recorded sequence of dispatches.
#[derive(Default)]
pub struct Program {
    dispatches: Vec<Dispatch>,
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

    /// Append another program's dispatches.
    pub fn extend(&mut self, other: Program) {
        self.dispatches.extend(other.dispatches);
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
        let pipeline = gpu.pipeline(key);
        let uniforms: Vec<Option<wgpu::Buffer>> = bindings
            .iter()
            .map(|b| match b {
                Binding::Uniform(bytes) => {
                    let mut padded = bytes.to_vec();
                    padded.resize(bytes.len().next_multiple_of(16).max(16), 0);
                    Some(
                        gpu.device
                            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                                label: Some(&label),
                                contents: &padded,
                                usage: wgpu::BufferUsages::UNIFORM,
                            }),
                    )
                }
                Binding::Tensor(_) | Binding::Unused => None,
            })
            .collect();
        let entries: Vec<wgpu::BindGroupEntry> = bindings
            .iter()
            .zip(&uniforms)
            .enumerate()
            .filter_map(|(i, (b, u))| {
                let resource = match b {
                    Binding::Tensor(t) => t.buffer().as_entire_binding(),
                    Binding::Uniform(_) => u.as_ref()?.as_entire_binding(),
                    Binding::Unused => return None,
                };
                Some(wgpu::BindGroupEntry {
                    binding: i as u32,
                    resource,
                })
            })
            .collect();
        let bind_group = gpu.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(&label),
            layout: &pipeline.get_bind_group_layout(0),
            entries: &entries,
        });
        if workgroups.contains(&0) {
            return Ok(());
        }
        self.dispatches.push(Dispatch {
            label,
            pipeline,
            bind_group,
            workgroups,
        });
        Ok(())
    }

    /// Encode every dispatch into one compute pass of `encoder`.
    pub fn encode(&self, encoder: &mut wgpu::CommandEncoder) {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("humanflow program"),
            timestamp_writes: None,
        });
        for d in &self.dispatches {
            pass.set_pipeline(&d.pipeline);
            pass.set_bind_group(0, &d.bind_group, &[]);
            pass.dispatch_workgroups(d.workgroups[0], d.workgroups[1], d.workgroups[2]);
        }
    }

    /// Submit the program without waiting.
    pub fn submit(&self, gpu: &Gpu) {
        let mut enc = gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("program"),
            });
        self.encode(&mut enc);
        gpu.queue.submit([enc.finish()]);
    }

    /// Submit and wait for completion.
    pub fn run(&self, gpu: &Gpu) -> Result<()> {
        let scope = gpu.device.push_error_scope(wgpu::ErrorFilter::Validation);
        self.submit(gpu);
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
            for d in &self.dispatches {
                let mut enc = gpu.device.create_command_encoder(&Default::default());
                {
                    let mut pass = enc.begin_compute_pass(&Default::default());
                    pass.set_pipeline(&d.pipeline);
                    pass.set_bind_group(0, &d.bind_group, &[]);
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
            for (i, d) in self.dispatches.iter().enumerate() {
                pass.set_pipeline(&d.pipeline);
                pass.set_bind_group(0, &d.bind_group, &[]);
                pass.dispatch_workgroups(d.workgroups[0], d.workgroups[1], d.workgroups[2]);
                pass.write_timestamp(&qs, i as u32 + 1);
            }
        } else {
            for (i, d) in self.dispatches.iter().enumerate() {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: None,
                    timestamp_writes: Some(wgpu::ComputePassTimestampWrites {
                        query_set: &qs,
                        beginning_of_pass_write_index: Some(2 * i as u32),
                        end_of_pass_write_index: Some(2 * i as u32 + 1),
                    }),
                });
                pass.set_pipeline(&d.pipeline);
                pass.set_bind_group(0, &d.bind_group, &[]);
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
