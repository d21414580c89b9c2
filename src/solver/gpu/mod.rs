//! The wgpu side: one context (instance, adapter, device, pipelines) made once and reused, and one
//! module per stage that uploads, dispatches and reads back.

pub mod buffers;
pub mod cone;
pub mod context;
pub mod march;
pub mod value_iteration;
pub mod work;

pub use context::{GpuContext, MarchShape, StagePipeline};
