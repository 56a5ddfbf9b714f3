//! GPU → host reads through a staging buffer that is kept and reused, so a
//! control loop reading Δq every step allocates nothing after the first read.
//!
//! A step reads its results without a second submit: `rec.read(&tensor)`
//! queues a copy and returns a ticket, `rec.run_and_read(&mut readback)`
//! appends the copies to the step's encoder, submits once, maps the staging
//! buffer once, and the tickets pick their data out of the `Readout`.

use std::marker::PhantomData;

use bytemuck::Pod;

use crate::error::{Error, Result};
use crate::gpu::context::{foreign_buffer, Submission};
use crate::gpu::{counters, Buffer, Gpu, GpuTensor};

/// Copies are placed at this alignment inside the staging buffer.
const SEGMENT_ALIGN: u64 = 256;

#[derive(Default)]
pub struct Readback {
    staging: Option<wgpu::Buffer>,
    /// On the host: the bytes copied out at submit, handed to the `Readout`.
    host: Vec<u8>,
}

/// A copy queued on a recorder: where its bytes will sit in the staging buffer.
pub struct ReadTicket<T> {
    offset: u64,
    bytes: u64,
    _element: PhantomData<T>,
}

/// A queued copy of a whole tensor (source, byte count).
pub(crate) struct PendingRead {
    pub(crate) source: Buffer,
    pub(crate) label: String,
    pub(crate) offset: u64,
    pub(crate) bytes: u64,
}

/// The bytes of one step's reads.
pub struct Readout {
    bytes: Vec<u8>,
}

impl Readout {
    /// All the bytes, laid out as the tickets say.
    pub(crate) fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    pub fn get<T: Pod>(&self, ticket: &ReadTicket<T>) -> Vec<T> {
        let (a, b) = (
            ticket.offset as usize,
            (ticket.offset + ticket.bytes) as usize,
        );
        bytemuck::pod_collect_to_vec(&self.bytes[a..b])
    }
}

/// Queues a read of `tensor` after `queued` earlier ones.
pub(crate) fn queue<T: Pod>(
    queued: &[PendingRead],
    tensor: &GpuTensor<T>,
) -> (PendingRead, ReadTicket<T>) {
    let end = queued
        .last()
        .map_or(0, |p| p.offset + p.bytes.div_ceil(4) * 4);
    let offset = end.div_ceil(SEGMENT_ALIGN) * SEGMENT_ALIGN;
    let bytes = tensor.bytes();
    (
        PendingRead {
            source: tensor.buffer().clone(),
            label: tensor.label().to_string(),
            offset,
            bytes,
        },
        ReadTicket {
            offset,
            bytes,
            _element: PhantomData,
        },
    )
}

impl Readback {
    pub fn new() -> Self {
        Self::default()
    }

    /// Capacity of the staging buffer in bytes (0 before the first read).
    pub fn capacity(&self) -> u64 {
        self.staging.as_ref().map_or(0, |b| b.size())
    }

    /// On the host, at submit (after the commands ran): copies the queued
    /// reads out, laid out as in a staging buffer.
    pub(crate) fn copy_host(&mut self, reads: &[PendingRead]) -> u64 {
        let total = reads
            .last()
            .map_or(0, |p| p.offset + p.bytes.div_ceil(4) * 4);
        self.host.clear();
        self.host.resize(total as usize, 0);
        for r in reads {
            if let Buffer::Host(h) = &r.source {
                let bytes = h.read_bytes(0, r.bytes);
                let at = r.offset as usize;
                self.host[at..at + bytes.len()].copy_from_slice(&bytes);
            }
        }
        total
    }

    /// Copies the whole tensor back to the host (one submit of its own).
    pub fn read<T: Pod>(&mut self, gpu: &Gpu, tensor: &GpuTensor<T>) -> Result<Vec<T>> {
        let mut rec = crate::gpu::Recorder::new(gpu, "readback");
        let ticket = rec.read(tensor);
        let out = rec.run_and_read(self)?;
        Ok(out.get(&ticket))
    }

    /// Records the queued copies into `encoder` (growing the staging buffer first).
    pub(crate) fn encode(
        &mut self,
        gpu: &Gpu,
        encoder: &mut wgpu::CommandEncoder,
        reads: &[PendingRead],
    ) -> Result<u64> {
        let total = reads
            .last()
            .map_or(0, |p| p.offset + p.bytes.div_ceil(4) * 4);
        if total == 0 {
            return Ok(0);
        }
        let staging = self.staging_for(gpu, total)?;
        for r in reads {
            let copy = r.bytes.div_ceil(4) * 4;
            let source = r
                .source
                .as_wgpu()
                .ok_or_else(|| foreign_buffer(&format!("reading {}", r.label)))?;
            if copy > 0 {
                encoder.copy_buffer_to_buffer(source, 0, staging, r.offset, Some(copy));
            }
        }
        Ok(total)
    }

    /// After the submit that carried the copies: maps the staging buffer once
    /// and copies `total` bytes out.
    pub(crate) fn collect(
        &mut self,
        gpu: &Gpu,
        index: Submission,
        total: u64,
        what: &str,
    ) -> Result<Readout> {
        if gpu.is_host() {
            if total > 0 {
                counters::add_readback();
            }
            return Ok(Readout {
                bytes: std::mem::take(&mut self.host),
            });
        }
        if total == 0 {
            gpu.wait(index)?;
            return Ok(Readout { bytes: Vec::new() });
        }
        let staging = self
            .staging
            .as_ref()
            .expect("encode made the staging buffer");
        let (tx, rx) = std::sync::mpsc::channel();
        staging.map_async(wgpu::MapMode::Read, 0..total, move |r| {
            let _ = tx.send(r);
        });
        gpu.wait(index)?;
        let fail = |m: String| Error::Readback {
            what: what.to_string(),
            message: m,
        };
        rx.recv()
            .map_err(|e| fail(e.to_string()))?
            .map_err(|e| fail(e.to_string()))?;
        let bytes = {
            let view = staging
                .get_mapped_range(0..total)
                .map_err(|e| fail(e.to_string()))?;
            view.to_vec()
        };
        staging.unmap();
        counters::add_readback();
        Ok(Readout { bytes })
    }

    fn staging_for(&mut self, gpu: &Gpu, bytes: u64) -> Result<&wgpu::Buffer> {
        let w = gpu
            .wgpu()
            .ok_or_else(|| foreign_buffer("readback staging"))?;
        if self.capacity() < bytes {
            let size = bytes.next_power_of_two().max(256);
            self.staging = Some(w.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("readback staging"),
                size,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }));
        }
        Ok(self.staging.as_ref().expect("staging buffer just made"))
    }
}
