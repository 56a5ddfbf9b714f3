//! GPU → host reads through a staging buffer that is kept and reused, so a
//! control loop reading Δq every step allocates nothing after the first read.

use bytemuck::Pod;

use crate::error::{Error, Result};
use crate::gpu::{counters, Gpu, GpuTensor};

#[derive(Default)]
pub struct Readback {
    staging: Option<wgpu::Buffer>,
}

impl Readback {
    pub fn new() -> Self {
        Self::default()
    }

    /// Capacity of the staging buffer in bytes (0 before the first read).
    pub fn capacity(&self) -> u64 {
        self.staging.as_ref().map_or(0, |b| b.size())
    }

    /// Copies the whole tensor back to the host.
    pub fn read<T: Pod>(&mut self, gpu: &Gpu, tensor: &GpuTensor<T>) -> Result<Vec<T>> {
        let bytes = tensor.bytes();
        if bytes == 0 {
            return Ok(Vec::new());
        }
        let copy = bytes.div_ceil(4) * 4;
        let staging = self.staging_for(gpu, copy);
        let mut encoder = gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("readback"),
            });
        encoder.copy_buffer_to_buffer(tensor.buffer(), 0, staging, 0, Some(copy));
        let index = gpu.submit_buffers("readback copy", vec![encoder.finish()])?;

        let (tx, rx) = std::sync::mpsc::channel();
        staging.map_async(wgpu::MapMode::Read, 0..copy, move |r| {
            let _ = tx.send(r);
        });
        gpu.wait(index)?;
        let what = || tensor.label().to_string();
        rx.recv()
            .map_err(|e| Error::Readback {
                what: what(),
                message: e.to_string(),
            })?
            .map_err(|e| Error::Readback {
                what: what(),
                message: e.to_string(),
            })?;
        let out = {
            let view = staging
                .get_mapped_range(0..copy)
                .map_err(|e| Error::Readback {
                    what: what(),
                    message: e.to_string(),
                })?;
            // The mapped bytes need not be aligned for T: copy through pod_collect.
            bytemuck::pod_collect_to_vec::<u8, T>(&view[..bytes as usize])
        };
        staging.unmap();
        counters::add_readback();
        Ok(out)
    }

    fn staging_for(&mut self, gpu: &Gpu, bytes: u64) -> &wgpu::Buffer {
        if self.capacity() < bytes {
            let size = bytes.next_power_of_two().max(256);
            self.staging = Some(gpu.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("readback staging"),
                size,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }));
        }
        self.staging.as_ref().expect("staging buffer just made")
    }
}
