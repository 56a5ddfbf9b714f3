//! GPU time per labelled dispatch, from timestamp queries written at the start
//! and end of each dispatch's pass (when the adapter has TIMESTAMP_QUERY).

use std::collections::BTreeMap;
use std::fmt;

use crate::error::{Error, Result};
use crate::gpu::{counters, Gpu};

pub struct Profiler {
    queries: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    staging: wgpu::Buffer,
    capacity: u32,
    labels: Vec<String>,
    period_ns: f64,
}

/// Time of one label, summed over its dispatches.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ProfileEntry {
    pub label: String,
    pub calls: u32,
    pub total_ns: f64,
}

#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct ProfileReport {
    /// In order of first appearance.
    pub entries: Vec<ProfileEntry>,
}

impl ProfileReport {
    pub fn total_ns(&self) -> f64 {
        self.entries.iter().map(|e| e.total_ns).sum()
    }
    pub fn get(&self, label: &str) -> Option<&ProfileEntry> {
        self.entries.iter().find(|e| e.label == label)
    }
}

impl fmt::Display for ProfileReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "| dispatch | calls | GPU µs | share |")?;
        writeln!(f, "|---|---:|---:|---:|")?;
        let total = self.total_ns().max(1e-9);
        for e in &self.entries {
            writeln!(
                f,
                "| {} | {} | {:.1} | {:.1}% |",
                e.label,
                e.calls,
                e.total_ns / 1e3,
                100.0 * e.total_ns / total
            )?;
        }
        writeln!(f, "| total | | {:.1} | |", total / 1e3)
    }
}

impl Profiler {
    /// A profiler for steps of at most `max_dispatches` dispatches.
    pub fn new(gpu: &Gpu, max_dispatches: u32) -> Result<Self> {
        if !gpu.has_timestamps() {
            return Err(Error::Unsupported {
                feature: "TIMESTAMP_QUERY".into(),
                why: format!("{} cannot time dispatches", gpu.adapter_info().name),
            });
        }
        // wgpu caps a query set at 4096 queries, two per dispatch.
        let capacity = max_dispatches.clamp(1, 2048);
        let bytes = capacity as u64 * 2 * 8;
        let queries = gpu.device.create_query_set(&wgpu::QuerySetDescriptor {
            label: Some("profiler"),
            ty: wgpu::QueryType::Timestamp,
            count: capacity * 2,
        });
        let resolve = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("profiler resolve"),
            size: bytes,
            usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let staging = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("profiler staging"),
            size: bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Ok(Profiler {
            queries,
            resolve,
            staging,
            capacity,
            labels: Vec::new(),
            period_ns: gpu.queue.get_timestamp_period() as f64,
        })
    }

    pub(crate) fn begin_step(&mut self) {
        self.labels.clear();
    }

    /// Timestamp writes for the next dispatch, or `None` once the set is full
    /// (later dispatches then run untimed).
    pub(crate) fn next_writes(
        &mut self,
        label: &str,
    ) -> Option<wgpu::ComputePassTimestampWrites<'_>> {
        let i = self.labels.len() as u32;
        if i >= self.capacity {
            return None;
        }
        self.labels.push(label.to_string());
        Some(wgpu::ComputePassTimestampWrites {
            query_set: &self.queries,
            beginning_of_pass_write_index: Some(2 * i),
            end_of_pass_write_index: Some(2 * i + 1),
        })
    }

    pub(crate) fn resolve(&self, encoder: &mut wgpu::CommandEncoder) {
        let n = self.labels.len() as u32 * 2;
        if n == 0 {
            return;
        }
        encoder.resolve_query_set(&self.queries, 0..n, &self.resolve, 0);
        encoder.copy_buffer_to_buffer(&self.resolve, 0, &self.staging, 0, Some(n as u64 * 8));
    }

    /// The times of the last profiled step; call after it has finished.
    pub fn report(&self, gpu: &Gpu) -> Result<ProfileReport> {
        let n = self.labels.len() as u64 * 2;
        if n == 0 {
            return Ok(ProfileReport::default());
        }
        let (tx, rx) = std::sync::mpsc::channel();
        self.staging
            .map_async(wgpu::MapMode::Read, 0..n * 8, move |r| {
                let _ = tx.send(r);
            });
        gpu.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::Device(e.to_string()))?;
        let fail = |m: String| Error::Readback {
            what: "timestamps".into(),
            message: m,
        };
        rx.recv()
            .map_err(|e| fail(e.to_string()))?
            .map_err(|e| fail(e.to_string()))?;
        let ticks: Vec<u64> = {
            let view = self
                .staging
                .get_mapped_range(0..n * 8)
                .map_err(|e| fail(e.to_string()))?;
            bytemuck::pod_collect_to_vec(&view[..])
        };
        self.staging.unmap();
        counters::add_readback();

        let mut order: Vec<String> = Vec::new();
        let mut by_label: BTreeMap<String, ProfileEntry> = BTreeMap::new();
        for (i, label) in self.labels.iter().enumerate() {
            let ns = ticks[2 * i + 1].saturating_sub(ticks[2 * i]) as f64 * self.period_ns;
            let e = by_label.entry(label.clone()).or_insert_with(|| {
                order.push(label.clone());
                ProfileEntry {
                    label: label.clone(),
                    calls: 0,
                    total_ns: 0.0,
                }
            });
            e.calls += 1;
            e.total_ns += ns;
        }
        Ok(ProfileReport {
            entries: order
                .into_iter()
                .map(|l| by_label.remove(&l).expect("label seen"))
                .collect(),
        })
    }
}
