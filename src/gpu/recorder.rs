//! `Recorder`: records a whole step (many dispatches and copies) into one
//! command encoder, to be submitted once. Consecutive dispatches share one
//! compute pass (wgpu orders them and inserts the barriers between them);
//! with a profiler attached each dispatch gets its own timed pass.

use crate::error::Result;
use crate::gpu::profiler::Profiler;
use crate::gpu::readback::{self, PendingRead, ReadTicket, Readout};
use crate::gpu::{counters, Dispatch, Gpu, GpuTensor, Readback};

pub struct Recorder<'a> {
    gpu: &'a Gpu,
    label: String,
    encoder: wgpu::CommandEncoder,
    pass: Option<wgpu::ComputePass<'static>>,
    profiler: Option<&'a mut Profiler>,
    reads: Vec<PendingRead>,
}

impl<'a> Recorder<'a> {
    pub fn new(gpu: &'a Gpu, label: &str) -> Self {
        let encoder = gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(label) });
        Recorder {
            gpu,
            label: label.to_string(),
            encoder,
            pass: None,
            profiler: None,
            reads: Vec::new(),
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

    /// Records one dispatch.
    pub fn dispatch(&mut self, d: &Dispatch) {
        let [x, y, z] = d.workgroups;
        if let Some(profiler) = self.profiler.as_deref_mut() {
            self.pass = None;
            let writes = profiler.next_writes(&d.label);
            let mut pass = self
                .encoder
                .begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some(&d.label),
                    timestamp_writes: writes,
                });
            counters::add_pass();
            pass.set_pipeline(d.kernel.pipeline());
            pass.set_bind_group(0, &d.bind_group, &[]);
            pass.dispatch_workgroups(x, y, z);
        } else {
            let pass = self.open_pass();
            pass.set_pipeline(d.kernel.pipeline());
            pass.set_bind_group(0, &d.bind_group, &[]);
            pass.dispatch_workgroups(x, y, z);
        }
        counters::add_dispatch();
    }

    fn open_pass(&mut self) -> &mut wgpu::ComputePass<'static> {
        if self.pass.is_none() {
            let pass = self
                .encoder
                .begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some(&self.label),
                    timestamp_writes: None,
                })
                .forget_lifetime();
            counters::add_pass();
            self.pass = Some(pass);
        }
        self.pass.as_mut().expect("pass just opened")
    }

    /// Copies all of `src` into `dst` (same element count).
    pub fn copy<T: bytemuck::Pod>(&mut self, src: &GpuTensor<T>, dst: &GpuTensor<T>) -> Result<()> {
        if src.len() != dst.len() {
            return Err(crate::error::Error::shape(
                format!("copy {} → {}", src.label(), dst.label()),
                format!("{} elements", dst.len()),
                format!("{} elements", src.len()),
            ));
        }
        let bytes = src.bytes().div_ceil(4) * 4;
        if bytes > 0 {
            self.encoder()
                .copy_buffer_to_buffer(src.buffer(), 0, dst.buffer(), 0, Some(bytes));
        }
        Ok(())
    }

    /// Zeroes all of `t` on the GPU (no upload).
    pub fn clear<T: bytemuck::Pod>(&mut self, t: &GpuTensor<T>) {
        let bytes = t.bytes().div_ceil(4) * 4;
        if bytes > 0 {
            self.encoder().clear_buffer(t.buffer(), 0, Some(bytes));
        }
    }

    /// The underlying encoder, for commands this type does not wrap. Any open
    /// compute pass is ended first.
    pub fn encoder(&mut self) -> &mut wgpu::CommandEncoder {
        self.pass = None;
        &mut self.encoder
    }

    /// Queues a read of `tensor` at the end of the step (see `run_and_read`).
    pub fn read<T: bytemuck::Pod>(&mut self, tensor: &GpuTensor<T>) -> ReadTicket<T> {
        let (pending, ticket) = readback::queue(&self.reads, tensor);
        self.reads.push(pending);
        ticket
    }

    /// Submits everything recorded, once; returns the submission to wait on.
    /// Reads queued with `read` need `run_and_read` instead.
    pub fn submit(self) -> Result<wgpu::SubmissionIndex> {
        debug_assert!(self.reads.is_empty(), "queued reads need run_and_read");
        self.finish_and_submit(None).map(|(index, _)| index)
    }

    fn finish_and_submit(
        mut self,
        readback: Option<&mut Readback>,
    ) -> Result<(wgpu::SubmissionIndex, u64)> {
        self.pass = None;
        if let Some(profiler) = self.profiler.take() {
            profiler.resolve(&mut self.encoder);
        }
        let gpu = self.gpu;
        let total = match readback {
            Some(rb) => rb.encode(gpu, &mut self.encoder, &self.reads),
            None => 0,
        };
        let context = format!("submitting {}", self.label);
        let buffer = gpu.scoped(&context, || self.encoder.finish())?;
        Ok((gpu.submit_buffers(&context, vec![buffer])?, total))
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
        let (index, total) = self.finish_and_submit(Some(readback))?;
        readback.collect(gpu, index, total, &what)
    }

    /// Submits and waits for completion.
    pub fn run(self) -> Result<()> {
        let gpu = self.gpu;
        let index = self.submit()?;
        gpu.wait(index)
    }
}
