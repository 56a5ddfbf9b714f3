//! `Recorder`: records a whole step (many dispatches and copies) to be
//! submitted once. On wgpu it is one command encoder, consecutive dispatches
//! sharing one compute pass (wgpu orders them and inserts the barriers); with
//! a profiler attached each dispatch gets its own timed pass. On the host it
//! keeps the commands and runs them in order at submit.

use crate::error::{Error, Result};
use crate::gpu::context::{foreign_buffer, Submission};
use crate::gpu::host::{run_ops, HostOp};
use crate::gpu::kernel::Bound;
use crate::gpu::profiler::Profiler;
use crate::gpu::readback::{self, PendingRead, ReadTicket, Readout};
use crate::gpu::{counters, Buffer, Dispatch, Gpu, GpuTensor, Readback};

pub struct Recorder<'a> {
    gpu: &'a Gpu,
    label: String,
    commands: Commands,
    profiler: Option<&'a mut Profiler>,
    reads: Vec<PendingRead>,
    /// The first command that could not be recorded (reported at submit).
    error: Option<Error>,
}

enum Commands {
    Wgpu {
        encoder: wgpu::CommandEncoder,
        pass: Option<wgpu::ComputePass<'static>>,
    },
    Host(Vec<HostOp>),
}

impl<'a> Recorder<'a> {
    pub fn new(gpu: &'a Gpu, label: &str) -> Self {
        let commands = match gpu.wgpu() {
            Some(w) => Commands::Wgpu {
                encoder: w
                    .device
                    .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(label) }),
                pass: None,
            },
            None => Commands::Host(Vec::new()),
        };
        Recorder {
            gpu,
            label: label.to_string(),
            commands,
            profiler: None,
            reads: Vec::new(),
            error: None,
        }
    }

    /// A recorder whose every dispatch is timed by `profiler`.
    pub fn profiled(gpu: &'a Gpu, label: &str, profiler: &'a mut Profiler) -> Self {
        profiler.begin_step();
        let mut rec = Self::new(gpu, label);
        rec.profiler = Some(profiler);
        rec
    }

    pub fn gpu(&self) -> &'a Gpu {
        self.gpu
    }

    fn fail(&mut self, e: Error) {
        self.error.get_or_insert(e);
    }

    /// Records one dispatch.
    pub fn dispatch(&mut self, d: &Dispatch) {
        counters::add_dispatch(d.flops);
        counters::trace_dispatch(d);
        match (&mut self.commands, &d.bound) {
            (Commands::Host(ops), Bound::Host(bound)) => {
                let timed = self
                    .profiler
                    .as_deref_mut()
                    .and_then(|p| p.next_host(&d.label));
                // Counted as wgpu would: consecutive dispatches share a pass, a timed one has its own.
                if timed.is_some() || !matches!(ops.last(), Some(HostOp::Dispatch { .. })) {
                    counters::add_pass();
                }
                ops.push(HostOp::Dispatch {
                    kernel: d.kernel.clone(),
                    bound: bound.clone(),
                    workgroups: d.workgroups,
                    timed,
                });
            }
            (Commands::Wgpu { encoder, pass }, Bound::Wgpu(bind_group, _)) => {
                let Some(pipeline) = d.kernel.pipeline() else {
                    return self.fail(foreign_buffer(&d.label));
                };
                if self.gpu.twin_check_on() {
                    // Everything before this dispatch runs first, so its inputs are current.
                    *pass = None;
                    let fresh = self.gpu.wgpu().map(|w| {
                        w.device
                            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                                label: Some(&self.label),
                            })
                    });
                    let Some(fresh) = fresh else {
                        return self.fail(foreign_buffer(&d.label));
                    };
                    let earlier = std::mem::replace(encoder, fresh).finish();
                    let ran = self
                        .gpu
                        .submit_buffers(&self.label, vec![earlier])
                        .and_then(|s| self.gpu.wait(s))
                        .and_then(|()| crate::gpu::twin::check_dispatch(self.gpu, d));
                    if let Err(e) = ran {
                        self.fail(e);
                    }
                    return;
                }
                let [x, y, z] = d.workgroups;
                if let Some(profiler) = self.profiler.as_deref_mut() {
                    *pass = None;
                    let writes = profiler.next_writes(&d.label);
                    let mut timed = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                        label: Some(&d.label),
                        timestamp_writes: writes,
                    });
                    counters::add_pass();
                    timed.set_pipeline(pipeline);
                    timed.set_bind_group(0, bind_group, &[]);
                    timed.dispatch_workgroups(x, y, z);
                } else {
                    let pass = pass.get_or_insert_with(|| {
                        counters::add_pass();
                        encoder
                            .begin_compute_pass(&wgpu::ComputePassDescriptor {
                                label: Some(&self.label),
                                timestamp_writes: None,
                            })
                            .forget_lifetime()
                    });
                    pass.set_pipeline(pipeline);
                    pass.set_bind_group(0, bind_group, &[]);
                    pass.dispatch_workgroups(x, y, z);
                }
            }
            _ => self.fail(foreign_buffer(&d.label)),
        }
    }

    /// Copies all of `src` into `dst` (same element count).
    pub fn copy<T: bytemuck::Pod>(&mut self, src: &GpuTensor<T>, dst: &GpuTensor<T>) -> Result<()> {
        if src.len() != dst.len() {
            return Err(Error::shape(
                format!("copy {} → {}", src.label(), dst.label()),
                format!("{} elements", dst.len()),
                format!("{} elements", src.len()),
            ));
        }
        self.copy_bytes(src.buffer(), 0, dst.buffer(), 0, src.bytes());
        Ok(())
    }

    /// Copies `bytes` (rounded up to whole words) from `src` at byte
    /// `src_offset` to `dst` at byte `dst_offset`; offsets must be multiples of 4.
    pub fn copy_bytes(
        &mut self,
        src: &Buffer,
        src_offset: u64,
        dst: &Buffer,
        dst_offset: u64,
        bytes: u64,
    ) {
        let bytes = bytes.div_ceil(4) * 4;
        if bytes == 0 {
            return;
        }
        counters::add_copy(bytes);
        match (&mut self.commands, src, dst) {
            (Commands::Host(ops), Buffer::Host(s), Buffer::Host(d)) => ops.push(HostOp::Copy {
                src: s.clone(),
                src_offset,
                dst: d.clone(),
                dst_offset,
                bytes,
            }),
            (Commands::Wgpu { encoder, pass }, Buffer::Wgpu(s), Buffer::Wgpu(d)) => {
                *pass = None;
                encoder.copy_buffer_to_buffer(s, src_offset, d, dst_offset, Some(bytes));
            }
            _ => self.fail(foreign_buffer("copy")),
        }
    }

    /// Zeroes all of `t` on the device (no upload).
    pub fn clear<T: bytemuck::Pod>(&mut self, t: &GpuTensor<T>) {
        let bytes = t.bytes().div_ceil(4) * 4;
        if bytes == 0 {
            return;
        }
        match (&mut self.commands, t.buffer()) {
            (Commands::Host(ops), Buffer::Host(b)) => ops.push(HostOp::Clear {
                buffer: b.clone(),
                offset: 0,
                bytes,
            }),
            (Commands::Wgpu { encoder, pass }, Buffer::Wgpu(b)) => {
                *pass = None;
                encoder.clear_buffer(b, 0, Some(bytes));
            }
            _ => self.fail(foreign_buffer("clear")),
        }
    }

    /// Queues a read of `tensor` at the end of the step (see `run_and_read`).
    pub fn read<T: bytemuck::Pod>(&mut self, tensor: &GpuTensor<T>) -> ReadTicket<T> {
        let (pending, ticket) = readback::queue(&self.reads, tensor);
        self.reads.push(pending);
        ticket
    }

    /// Submits everything recorded, once; returns the submission to wait on.
    /// Reads queued with `read` need `run_and_read` instead.
    pub fn submit(self) -> Result<Submission> {
        debug_assert!(self.reads.is_empty(), "queued reads need run_and_read");
        self.finish_and_submit(None).map(|(s, _)| s)
    }

    fn finish_and_submit(mut self, readback: Option<&mut Readback>) -> Result<(Submission, u64)> {
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        let gpu = self.gpu;
        let context = format!("submitting {}", self.label);
        match self.commands {
            Commands::Host(ops) => {
                let times = run_ops(ops);
                if let Some(profiler) = self.profiler.take() {
                    profiler.record_host(&times);
                }
                counters::add_submit();
                let total = match readback {
                    Some(rb) => rb.copy_host(&self.reads),
                    None => 0,
                };
                Ok((Submission(None), total))
            }
            Commands::Wgpu { mut encoder, pass } => {
                drop(pass);
                if let Some(profiler) = self.profiler.take() {
                    profiler.resolve(&mut encoder);
                }
                let total = match readback {
                    Some(rb) => rb.encode(gpu, &mut encoder, &self.reads)?,
                    None => 0,
                };
                let buffer = gpu.scoped(&context, || encoder.finish())?;
                Ok((gpu.submit_buffers(&context, vec![buffer])?, total))
            }
        }
    }

    /// Submits once with the queued reads appended, waits, and maps the results
    /// once: one submit and one readback for the whole step.
    pub fn run_and_read(self, readback: &mut Readback) -> Result<Readout> {
        let gpu = self.gpu;
        let what = self
            .reads
            .iter()
            .map(|r| r.label.as_str())
            .collect::<Vec<_>>()
            .join(", ");
        let (submission, total) = self.finish_and_submit(Some(readback))?;
        readback.collect(gpu, submission, total, &what)
    }

    /// Submits and waits for completion.
    pub fn run(self) -> Result<()> {
        let gpu = self.gpu;
        let submission = self.submit()?;
        gpu.wait(submission)
    }
}
