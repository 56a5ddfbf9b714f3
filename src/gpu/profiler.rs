//! GPU time per labelled dispatch, from timestamp queries written at the start
//! and end of each dispatch's pass (when the adapter has TIMESTAMP_QUERY); on
//! the host device, the wall time of each dispatch's host function.

use std::collections::BTreeMap;
use std::fmt;

use crate::error::{Error, Result};
use crate::gpu::{counters, Gpu};

pub struct Profiler {
    /// The timestamp queries; `None` on the host.
    timer: Option<Timestamps>,
    capacity: u32,
    labels: Vec<String>,
    /// On the host: each labelled dispatch's time, filled at submit.
    host_ns: Vec<f64>,
}

struct Timestamps {
    queries: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    staging: wgpu::Buffer,
    period_ns: f64,
}

/// Time of one label, summed over its dispatches.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ProfileEntry {
    pub label: String,
    pub calls: u32,
    pub total_ns: f64,
    /// The label's FLOPs and bound storage bytes over its calls, when the
    /// step was traced (`ProfileReport::with_costs`); 0 otherwise.
    pub flops: u64,
    pub bytes: u64,
}

#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct ProfileReport {
    /// In order of first appearance.
    pub entries: Vec<ProfileEntry>,
    /// The peaks the achieved fractions are of, when known.
    pub peaks: Option<Peaks>,
}

/// A device's peak rates: what a breakdown's achieved fractions are of.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Peaks {
    pub gflops: f64,
    /// Memory bandwidth, GB/s (read + write).
    pub gbs: f64,
    /// Where the figures come from ("measured: …", "given").
    pub source: String,
}

impl ProfileReport {
    /// The FLOPs and bytes of a traced recording of the same step
    /// (`counters::trace`), summed per label, and the peaks to compare with.
    pub fn with_costs(mut self, costs: &[counters::DispatchCost], peaks: Option<Peaks>) -> Self {
        for e in &mut self.entries {
            for c in costs.iter().filter(|c| c.label == e.label) {
                e.flops += c.flops;
                e.bytes += c.bytes;
            }
        }
        self.peaks = peaks;
        self
    }

    pub fn total_ns(&self) -> f64 {
        self.entries.iter().map(|e| e.total_ns).sum()
    }
    pub fn get(&self, label: &str) -> Option<&ProfileEntry> {
        self.entries.iter().find(|e| e.label == label)
    }
}

impl fmt::Display for ProfileReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let costs = self.entries.iter().any(|e| e.flops > 0 || e.bytes > 0);
        if !costs {
            writeln!(f, "| dispatch | calls | GPU µs | share |")?;
            writeln!(f, "|---|---:|---:|---:|")?;
        } else {
            // Bytes bound are an upper bound of the traffic, so GB/s and its
            // share of the peak are upper bounds too.
            writeln!(f, "| dispatch | calls | GPU µs | share | GFLOP | GFLOP/s | of peak | MB bound | GB/s (≤) | of peak |")?;
            writeln!(f, "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")?;
        }
        let total = self.total_ns().max(1e-9);
        let share = |rate: f64, peak: Option<f64>| match peak {
            Some(p) if rate > 0.0 && p > 0.0 => format!("{:.0}%", 100.0 * rate / p),
            _ => "–".to_string(),
        };
        for e in &self.entries {
            write!(
                f,
                "| {} | {} | {:.1} | {:.1}% |",
                e.label,
                e.calls,
                e.total_ns / 1e3,
                100.0 * e.total_ns / total
            )?;
            if costs {
                let s = e.total_ns.max(1e-3) / 1e9;
                let (gflops, gbs) = (e.flops as f64 / 1e9 / s, e.bytes as f64 / 1e9 / s);
                write!(
                    f,
                    " {:.3} | {:.1} | {} | {:.1} | {:.1} | {} |",
                    e.flops as f64 / 1e9,
                    gflops,
                    share(gflops, self.peaks.as_ref().map(|p| p.gflops)),
                    e.bytes as f64 / 1e6,
                    gbs,
                    share(gbs, self.peaks.as_ref().map(|p| p.gbs)),
                )?;
            }
            writeln!(f)?;
        }
        writeln!(f, "| total | | {:.1} | |", total / 1e3)?;
        if let (true, Some(p)) = (costs, &self.peaks) {
            writeln!(
                f,
                "\nPeaks: {:.1} GFLOP/s, {:.1} GB/s ({}).",
                p.gflops, p.gbs, p.source
            )?;
        }
        Ok(())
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
        let Some(w) = gpu.wgpu() else {
            return Ok(Profiler {
                timer: None,
                capacity,
                labels: Vec::new(),
                host_ns: Vec::new(),
            });
        };
        let bytes = capacity as u64 * 2 * 8;
        let queries = w.device.create_query_set(&wgpu::QuerySetDescriptor {
            label: Some("profiler"),
            ty: wgpu::QueryType::Timestamp,
            count: capacity * 2,
        });
        let resolve = w.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("profiler resolve"),
            size: bytes,
            usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let staging = w.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("profiler staging"),
            size: bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Ok(Profiler {
            timer: Some(Timestamps {
                queries,
                resolve,
                staging,
                period_ns: w.queue.get_timestamp_period() as f64,
            }),
            capacity,
            labels: Vec::new(),
            host_ns: Vec::new(),
        })
    }

    pub(crate) fn begin_step(&mut self) {
        self.labels.clear();
        self.host_ns.clear();
    }

    /// On the host: the slot the next dispatch's time goes to, or `None` once full.
    pub(crate) fn next_host(&mut self, label: &str) -> Option<usize> {
        let i = self.labels.len();
        if i >= self.capacity as usize {
            return None;
        }
        self.labels.push(label.to_string());
        Some(i)
    }

    /// On the host, after the step ran: the measured times.
    pub(crate) fn record_host(&mut self, times: &[(usize, f64)]) {
        self.host_ns = vec![0.0; self.labels.len()];
        for &(i, ns) in times {
            if let Some(slot) = self.host_ns.get_mut(i) {
                *slot = ns;
            }
        }
    }

    /// Timestamp writes for the next dispatch, or `None` once the set is full
    /// (later dispatches then run untimed).
    pub(crate) fn next_writes(
        &mut self,
        label: &str,
    ) -> Option<wgpu::ComputePassTimestampWrites<'_>> {
        let i = self.labels.len() as u32;
        let timer = self.timer.as_ref()?;
        if i >= self.capacity {
            return None;
        }
        self.labels.push(label.to_string());
        Some(wgpu::ComputePassTimestampWrites {
            query_set: &timer.queries,
            beginning_of_pass_write_index: Some(2 * i),
            end_of_pass_write_index: Some(2 * i + 1),
        })
    }

    pub(crate) fn resolve(&self, encoder: &mut wgpu::CommandEncoder) {
        let n = self.labels.len() as u32 * 2;
        let Some(t) = &self.timer else { return };
        if n == 0 {
            return;
        }
        encoder.resolve_query_set(&t.queries, 0..n, &t.resolve, 0);
        encoder.copy_buffer_to_buffer(&t.resolve, 0, &t.staging, 0, Some(n as u64 * 8));
    }

    /// The times of the last profiled step; call after it has finished.
    pub fn report(&self, gpu: &Gpu) -> Result<ProfileReport> {
        let n = self.labels.len() as u64 * 2;
        if n == 0 {
            return Ok(ProfileReport::default());
        }
        let (Some(t), Some(w)) = (&self.timer, gpu.wgpu()) else {
            return Ok(summarise(&self.labels, |i| {
                self.host_ns.get(i).copied().unwrap_or(0.0)
            }));
        };
        let (tx, rx) = std::sync::mpsc::channel();
        t.staging
            .map_async(wgpu::MapMode::Read, 0..n * 8, move |r| {
                let _ = tx.send(r);
            });
        w.device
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
            let view = t
                .staging
                .get_mapped_range(0..n * 8)
                .map_err(|e| fail(e.to_string()))?;
            bytemuck::pod_collect_to_vec(&view[..])
        };
        t.staging.unmap();
        counters::add_readback();
        Ok(summarise(&self.labels, |i| {
            ticks[2 * i + 1].saturating_sub(ticks[2 * i]) as f64 * t.period_ns
        }))
    }
}

/// Sums the times `ns(i)` of dispatch i per label, in order of first appearance.
fn summarise(labels: &[String], ns: impl Fn(usize) -> f64) -> ProfileReport {
    {
        let mut order: Vec<String> = Vec::new();
        let mut by_label: BTreeMap<String, ProfileEntry> = BTreeMap::new();
        for (i, label) in labels.iter().enumerate() {
            let ns = ns(i);
            let e = by_label.entry(label.clone()).or_insert_with(|| {
                order.push(label.clone());
                ProfileEntry {
                    label: label.clone(),
                    calls: 0,
                    total_ns: 0.0,
                    flops: 0,
                    bytes: 0,
                }
            });
            e.calls += 1;
            e.total_ns += ns;
        }
        ProfileReport {
            entries: order
                .into_iter()
                .map(|l| by_label.remove(&l).expect("label seen"))
                .collect(),
            peaks: None,
        }
    }
}
