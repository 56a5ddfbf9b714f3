//! The GPU runtime: device choice (a wgpu adapter or the host), typed
//! buffers, kernels, recording, counters and the profiler. It knows nothing
//! about robots or models; the model-agnostic kernel families (GEMM, the row
//! minimum) live here too, under `gpu::gemm` and `gpu::reduce`; the networks'
//! op families are `ops/`. `gpu::host` is the host device's side of the seam.

mod adapter;
mod buffer;
mod context;
pub mod counters;
pub mod gemm;
pub mod hash;
pub mod host;
mod info;
mod kernel;
#[cfg(test)]
pub(crate) mod layout;
mod profiler;
mod readback;
mod recorder;
pub mod reduce;
pub mod twin;

pub use adapter::{describe as describe_adapter, AdapterChoice, ADAPTER_ENV, INSTALL_HINT};
pub use buffer::{Buffer, GpuTensor};
pub use context::{Gpu, Submission};
pub use host::{HostCall, HostFn};
pub use info::{list_adapters, GpuInfo};
pub use kernel::{
    groups_for, strided_span, uniform, Access, Dispatch, Kernel, KernelDesc, SharedBindings,
};
pub use profiler::{Peaks, ProfileEntry, ProfileReport, Profiler};
pub use readback::{ReadTicket, Readback, Readout};
pub use recorder::Recorder;
