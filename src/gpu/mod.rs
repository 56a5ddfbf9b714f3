//! The GPU runtime: adapter choice, device, typed buffers, kernels, recording,
//! counters and the profiler. It knows nothing about robots or models; the
//! model-agnostic kernel families (GEMM) live here too, under `gpu::gemm`.

mod adapter;
mod buffer;
mod context;
pub mod counters;
pub mod gemm;
pub mod groupnorm;
mod info;
mod kernel;
mod profiler;
mod readback;
mod recorder;
pub mod reduce;

pub use adapter::{describe as describe_adapter, AdapterChoice, ADAPTER_ENV, INSTALL_HINT};
pub use buffer::GpuTensor;
pub use context::Gpu;
pub use info::{list_adapters, GpuInfo};
pub use kernel::{groups_for, strided_span, uniform, Access, Dispatch, Kernel, KernelDesc};
pub use profiler::{ProfileEntry, ProfileReport, Profiler};
pub use readback::{ReadTicket, Readback, Readout};
pub use recorder::Recorder;
