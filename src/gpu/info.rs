//! What `avoid info` reports: the chosen adapter, the features and limits that
//! matter for compute, and every adapter the machine shows.

use std::fmt;

use crate::gpu::Gpu;

#[derive(Clone, Debug, serde::Serialize)]
pub struct GpuInfo {
    pub name: String,
    pub backend: String,
    pub device_type: String,
    pub driver: String,
    pub driver_info: String,
    pub vendor: u32,
    pub device: u32,
    pub subgroup_sizes: (u32, u32),
    /// Compute-relevant features, each with whether the device has it enabled.
    pub features: Vec<(String, bool)>,
    /// Compute-relevant limits of the opened device.
    pub limits: Vec<(String, u64)>,
}

const FEATURES: &[(&str, wgpu::Features)] = &[
    ("TIMESTAMP_QUERY", wgpu::Features::TIMESTAMP_QUERY),
    (
        "TIMESTAMP_QUERY_INSIDE_ENCODERS",
        wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS,
    ),
    ("SUBGROUP", wgpu::Features::SUBGROUP),
    ("SHADER_F16", wgpu::Features::SHADER_F16),
    (
        "SHADER_FLOAT32_ATOMIC",
        wgpu::Features::SHADER_FLOAT32_ATOMIC,
    ),
];

impl GpuInfo {
    /// One line for report headers: "name (backend, device type)".
    pub fn summary(&self) -> String {
        format!("{} ({}, {})", self.name, self.backend, self.device_type)
    }

    pub fn of(gpu: &Gpu) -> Self {
        let info = gpu.adapter_info();
        let offered = gpu.adapter().map_or(gpu.features(), |a| a.features());
        let enabled = gpu.features();
        let l = gpu.limits();
        let limits = vec![
            (
                "max_storage_buffer_binding_size",
                l.max_storage_buffer_binding_size,
            ),
            ("max_buffer_size", l.max_buffer_size),
            (
                "max_storage_buffers_per_shader_stage",
                l.max_storage_buffers_per_shader_stage as u64,
            ),
            (
                "max_uniform_buffer_binding_size",
                l.max_uniform_buffer_binding_size,
            ),
            (
                "max_compute_workgroup_storage_size",
                l.max_compute_workgroup_storage_size as u64,
            ),
            (
                "max_compute_invocations_per_workgroup",
                l.max_compute_invocations_per_workgroup as u64,
            ),
            (
                "max_compute_workgroup_size_x",
                l.max_compute_workgroup_size_x as u64,
            ),
            (
                "max_compute_workgroups_per_dimension",
                l.max_compute_workgroups_per_dimension as u64,
            ),
            (
                "min_storage_buffer_offset_alignment",
                l.min_storage_buffer_offset_alignment as u64,
            ),
        ];
        GpuInfo {
            name: info.name.clone(),
            backend: format!("{:?}", info.backend),
            device_type: format!("{:?}", info.device_type),
            driver: info.driver.clone(),
            driver_info: info.driver_info.clone(),
            vendor: info.vendor,
            device: info.device,
            subgroup_sizes: (info.subgroup_min_size, info.subgroup_max_size),
            features: FEATURES
                .iter()
                .filter(|(_, f)| offered.contains(*f))
                .map(|(n, f)| (n.to_string(), enabled.contains(*f)))
                .collect(),
            limits: limits
                .into_iter()
                .map(|(n, v)| (n.to_string(), v))
                .collect(),
        }
    }
}

impl fmt::Display for GpuInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "| adapter | {} |", self.name)?;
        writeln!(f, "|---|---|")?;
        writeln!(f, "| backend | {} |", self.backend)?;
        writeln!(f, "| device type | {} |", self.device_type)?;
        writeln!(f, "| driver | {} {} |", self.driver, self.driver_info)?;
        writeln!(
            f,
            "| vendor / device | {:#06x} / {:#06x} |",
            self.vendor, self.device
        )?;
        writeln!(
            f,
            "| subgroup size | {}..{} |",
            self.subgroup_sizes.0, self.subgroup_sizes.1
        )?;
        for (name, on) in &self.features {
            writeln!(
                f,
                "| {name} | {} |",
                if *on { "enabled" } else { "offered" }
            )?;
        }
        for (name, v) in &self.limits {
            writeln!(f, "| {name} | {v} |")?;
        }
        Ok(())
    }
}

/// One line for every adapter on every backend (GL included), for diagnosis.
pub fn list_adapters() -> Vec<String> {
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
        backends: wgpu::Backends::all(),
        ..wgpu::InstanceDescriptor::new_without_display_handle()
    });
    pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()))
        .iter()
        .map(|a| crate::gpu::describe_adapter(&a.get_info()))
        .collect()
}
