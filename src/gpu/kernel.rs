//! Compute kernels: WGSL compiled once per variant into a pipeline with an
//! explicit bind-group layout — or, on the host device, the kernel's host
//! function — and `Dispatch`es that bind buffers to it once and are recorded
//! as often as needed.
//!
//! Explicit layouts matter: wgpu's automatic layout drops bindings a shader
//! never reads, and a bind group that supplies them then fails to validate.

use std::borrow::Cow;
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::gpu::buffer::Buffer;
use crate::gpu::context::foreign_buffer;
use crate::gpu::host::{HostBuffer, HostFn};
use crate::gpu::Gpu;

/// How a kernel uses one binding (all in group 0, binding = position).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Access {
    /// `var<storage, read>`
    Read,
    /// `var<storage, read_write>`
    ReadWrite,
    /// `var<uniform>`
    Uniform,
}

/// Everything that defines one kernel. The WGSL is the concatenation of
/// `sources` (a shared prelude, then the variant), from `include_str!`;
/// `host` computes the same dispatch on the host device, over the same
/// bindings and parameter struct.
#[derive(Clone)]
pub struct KernelDesc {
    pub label: &'static str,
    pub sources: &'static [&'static str],
    pub entry: &'static str,
    pub bindings: &'static [Access],
    /// Values for the shader's `override` constants (a variant's tile shape, say).
    pub constants: Vec<(&'static str, f64)>,
    pub host: HostFn,
}

/// Cache key: label, entry point and constant values identify a variant.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub(crate) struct KernelKey {
    label: &'static str,
    entry: &'static str,
    constants: Vec<(&'static str, u64)>,
}

impl KernelDesc {
    /// A kernel whose entry point is named like its label, with no override constants.
    pub fn plain(
        entry: &'static str,
        sources: &'static [&'static str],
        bindings: &'static [Access],
        host: HostFn,
    ) -> Self {
        KernelDesc {
            label: entry,
            sources,
            entry,
            bindings,
            constants: vec![],
            host,
        }
    }

    pub(crate) fn key(&self) -> KernelKey {
        KernelKey {
            label: self.label,
            entry: self.entry,
            constants: self
                .constants
                .iter()
                .map(|(n, v)| (*n, v.to_bits()))
                .collect(),
        }
    }
}

pub struct Kernel {
    label: &'static str,
    bindings: &'static [Access],
    constants: Vec<(&'static str, f64)>,
    host: HostFn,
    /// The compiled pipeline; `None` on the host device.
    pipeline: Option<(wgpu::ComputePipeline, wgpu::BindGroupLayout)>,
}

impl Kernel {
    pub(crate) fn compile(gpu: &Gpu, desc: &KernelDesc) -> Result<Kernel> {
        let pipeline = match gpu.wgpu() {
            Some(w) => Some(Self::compile_wgsl(gpu, &w.device, desc)?),
            None => None,
        };
        Ok(Kernel {
            label: desc.label,
            bindings: desc.bindings,
            constants: desc.constants.clone(),
            host: desc.host,
            pipeline,
        })
    }

    fn compile_wgsl(
        gpu: &Gpu,
        device: &wgpu::Device,
        desc: &KernelDesc,
    ) -> Result<(wgpu::ComputePipeline, wgpu::BindGroupLayout)> {
        let source: String = desc.sources.concat();
        let context = format!("compiling kernel {} ({})", desc.label, desc.entry);
        gpu.scoped(&context, || {
            let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(desc.label),
                source: wgpu::ShaderSource::Wgsl(Cow::Owned(source)),
            });
            let entries: Vec<wgpu::BindGroupLayoutEntry> = desc
                .bindings
                .iter()
                .enumerate()
                .map(|(i, access)| wgpu::BindGroupLayoutEntry {
                    binding: i as u32,
                    visibility: wgpu::ShaderStages::COMPUTE,
                    ty: wgpu::BindingType::Buffer {
                        ty: match access {
                            Access::Read => wgpu::BufferBindingType::Storage { read_only: true },
                            Access::ReadWrite => {
                                wgpu::BufferBindingType::Storage { read_only: false }
                            }
                            Access::Uniform => wgpu::BufferBindingType::Uniform,
                        },
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    count: None,
                })
                .collect();
            let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(desc.label),
                entries: &entries,
            });
            let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(desc.label),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
            let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(desc.label),
                layout: Some(&pipeline_layout),
                module: &module,
                entry_point: Some(desc.entry),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants: &desc.constants,
                    ..Default::default()
                },
                cache: None,
            });
            (pipeline, layout)
        })
    }

    pub fn label(&self) -> &'static str {
        self.label
    }

    pub(crate) fn bindings(&self) -> &'static [Access] {
        self.bindings
    }

    pub(crate) fn constants(&self) -> &[(&'static str, f64)] {
        &self.constants
    }

    pub(crate) fn host_fn(&self) -> HostFn {
        self.host
    }

    pub(crate) fn pipeline(&self) -> Option<&wgpu::ComputePipeline> {
        self.pipeline.as_ref().map(|(p, _)| p)
    }

    /// Binds `buffers` (one per binding, in order) and fixes the grid: the
    /// result is recorded with [`crate::gpu::Recorder::dispatch`].
    pub fn dispatch(
        self: &Arc<Self>,
        gpu: &Gpu,
        label: impl Into<Cow<'static, str>>,
        buffers: &[&Buffer],
        workgroups: [u32; 3],
    ) -> Result<Dispatch> {
        let label = label.into();
        if buffers.len() != self.bindings.len() {
            return Err(Error::shape(
                format!("bindings of kernel {} ({label})", self.label),
                format!("{} buffers", self.bindings.len()),
                format!("{} buffers", buffers.len()),
            ));
        }
        let max = gpu.limits().max_compute_workgroups_per_dimension;
        if workgroups.iter().any(|&w| w > max) {
            return Err(Error::invalid(
                format!("grid of kernel {} ({label})", self.label),
                format!("{workgroups:?} workgroups exceeds the adapter's {max} per dimension"),
            ));
        }
        let context = format!("binding kernel {} ({label})", self.label);
        let bound = match (gpu.wgpu(), &self.pipeline) {
            (Some(w), Some((_, layout))) => {
                let mut entries = Vec::with_capacity(buffers.len());
                for (i, b) in buffers.iter().enumerate() {
                    let b = b.as_wgpu().ok_or_else(|| foreign_buffer(&context))?;
                    entries.push(wgpu::BindGroupEntry {
                        binding: i as u32,
                        resource: b.as_entire_binding(),
                    });
                }
                let group = gpu.scoped(&context, || {
                    w.device.create_bind_group(&wgpu::BindGroupDescriptor {
                        label: Some(&label),
                        layout,
                        entries: &entries,
                    })
                })?;
                let buffers = buffers
                    .iter()
                    .filter_map(|b| b.as_wgpu().cloned())
                    .collect();
                Bound::Wgpu(group, buffers)
            }
            (None, None) => Bound::Host(Arc::new(self.bind_host(&context, &label, buffers)?)),
            _ => return Err(foreign_buffer(&context)),
        };
        // The memory a run may touch: every storage binding once (uniforms are
        // parameters). An upper bound of the traffic, for the cost model.
        let bytes = buffers
            .iter()
            .zip(self.bindings)
            .filter(|(_, a)| **a != Access::Uniform)
            .map(|(b, _)| b.size())
            .sum();
        Ok(Dispatch {
            kernel: self.clone(),
            bound,
            workgroups,
            label,
            flops: 0,
            bytes,
            serial: 0,
        })
    }

    /// The host side of binding: the buffers, with the rule a GPU enforces by
    /// usage tracking checked here — a read-write buffer is bound once only.
    fn bind_host(&self, context: &str, label: &str, buffers: &[&Buffer]) -> Result<HostBinding> {
        let mut hosts = Vec::with_capacity(buffers.len());
        for b in buffers {
            hosts.push(b.as_host().ok_or_else(|| foreign_buffer(context))?.clone());
        }
        for (i, access) in self.bindings.iter().enumerate() {
            if *access != Access::ReadWrite {
                continue;
            }
            if let Some(j) = (0..hosts.len()).find(|&j| j != i && Arc::ptr_eq(&hosts[i], &hosts[j]))
            {
                return Err(Error::Validation {
                    context: context.to_string(),
                    message: format!(
                        "read-write binding {i} is also bound at {j} (conflicting buffer usages)"
                    ),
                });
            }
        }
        Ok(HostBinding {
            label: label.to_string(),
            buffers: hosts,
        })
    }
}

/// The buffers of a host dispatch.
pub(crate) struct HostBinding {
    pub(crate) label: String,
    pub(crate) buffers: Vec<Arc<HostBuffer>>,
}

pub(crate) enum Bound {
    /// The bind group, and its buffers in binding order (for the twin check).
    Wgpu(wgpu::BindGroup, Vec<wgpu::Buffer>),
    Host(Arc<HostBinding>),
}

/// A kernel with its buffers bound and its grid fixed, made once (outside the
/// hot loop) and recorded into any number of steps.
pub struct Dispatch {
    pub(crate) kernel: Arc<Kernel>,
    pub(crate) bound: Bound,
    pub(crate) workgroups: [u32; 3],
    pub(crate) label: Cow<'static, str>,
    /// Floating-point operations per run, for `counters` (GEMMs and
    /// attention set it).
    pub(crate) flops: u64,
    /// Bytes of the storage buffers bound (what a run may read or write).
    pub(crate) bytes: u64,
    /// Dependent iterations inside one workgroup, each ending in a barrier
    /// (FPS: one per sample), which no parallelism hides.
    pub(crate) serial: u32,
}

impl Dispatch {
    pub fn label(&self) -> &str {
        &self.label
    }
    pub fn workgroups(&self) -> [u32; 3] {
        self.workgroups
    }
    pub fn flops(&self) -> u64 {
        self.flops
    }
    pub fn bytes(&self) -> u64 {
        self.bytes
    }
    pub fn serial(&self) -> u32 {
        self.serial
    }
    /// Its floating-point operations per run (for counters and the cost model).
    pub fn with_flops(mut self, flops: u64) -> Self {
        self.flops = flops;
        self
    }
    /// Its dependent, barrier-separated iterations per run.
    pub fn with_serial(mut self, iterations: u32) -> Self {
        self.serial = iterations;
        self
    }
    /// Changes the grid (for kernels whose size is read from a uniform).
    pub fn set_workgroups(&mut self, workgroups: [u32; 3]) {
        self.workgroups = workgroups;
    }
}

/// Elements a strided batch touches: `count` runs of `len` elements, run i
/// starting at `offset + i·stride` (0 when there are none). Bounds checks of
/// kernels that read or write batched slices of larger buffers use it.
pub fn strided_span(count: usize, len: usize, offset: usize, stride: usize) -> usize {
    if count == 0 || len == 0 {
        0
    } else {
        offset + (count - 1) * stride + len
    }
}

/// Workgroups needed to cover `n` items with `per_group` items per workgroup.
pub fn groups_for(n: usize, per_group: usize) -> u32 {
    n.div_ceil(per_group.max(1)).max(1) as u32
}

/// A uniform buffer holding `value` (kernel parameters); rewrite it with
/// [`Gpu::write_uniform`].
pub fn uniform<T: bytemuck::Pod>(gpu: &Gpu, label: &str, value: &T) -> Buffer {
    use wgpu::util::DeviceExt;
    crate::gpu::counters::add_upload();
    let bytes = bytemuck::bytes_of(value);
    match gpu.wgpu() {
        Some(w) => Buffer::Wgpu(
            w.device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some(label),
                    contents: bytes,
                    // COPY_SRC: the twin check reads the parameters back.
                    usage: wgpu::BufferUsages::UNIFORM
                        | wgpu::BufferUsages::COPY_DST
                        | wgpu::BufferUsages::COPY_SRC,
                }),
        ),
        None => Buffer::Host(Arc::new(HostBuffer::from_bytes(bytes, bytes.len() as u64))),
    }
}

/// The entries of one WGSL module that bind the same buffers (an op's
/// passes, e.g. a backward's input and parameter passes): `dispatch`
/// compiles an entry (or takes it from the cache) and binds it to them.
pub struct SharedBindings<'a> {
    pub sources: &'static [&'static str],
    pub access: &'static [Access],
    /// The host version of each entry.
    pub host_for: fn(&str) -> HostFn,
    pub buffers: &'a [&'a Buffer],
}

impl SharedBindings<'_> {
    pub fn dispatch(&self, gpu: &Gpu, entry: &'static str, grid: [u32; 3]) -> Result<Dispatch> {
        let desc = KernelDesc::plain(entry, self.sources, self.access, (self.host_for)(entry));
        gpu.kernel(&desc)?.dispatch(gpu, entry, self.buffers, grid)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strided_span_counts_the_last_run_once() {
        assert_eq!(strided_span(0, 5, 3, 10), 0);
        assert_eq!(strided_span(3, 0, 3, 10), 0);
        assert_eq!(strided_span(1, 5, 3, 10), 8);
        // Runs at 2, 12, 22 of 4 elements each: the last ends at 26.
        assert_eq!(strided_span(3, 4, 2, 10), 26);
        assert_eq!((groups_for(0, 64), groups_for(65, 64)), (1, 2));
    }
}
