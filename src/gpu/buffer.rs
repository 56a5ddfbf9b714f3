//! Typed GPU tensors: a storage buffer with an element type and a shape, on
//! either device (a wgpu buffer, or host memory on the host device).

use std::marker::PhantomData;
use std::sync::Arc;

use bytemuck::Pod;
use wgpu::util::DeviceExt;

use crate::error::{Error, Result};
use crate::gpu::host::HostBuffer;
use crate::gpu::{counters, Gpu};

/// A device buffer: what kernels bind. Cloning makes a second handle to the
/// same memory.
#[derive(Clone)]
pub enum Buffer {
    Wgpu(wgpu::Buffer),
    Host(Arc<HostBuffer>),
}

impl Buffer {
    /// Size in bytes (padded).
    pub fn size(&self) -> u64 {
        match self {
            Buffer::Wgpu(b) => b.size(),
            Buffer::Host(h) => h.size(),
        }
    }

    pub(crate) fn as_wgpu(&self) -> Option<&wgpu::Buffer> {
        match self {
            Buffer::Wgpu(b) => Some(b),
            Buffer::Host(_) => None,
        }
    }

    pub(crate) fn as_host(&self) -> Option<&Arc<HostBuffer>> {
        match self {
            Buffer::Host(h) => Some(h),
            Buffer::Wgpu(_) => None,
        }
    }

    /// Whether both handles name the same memory.
    pub fn same(&self, other: &Buffer) -> bool {
        match (self, other) {
            (Buffer::Wgpu(a), Buffer::Wgpu(b)) => a == b,
            (Buffer::Host(a), Buffer::Host(b)) => Arc::ptr_eq(a, b),
            _ => false,
        }
    }
}

/// Buffers are padded to this many bytes so that kernels may read them as
/// `array<vec4<..>>` and copies meet wgpu's 4-byte alignment.
const PAD: u64 = 16;

pub struct GpuTensor<T: Pod> {
    buffer: Buffer,
    shape: Vec<usize>,
    label: String,
    _element: PhantomData<T>,
}

fn element_count(shape: &[usize]) -> usize {
    shape.iter().product()
}

pub(crate) fn padded_bytes<T>(len: usize) -> u64 {
    let bytes = (len * std::mem::size_of::<T>()) as u64;
    bytes.div_ceil(PAD).max(1) * PAD
}

pub(crate) const USAGE: wgpu::BufferUsages = wgpu::BufferUsages::STORAGE
    .union(wgpu::BufferUsages::COPY_SRC)
    .union(wgpu::BufferUsages::COPY_DST);

impl<T: Pod> GpuTensor<T> {
    /// A second handle to the same GPU memory (for a model that keeps the
    /// buffers it bound alive alongside the stage outputs it exposes).
    pub fn clone_handle(&self) -> GpuTensor<T> {
        GpuTensor {
            buffer: self.buffer.clone(),
            shape: self.shape.clone(),
            label: self.label.clone(),
            _element: PhantomData,
        }
    }

    pub fn shape(&self) -> &[usize] {
        &self.shape
    }
    pub fn len(&self) -> usize {
        element_count(&self.shape)
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Bytes of data (without the padding).
    pub fn bytes(&self) -> u64 {
        (self.len() * std::mem::size_of::<T>()) as u64
    }
    pub fn label(&self) -> &str {
        &self.label
    }
    pub fn buffer(&self) -> &Buffer {
        &self.buffer
    }

    /// Errors unless the tensor has exactly `shape`.
    pub fn expect_shape(&self, what: &str, shape: &[usize]) -> Result<()> {
        if self.shape == shape {
            Ok(())
        } else {
            Err(Error::shape(
                format!("{what} ({})", self.label),
                format!("{shape:?}"),
                format!("{:?}", self.shape),
            ))
        }
    }
}

impl Gpu {
    /// A tensor holding `data`, which must have `shape`'s element count.
    pub fn tensor<T: Pod>(&self, label: &str, shape: &[usize], data: &[T]) -> Result<GpuTensor<T>> {
        check_len(label, shape, data.len())?;
        let bytes = bytemuck::cast_slice::<T, u8>(data);
        let size = padded_bytes::<T>(data.len());
        let buffer = match self.wgpu() {
            Some(w) => {
                let mut padded = bytes.to_vec();
                padded.resize(size as usize, 0);
                Buffer::Wgpu(
                    w.device
                        .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                            label: Some(label),
                            contents: &padded,
                            usage: USAGE,
                        }),
                )
            }
            None => Buffer::Host(Arc::new(HostBuffer::from_bytes(bytes, size))),
        };
        counters::add_upload();
        Ok(self.wrap(buffer, label, shape))
    }

    /// A zero-filled tensor (wgpu zero-initialises new buffers).
    pub fn zeros<T: Pod>(&self, label: &str, shape: &[usize]) -> GpuTensor<T> {
        let size = padded_bytes::<T>(element_count(shape));
        let buffer = match self.wgpu() {
            Some(w) => Buffer::Wgpu(w.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage: USAGE,
                mapped_at_creation: false,
            })),
            None => Buffer::Host(Arc::new(HostBuffer::zeroed(size))),
        };
        self.wrap(buffer, label, shape)
    }

    /// A tensor with every element set to `value` (tests use it to poison outputs).
    pub fn filled<T: Pod>(&self, label: &str, shape: &[usize], value: T) -> Result<GpuTensor<T>> {
        self.tensor(label, shape, &vec![value; element_count(shape)])
    }

    fn wrap<T: Pod>(&self, buffer: Buffer, label: &str, shape: &[usize]) -> GpuTensor<T> {
        counters::add_allocation(buffer.size());
        GpuTensor {
            buffer,
            shape: shape.to_vec(),
            label: label.to_string(),
            _element: PhantomData,
        }
    }

    /// Overwrites the whole tensor with `data` (queued; ordered before the next submit).
    pub fn write<T: Pod>(&self, tensor: &GpuTensor<T>, data: &[T]) -> Result<()> {
        check_len(&tensor.label, &tensor.shape, data.len())?;
        self.write_at(tensor, 0, data)
    }

    /// Writes `data` starting at element `offset`.
    pub fn write_at<T: Pod>(&self, tensor: &GpuTensor<T>, offset: usize, data: &[T]) -> Result<()> {
        if offset + data.len() > tensor.len() {
            return Err(Error::shape(
                format!("write into {}", tensor.label),
                format!(
                    "at most {} elements after offset {offset}",
                    tensor.len() - offset.min(tensor.len())
                ),
                format!("{} elements", data.len()),
            ));
        }
        let size = std::mem::size_of::<T>();
        let bytes = bytemuck::cast_slice::<T, u8>(data);
        let start = (offset * size) as u64;
        if !start.is_multiple_of(4) || !bytes.len().is_multiple_of(4) {
            return Err(Error::invalid(
                format!("write into {}", tensor.label),
                "offset and length must cover whole 4-byte words",
            ));
        }
        if bytes.is_empty() {
            return Ok(());
        }
        self.write_bytes(&tensor.buffer, start, bytes)
    }

    /// Reads a tensor back (through a staging buffer made for this one call;
    /// use a [`crate::gpu::Readback`] to reuse one in a loop).
    pub fn read<T: Pod>(&self, tensor: &GpuTensor<T>) -> Result<Vec<T>> {
        crate::gpu::Readback::new().read(self, tensor)
    }
}

fn check_len(label: &str, shape: &[usize], len: usize) -> Result<()> {
    let want = element_count(shape);
    if want == len {
        Ok(())
    } else {
        Err(Error::shape(
            format!("data for {label}"),
            format!("{want} elements for shape {shape:?}"),
            format!("{len} elements"),
        ))
    }
}
