//! The GPU runtime: adapter and device, tensors, the pipeline cache and the recorder of one pass.

mod context;
mod pipelines;
mod program;
pub mod reflect;
mod tensor;

pub use context::{AdapterReport, F16Weights, Gpu, GpuOptions};
pub use pipelines::PipelineKey;
pub use program::{Binding, DispatchTiming, Program, ScratchReport, Timings};
pub use tensor::{check_finite, Tensor};
