//! Compute kernels: WGSL compiled once per variant into a pipeline with an
//! explicit bind-group layout, and `Dispatch`es that bind buffers to it once
//! and are recorded as often as needed.
//!
//! Explicit layouts matter: wgpu's automatic layout drops bindings a shader
//! never reads, and a bind group that supplies them then fails to validate.

use std::borrow::Cow;
use std::sync::Arc;

use crate::error::{Error, Result};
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

/// Everything that defines one pipeline. The WGSL is the concatenation of
/// `sources` (a shared prelude, then the variant), from `include_str!`.
#[derive(Clone, Debug)]
pub struct KernelDesc {
    pub label: &'static str,
    pub sources: &'static [&'static str],
    pub entry: &'static str,
    pub bindings: &'static [Access],
    /// Values for the shader's `override` constants (a variant's tile shape, say).
    pub constants: Vec<(&'static str, f64)>,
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
    ) -> Self {
        KernelDesc {
            label: entry,
            sources,
            entry,
            bindings,
            constants: vec![],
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
    pipeline: wgpu::ComputePipeline,
    layout: wgpu::BindGroupLayout,
    bindings: &'static [Access],
}

impl Kernel {
    pub(crate) fn compile(gpu: &Gpu, desc: &KernelDesc) -> Result<Kernel> {
        let device = &gpu.device;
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
            Kernel {
                label: desc.label,
                pipeline,
                layout,
                bindings: desc.bindings,
            }
        })
    }

    pub fn label(&self) -> &'static str {
        self.label
    }

    pub(crate) fn pipeline(&self) -> &wgpu::ComputePipeline {
        &self.pipeline
    }

    /// Binds `buffers` (one per binding, in order) and fixes the grid: the
    /// result is recorded with [`crate::gpu::Recorder::dispatch`].
    pub fn dispatch(
        self: &Arc<Self>,
        gpu: &Gpu,
        label: impl Into<Cow<'static, str>>,
        buffers: &[&wgpu::Buffer],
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
        let entries: Vec<wgpu::BindGroupEntry> = buffers
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupEntry {
                binding: i as u32,
                resource: b.as_entire_binding(),
            })
            .collect();
        let context = format!("binding kernel {} ({label})", self.label);
        let bind_group = gpu.scoped(&context, || {
            gpu.device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some(&label),
                layout: &self.layout,
                entries: &entries,
            })
        })?;
        Ok(Dispatch {
            kernel: self.clone(),
            bind_group,
            workgroups,
            label,
        })
    }
}

/// A kernel with its buffers bound and its grid fixed, made once (outside the
/// hot loop) and recorded into any number of steps.
pub struct Dispatch {
    pub(crate) kernel: Arc<Kernel>,
    pub(crate) bind_group: wgpu::BindGroup,
    pub(crate) workgroups: [u32; 3],
    pub(crate) label: Cow<'static, str>,
}

impl Dispatch {
    pub fn label(&self) -> &str {
        &self.label
    }
    pub fn workgroups(&self) -> [u32; 3] {
        self.workgroups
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

/// A uniform buffer holding `value` (kernel parameters), written once.
pub fn uniform<T: bytemuck::Pod>(gpu: &Gpu, label: &str, value: &T) -> wgpu::Buffer {
    use wgpu::util::DeviceExt;
    crate::gpu::counters::add_upload();
    gpu.device
        .create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: bytemuck::bytes_of(value),
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        })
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
