//! Tensors: f32 (or u32) data in one GPU storage buffer, with a shape.
//!
//! A tensor either owns its buffer (weights, a plan's inputs and outputs) or is *scratch*: an
//! intermediate of one [`Program`](super::Program), which places it, when it is first run, in a
//! buffer shared with other intermediates whose lifetimes (first to last dispatch that binds
//! them) do not overlap. A scratch tensor can be read back only where its program keeps it
//! ([`Program::keep`](super::Program::keep)): otherwise its buffer holds whatever used it last.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};

use wgpu::util::DeviceExt;

use super::Gpu;
use crate::error::{Error, Result};

/// A dense row-major tensor living in a GPU storage buffer.
///
/// Cloning shares the buffer. The element type is 32-bit (f32 for activations and weights,
/// u32 for indices); the engine only reads it back as f32 or u32 as asked.
#[derive(Clone, Debug)]
pub struct Tensor {
    storage: Arc<Storage>,
    shape: Vec<usize>,
    name: Arc<str>,
}

#[derive(Debug)]
pub(crate) enum Storage {
    Owned(wgpu::Buffer),
    Scratch(Scratch),
}

#[derive(Debug)]
pub(crate) struct Scratch {
    /// Bytes it binds (a multiple of 16, at least 16).
    pub(crate) bytes: u64,
    /// Live to the end of its program and after (readable on the host).
    pub(crate) kept: AtomicBool,
    /// The shared buffer its program placed it in.
    pub(crate) placed: OnceLock<Arc<wgpu::Buffer>>,
}

fn numel(shape: &[usize]) -> usize {
    // Saturating: an overflowing shape is refused by `Tensor::fits` before it is used.
    crate::io::checked_product(shape).unwrap_or(usize::MAX)
}

const USAGE: wgpu::BufferUsages = wgpu::BufferUsages::STORAGE
    .union(wgpu::BufferUsages::COPY_SRC)
    .union(wgpu::BufferUsages::COPY_DST);

impl Tensor {
    /// Upload `data` as a tensor of `shape`.
    pub fn from_f32(gpu: &Gpu, name: &str, shape: &[usize], data: &[f32]) -> Result<Self> {
        Self::check_len(name, shape, data.len())?;
        check_finite(name, data)?;
        Ok(Self::from_bytes(
            gpu,
            name,
            shape,
            bytemuck::cast_slice(data),
        ))
    }

    /// Upload u32 `data` (indices such as timesteps) as a tensor of `shape`.
    pub fn from_u32(gpu: &Gpu, name: &str, shape: &[usize], data: &[u32]) -> Result<Self> {
        Self::check_len(name, shape, data.len())?;
        Ok(Self::from_bytes(
            gpu,
            name,
            shape,
            bytemuck::cast_slice(data),
        ))
    }

    fn check_len(name: &str, shape: &[usize], got: usize) -> Result<()> {
        if numel(shape) != got {
            return Err(Error::DataLength {
                name: name.into(),
                shape: shape.to_vec(),
                expected: numel(shape),
                got,
            });
        }
        Ok(())
    }

    /// Whether a tensor of `bytes` fits the adapter's buffer and binding limits; when not, the
    /// problem is recorded on `gpu` (the plan or run reports it) and a placeholder is made.
    fn fits(gpu: &Gpu, name: &str, shape: &[usize], bytes: Option<u64>) -> bool {
        let max = gpu.max_tensor_bytes();
        match bytes {
            Some(b) if b <= max => true,
            _ => {
                gpu.record_error(format!(
                    "tensor {name} {shape:?} needs {} bytes, over the adapter's limit of {} per buffer \
                     (max_buffer_size / max_storage_buffer_binding_size): use fewer samples or a smaller batch",
                    bytes.map_or("more than 2^64".to_string(), |b| b.to_string()),
                    max
                ));
                false
            }
        }
    }

    /// A tensor of `shape` on a fresh zeroed buffer of `size` bytes.
    fn with_buffer(gpu: &Gpu, name: &str, shape: &[usize], size: u64) -> Self {
        let buffer = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(name),
            size,
            usage: USAGE,
            mapped_at_creation: false,
        });
        Tensor {
            storage: Arc::new(Storage::Owned(buffer)),
            shape: shape.to_vec(),
            name: name.into(),
        }
    }

    /// A 16-byte stand-in for a tensor refused by [`Tensor::fits`] (the plan reports it).
    fn placeholder(gpu: &Gpu, name: &str, shape: &[usize]) -> Self {
        Self::with_buffer(gpu, name, shape, 16)
    }

    fn from_bytes(gpu: &Gpu, name: &str, shape: &[usize], bytes: &[u8]) -> Self {
        if !Self::fits(gpu, name, shape, Some(bytes.len() as u64)) {
            return Self::placeholder(gpu, name, shape);
        }
        // Bindings cannot be empty: a zero-sized tensor still owns 16 bytes.
        let buffer = if bytes.len() < 16 {
            let mut padded = [0u8; 16];
            padded[..bytes.len()].copy_from_slice(bytes);
            gpu.device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some(name),
                    contents: &padded,
                    usage: USAGE,
                })
        } else {
            gpu.device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some(name),
                    contents: bytes,
                    usage: USAGE,
                })
        };
        Tensor {
            storage: Arc::new(Storage::Owned(buffer)),
            shape: shape.to_vec(),
            name: name.into(),
        }
    }

    /// An intermediate of one program, placed by it in a buffer it shares with intermediates
    /// whose lifetimes do not overlap (see the module docs). Every kernel writes all of its
    /// output before anything reads it, so its contents start undefined, not zero.
    pub fn scratch(gpu: &Gpu, name: &str, shape: &[usize]) -> Self {
        let bytes = crate::io::checked_product(shape)
            .and_then(|n| n.checked_mul(4))
            .map(|b| b as u64);
        let bytes = if Self::fits(gpu, name, shape, bytes) {
            bytes.unwrap_or(16).max(16).next_multiple_of(16)
        } else {
            16
        };
        Tensor {
            storage: Arc::new(Storage::Scratch(Scratch {
                bytes,
                kept: AtomicBool::new(false),
                placed: OnceLock::new(),
            })),
            shape: shape.to_vec(),
            name: name.into(),
        }
    }

    /// Whether this is a program's intermediate ([`Tensor::scratch`]).
    pub fn is_scratch(&self) -> bool {
        matches!(*self.storage, Storage::Scratch(_))
    }

    pub(crate) fn storage(&self) -> &Arc<Storage> {
        &self.storage
    }

    /// Mark a scratch tensor live to the end of its program and readable afterwards.
    pub(crate) fn set_kept(&self) {
        if let Storage::Scratch(s) = &*self.storage {
            s.kept.store(true, Ordering::Relaxed);
        }
    }

    /// Whether two tensors share storage (a view of the other, or the same tensor).
    pub fn same_storage(&self, other: &Tensor) -> bool {
        Arc::ptr_eq(&self.storage, &other.storage)
    }

    /// The buffer to copy to or from on the host: owned, or scratch that its program placed and
    /// keeps.
    fn host_buffer(&self) -> Result<&wgpu::Buffer> {
        match &*self.storage {
            Storage::Owned(b) => Ok(b),
            Storage::Scratch(s) => match (s.placed.get(), s.kept.load(Ordering::Relaxed)) {
                (Some(b), true) => Ok(b),
                (None, _) => Err(Error::Readback {
                    name: self.name.to_string(),
                    message: "a program's intermediate that no program has placed yet (run it first)"
                        .into(),
                }),
                (Some(_), false) => Err(Error::Readback {
                    name: self.name.to_string(),
                    message: "a program's intermediate, its buffer shared with others; Program::keep it to read it".into(),
                }),
            },
        }
    }

    /// The GPU buffer, once there is one (a scratch tensor has one after its program placed it).
    pub fn buffer(&self) -> Option<&wgpu::Buffer> {
        match &*self.storage {
            Storage::Owned(b) => Some(b),
            Storage::Scratch(s) => s.placed.get().map(|b| &**b),
        }
    }

    /// A zero-filled tensor.
    pub fn zeros(gpu: &Gpu, name: &str, shape: &[usize]) -> Self {
        let bytes = crate::io::checked_product(shape)
            .and_then(|n| n.checked_mul(4))
            .map(|b| b as u64);
        if !Self::fits(gpu, name, shape, bytes) {
            return Self::placeholder(gpu, name, shape);
        }
        let size = (numel(shape) * 4).max(16) as u64;
        Self::with_buffer(gpu, name, shape, size.next_multiple_of(4))
    }

    /// Overwrite the contents (same length as the shape).
    pub fn write_f32(&self, gpu: &Gpu, data: &[f32]) -> Result<()> {
        Self::check_len(&self.name, &self.shape, data.len())?;
        check_finite(&self.name, data)?;
        gpu.queue
            .write_buffer(self.host_buffer()?, 0, bytemuck::cast_slice(data));
        Ok(())
    }

    /// Overwrite the contents with u32 values.
    pub fn write_u32(&self, gpu: &Gpu, data: &[u32]) -> Result<()> {
        Self::check_len(&self.name, &self.shape, data.len())?;
        gpu.queue
            .write_buffer(self.host_buffer()?, 0, bytemuck::cast_slice(data));
        Ok(())
    }

    /// Fill with NaN (tests poison outputs so an unwritten element fails).
    pub fn poison(&self, gpu: &Gpu) {
        let nan = vec![f32::NAN; self.numel()];
        if let Some(b) = self.buffer() {
            gpu.queue.write_buffer(b, 0, bytemuck::cast_slice(&nan));
        }
    }

    /// The shape.
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    /// The name (for errors and labels).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Number of elements.
    pub fn numel(&self) -> usize {
        numel(&self.shape)
    }

    /// Bytes the data occupies.
    pub fn bytes(&self) -> u64 {
        (self.numel() * 4) as u64
    }

    /// The same buffer seen with another shape of the same element count.
    pub fn reshaped(&self, shape: &[usize]) -> Result<Self> {
        if numel(shape) != self.numel() {
            return Err(Error::shape(
                "reshape",
                format!(
                    "{} has shape {:?} ({} values), cannot view as {:?}",
                    self.name,
                    self.shape,
                    self.numel(),
                    shape
                ),
            ));
        }
        Ok(Tensor {
            storage: self.storage.clone(),
            shape: shape.to_vec(),
            name: self.name.clone(),
        })
    }

    /// Copy the contents back to the host as f32 (waits for the queue).
    pub fn read_f32(&self, gpu: &Gpu) -> Result<Vec<f32>> {
        let bytes = self.read_bytes(gpu)?;
        Ok(bytemuck::cast_slice(&bytes).to_vec())
    }

    /// Copy the contents back to the host as u32 (waits for the queue).
    pub fn read_u32(&self, gpu: &Gpu) -> Result<Vec<u32>> {
        let bytes = self.read_bytes(gpu)?;
        Ok(bytemuck::cast_slice(&bytes).to_vec())
    }

    fn read_bytes(&self, gpu: &Gpu) -> Result<Vec<u8>> {
        let size = self.bytes().max(4);
        let staging = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("readback"),
            });
        enc.copy_buffer_to_buffer(self.host_buffer()?, 0, &staging, 0, size);
        gpu.queue.submit([enc.finish()]);
        let slice = staging.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        gpu.wait()?;
        let mapped = rx.recv().map_err(|e| Error::Readback {
            name: self.name.to_string(),
            message: e.to_string(),
        })?;
        mapped.map_err(|e| Error::Readback {
            name: self.name.to_string(),
            message: e.to_string(),
        })?;
        let data = slice
            .get_mapped_range()
            .map_err(|e| Error::Readback {
                name: self.name.to_string(),
                message: e.to_string(),
            })?
            .to_vec();
        staging.unmap();
        let mut data = data;
        data.truncate(self.bytes() as usize);
        Ok(data)
    }
}

/// The engine's rule for non-finite values: every f32 that goes from the host to the GPU
/// (weights, observations, grids, latents, noise, policy states — through [`Tensor::from_f32`]
/// and [`Tensor::write_f32`], so planned calls too) must be finite; a NaN or infinity is an
/// error naming the tensor and the first bad element, never a plausible-looking output. The
/// check is one pass over the host slice, small beside the upload itself.
pub fn check_finite(name: &str, data: &[f32]) -> Result<()> {
    match data.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(Error::Input {
            call: name.to_string(),
            problem: format!(
                "element {i} is {} ({} of {} values are not finite); inputs must be finite",
                data[i],
                data.iter().filter(|v| !v.is_finite()).count(),
                data.len()
            ),
        }),
    }
}
