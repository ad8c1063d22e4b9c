//! What each kernel's entry point binds, read from its WGSL by naga: which `@group(0)
//! @binding(i)` slots it uses, and for each whether it is a uniform block (and its size) or a
//! storage array (writable or not, and its element stride). [`super::Program::layout_problems`]
//! holds every recorded dispatch to it, so that a Rust op and its shader cannot drift apart
//! unnoticed: a binding in the wrong slot, of the wrong kind, a uniform block shorter than the
//! shader's struct, or a tensor smaller than one element of the array that reads it.

use std::collections::HashMap;
use std::sync::{Mutex, OnceLock};

/// One binding slot of an entry point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Slot {
    /// `var<uniform>`: a block of `size` bytes.
    Uniform {
        /// The struct's size, bytes.
        size: u32,
    },
    /// `var<storage, read>` or `var<storage, read_write>`.
    Storage {
        /// Whether the shader may write it.
        writable: bool,
        /// Bytes per element of the (runtime-sized) array, or the whole type's size.
        stride: u32,
    },
}

impl std::fmt::Display for Slot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Slot::Uniform { size } => write!(f, "a uniform block of {size} bytes"),
            Slot::Storage { writable, stride } => write!(
                f,
                "a {} storage array of {stride}-byte elements",
                if *writable { "read-write" } else { "read-only" }
            ),
        }
    }
}

/// The slots `(binding, slot)` that entry point `entry` of registered shader `shader` uses, in
/// binding order (cached). Errors name the shader and what naga said.
pub fn entry_slots(shader: &str, entry: &str) -> Result<Vec<(u32, Slot)>, String> {
    type Slots = Result<Vec<(u32, Slot)>, String>;
    static CACHE: OnceLock<Mutex<HashMap<(String, String), Slots>>> = OnceLock::new();
    let cache = CACHE.get_or_init(Default::default);
    let key = (shader.to_string(), entry.to_string());
    if let Some(r) = cache.lock().expect("reflection cache poisoned").get(&key) {
        return r.clone();
    }
    let r = reflect(shader, entry);
    cache
        .lock()
        .expect("reflection cache poisoned")
        .insert(key, r.clone());
    r
}

fn reflect(shader: &str, entry: &str) -> Result<Vec<(u32, Slot)>, String> {
    let source = crate::shaders::source(shader)
        .ok_or_else(|| format!("shader {shader} is not in the registry"))?;
    let module = naga::front::wgsl::parse_str(source)
        .map_err(|e| format!("{shader}.wgsl: {}", e.emit_to_string(source)))?;
    let info = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::all(),
    )
    .validate(&module)
    .map_err(|e| format!("{shader}.wgsl: {}", e.emit_to_string(source)))?;
    let index = module
        .entry_points
        .iter()
        .position(|ep| ep.name == entry)
        .ok_or_else(|| format!("{shader}.wgsl has no entry point {entry}"))?;
    let uses = info.get_entry_point(index);
    let gctx = module.to_ctx();
    let mut slots = Vec::new();
    for (handle, var) in module.global_variables.iter() {
        let Some(rb) = &var.binding else { continue };
        if rb.group != 0 || uses[handle].is_empty() {
            continue;
        }
        let inner = &module.types[var.ty].inner;
        let slot = match var.space {
            naga::AddressSpace::Uniform => Slot::Uniform {
                size: inner.size(gctx),
            },
            naga::AddressSpace::Storage { access } => Slot::Storage {
                writable: access.contains(naga::StorageAccess::STORE),
                stride: element_stride(&module, inner),
            },
            other => {
                return Err(format!(
                    "{shader}::{entry}: binding {} in {other:?}",
                    rb.binding
                ))
            }
        };
        slots.push((rb.binding, slot));
    }
    slots.sort_by_key(|s| s.0);
    Ok(slots)
}

/// Bytes per element of an array (the last member's, for a struct that ends in one), else the
/// type's size.
fn element_stride(module: &naga::Module, inner: &naga::TypeInner) -> u32 {
    match inner {
        naga::TypeInner::Array { stride, .. } => *stride,
        naga::TypeInner::Struct { members, .. } => members
            .last()
            .map_or(0, |m| element_stride(module, &module.types[m.ty].inner)),
        other => other.size(module.to_ctx()),
    }
}
