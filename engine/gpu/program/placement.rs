//! Where a program's intermediates live: each scratch tensor's lifetime (its first and last
//! dispatch), shared buffers reused by tensors whose lifetimes do not overlap, and the bind
//! groups of every dispatch once placed.

use std::collections::HashMap;
use std::sync::Arc;

use super::{Bound, Program, ScratchReport};
use crate::gpu::tensor::Storage;
use crate::gpu::{Gpu, Tensor};

/// A placed program: its bind groups, what the placement gave, and the shared buffers.
pub(super) struct Finished {
    pub(super) bind_groups: Vec<wgpu::BindGroup>,
    pub(super) scratch: ScratchReport,
    pub(super) _buffers: Vec<Arc<wgpu::Buffer>>,
}

impl Program {
    pub(super) fn place(&self, gpu: &Gpu) -> std::result::Result<Finished, String> {
        // Lifetime of every scratch storage: first and last dispatch that binds it.
        struct Life<'a> {
            tensor: &'a Tensor,
            bytes: u64,
            first: usize,
            last: usize,
        }
        let mut lives: Vec<Life> = Vec::new();
        let mut index: HashMap<*const Storage, usize> = HashMap::new();
        for (i, d) in self.dispatches.iter().enumerate() {
            for b in &d.bindings {
                let Bound::Tensor(t) = b else { continue };
                let Storage::Scratch(sc) = &**t.storage() else {
                    continue;
                };
                if sc.placed.get().is_some() {
                    return Err(format!(
                        "intermediate {} of dispatch {} ({}) was placed by another program; an intermediate belongs to one program",
                        t.name(),
                        i,
                        d.label
                    ));
                }
                let key = Arc::as_ptr(t.storage());
                let at = *index.entry(key).or_insert_with(|| {
                    lives.push(Life {
                        tensor: t,
                        bytes: sc.bytes,
                        first: i,
                        last: i,
                    });
                    lives.len() - 1
                });
                lives[at].last = i;
                if sc.kept.load(std::sync::atomic::Ordering::Relaxed) {
                    lives[at].last = usize::MAX;
                }
            }
        }
        // Greedy by first use: the smallest free buffer that holds it, else the largest free one
        // (grown), else a new one. A buffer is free once its last tenant's last dispatch is
        // before this tenant's first, so tensors of one dispatch never share.
        struct Slot {
            bytes: u64,
            busy_until: usize,
        }
        let mut slots: Vec<Slot> = Vec::new();
        let mut home = vec![0usize; lives.len()];
        for (k, l) in lives.iter().enumerate() {
            let free = |s: &&Slot| s.busy_until < l.first;
            let fit = slots
                .iter()
                .enumerate()
                .filter(|(_, s)| free(s) && s.bytes >= l.bytes)
                .min_by_key(|(_, s)| s.bytes)
                .map(|(i, _)| i);
            let grow = || {
                slots
                    .iter()
                    .enumerate()
                    .filter(|(_, s)| free(s))
                    .max_by_key(|(_, s)| s.bytes)
                    .map(|(i, _)| i)
            };
            let at = match fit.or_else(grow) {
                Some(i) => i,
                None => {
                    slots.push(Slot {
                        bytes: 0,
                        busy_until: 0,
                    });
                    slots.len() - 1
                }
            };
            slots[at].bytes = slots[at].bytes.max(l.bytes);
            slots[at].busy_until = l.last;
            home[k] = at;
        }
        let buffers: Vec<Arc<wgpu::Buffer>> = slots
            .iter()
            .map(|s| {
                Arc::new(gpu.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("scratch"),
                    size: s.bytes,
                    usage: wgpu::BufferUsages::STORAGE
                        | wgpu::BufferUsages::COPY_SRC
                        | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                }))
            })
            .collect();
        for (l, &h) in lives.iter().zip(&home) {
            if let Storage::Scratch(sc) = &**l.tensor.storage() {
                let _ = sc.placed.set(buffers[h].clone());
            }
        }
        let scratch = ScratchReport {
            tensors: lives.len(),
            buffers: buffers.len(),
            bytes: slots.iter().map(|s| s.bytes).sum(),
            unshared_bytes: lives.iter().map(|l| l.bytes).sum(),
        };
        let bind_groups = self
            .dispatches
            .iter()
            .map(|d| {
                let entries: Vec<wgpu::BindGroupEntry> = d
                    .bindings
                    .iter()
                    .enumerate()
                    .filter_map(|(i, b)| {
                        let resource = match b {
                            Bound::Tensor(t) => match &**t.storage() {
                                Storage::Owned(buf) => buf.as_entire_binding(),
                                Storage::Scratch(sc) => {
                                    wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                                        buffer: sc.placed.get()?,
                                        offset: 0,
                                        size: std::num::NonZeroU64::new(sc.bytes),
                                    })
                                }
                            },
                            Bound::Uniform(u, _) => u.as_entire_binding(),
                            Bound::Unused => return None,
                        };
                        Some(wgpu::BindGroupEntry {
                            binding: i as u32,
                            resource,
                        })
                    })
                    .collect();
                gpu.device.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some(&d.label),
                    layout: &d.pipeline.get_bind_group_layout(0),
                    entries: &entries,
                })
            })
            .collect();
        Ok(Finished {
            bind_groups,
            scratch,
            _buffers: buffers,
        })
    }
}
