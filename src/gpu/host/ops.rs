//! The commands a host recorder keeps and runs in order at submit.

use std::sync::Arc;
use std::time::Instant;

use crate::gpu::host::{HostBuffer, HostCall};
use crate::gpu::kernel::{HostBinding, Kernel};

pub(crate) enum HostOp {
    Dispatch {
        kernel: Arc<Kernel>,
        bound: Arc<HostBinding>,
        workgroups: [u32; 3],
        /// Index into the profiler's labels when the step is profiled.
        timed: Option<usize>,
    },
    Copy {
        src: Arc<HostBuffer>,
        src_offset: u64,
        dst: Arc<HostBuffer>,
        dst_offset: u64,
        bytes: u64,
    },
    Clear {
        buffer: Arc<HostBuffer>,
        offset: u64,
        bytes: u64,
    },
}

/// Runs `ops` in order; returns (label index, nanoseconds) for timed dispatches.
pub(crate) fn run_ops(ops: Vec<HostOp>) -> Vec<(usize, f64)> {
    let mut times = Vec::new();
    for op in ops {
        match op {
            HostOp::Dispatch {
                kernel,
                bound,
                workgroups,
                timed,
            } => {
                let started = Instant::now();
                let call = HostCall::new(
                    &bound.label,
                    &bound.buffers,
                    kernel.bindings(),
                    workgroups,
                    kernel.constants(),
                );
                (kernel.host_fn())(&call);
                if let Some(i) = timed {
                    times.push((i, started.elapsed().as_nanos() as f64));
                }
            }
            HostOp::Copy {
                src,
                src_offset,
                dst,
                dst_offset,
                bytes,
            } => HostBuffer::copy(&src, src_offset, &dst, dst_offset, bytes),
            HostOp::Clear {
                buffer,
                offset,
                bytes,
            } => buffer.clear(offset, bytes),
        }
    }
    times
}
