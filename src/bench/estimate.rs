//! `avoid bench estimate`: what a batch-1 policy step of each model would
//! take on a GPU we cannot run on, from a cost model of its dispatches. One
//! step of each model is recorded (on any device: only what is recorded is
//! used) with `counters::trace`; each dispatch costs
//!
//!   max(FLOPs / peak, bytes / bandwidth) + launch + serial · t_iter
//!
//! — the roofline of its arithmetic and of the storage it binds (an upper
//! bound of its traffic: weights that stay in L2 make it pessimistic), a
//! fixed cost per dispatch, and its chain of dependent barrier-separated
//! iterations (FPS: one per sample) that no parallelism hides. The figures
//! are flags; the defaults are an H100 SXM's, and the result is an
//! estimate, labelled as one.

use std::collections::BTreeMap;
use std::fmt;

use crate::error::Result;
use crate::gpu::counters::{self, DispatchCost};
use crate::gpu::Gpu;
use crate::model::any::NetWeights;
use crate::model::config::MpiFormerConfig;
use crate::model::mpinets::{MpiNetsConfig, MpiNetsWeights};
use crate::model::weights::MpiFormerWeights;
use crate::policy::{Observation, Policy};

/// The device the estimate is for.
#[derive(Clone, Debug, serde::Serialize)]
pub struct DeviceFigures {
    pub name: String,
    /// FP32 (non-tensor-core) peak, GFLOP/s.
    pub peak_gflops: f64,
    /// Memory bandwidth, GB/s.
    pub bandwidth_gbs: f64,
    /// Fixed cost of one dispatch, µs.
    pub launch_us: f64,
    /// One dependent iteration ending in a workgroup-wide reduction, µs.
    pub iteration_us: f64,
    /// The share of both peaks our kernels reach (1: the roofline itself).
    pub efficiency: f64,
    /// Streaming multiprocessors (compute units): a dispatch of fewer
    /// workgroups reaches that share of the peaks only.
    pub sms: u32,
}

impl DeviceFigures {
    /// NVIDIA H100 SXM5: 67 TFLOP/s FP32 and 3.35 TB/s HBM3 (NVIDIA's H100
    /// datasheet); 3 µs per dispatch and 0.25 µs per FPS pick are this
    /// project's assumptions (a kernel launch on NVIDIA costs 2–5 µs; a
    /// pick is a 256-lane update and an 8-level tree reduction, a few
    /// hundred cycles at ~1.8 GHz), to be replaced by measurements; so is
    /// the 25 % of peak assumed for hand-written WGSL without tensor cores
    /// (our GEMMs reach ~10 % of a CPU's peak on lavapipe); 132 SMs.
    pub fn h100() -> Self {
        DeviceFigures {
            name: "H100 SXM (datasheet peaks; launch and iteration costs assumed)".into(),
            peak_gflops: 67_000.0,
            bandwidth_gbs: 3_350.0,
            launch_us: 3.0,
            iteration_us: 0.25,
            efficiency: 0.25,
            sms: 132,
        }
    }
}

/// The dispatches of one label, and what the model says they cost.
#[derive(Clone, Debug, serde::Serialize)]
pub struct LabelCost {
    pub label: String,
    pub calls: usize,
    pub gflop: f64,
    pub mbytes: f64,
    pub serial: u64,
    pub roofline_us: f64,
    pub launch_us: f64,
    pub serial_us: f64,
}

impl LabelCost {
    pub fn total_us(&self) -> f64 {
        self.roofline_us + self.launch_us + self.serial_us
    }
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct ModelEstimate {
    pub model: String,
    pub dispatches: usize,
    /// Slowest first.
    pub labels: Vec<LabelCost>,
}

impl ModelEstimate {
    fn sum(&self, f: impl Fn(&LabelCost) -> f64) -> f64 {
        self.labels.iter().map(f).sum()
    }
    pub fn total_ms(&self) -> f64 {
        self.sum(LabelCost::total_us) / 1e3
    }
    pub fn hz(&self) -> f64 {
        1e3 / self.total_ms()
    }
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    pub device: DeviceFigures,
    pub recorded_on: String,
    pub models: Vec<ModelEstimate>,
}

/// The cost of every dispatch of `trace`, grouped by label.
pub fn estimate(model: &str, trace: &[DispatchCost], d: &DeviceFigures) -> ModelEstimate {
    let mut by: BTreeMap<&str, LabelCost> = BTreeMap::new();
    for c in trace {
        let e = by.entry(&c.label).or_insert_with(|| LabelCost {
            label: c.label.clone(),
            calls: 0,
            gflop: 0.0,
            mbytes: 0.0,
            serial: 0,
            roofline_us: 0.0,
            launch_us: 0.0,
            serial_us: 0.0,
        });
        // One workgroup per SM at most is assumed busy: a grid of 2
        // workgroups reaches 2/132 of the peaks.
        let occupancy = (c.workgroups as f64 / d.sms.max(1) as f64).min(1.0);
        let share = d.efficiency * occupancy;
        let compute_us = c.flops as f64 / (share * d.peak_gflops * 1e3);
        let memory_us = c.bytes as f64 / (share * d.bandwidth_gbs * 1e3);
        e.calls += 1;
        e.gflop += c.flops as f64 / 1e9;
        e.mbytes += c.bytes as f64 / 1e6;
        e.serial += c.serial as u64;
        e.roofline_us += compute_us.max(memory_us);
        e.launch_us += d.launch_us;
        e.serial_us += c.serial as f64 * d.iteration_us;
    }
    let mut labels: Vec<LabelCost> = by.into_values().collect();
    labels.sort_by(|a, b| b.total_us().total_cmp(&a.total_us()));
    ModelEstimate {
        model: model.into(),
        dispatches: trace.len(),
        labels,
    }
}

/// Records one batch-1 step of each of the paper's models on `gpu` (the
/// host is fine: only the recording is used) and estimates it on `device`.
pub fn run(gpu: &Gpu, device: &DeviceFigures) -> Result<Report> {
    let robot = crate::robot::Robot::panda()?;
    let mut rng = crate::testing::rng(9);
    let former = MpiFormerWeights::random(MpiFormerConfig::default(), &mut rng)?;
    let nets = MpiNetsWeights::random(MpiNetsConfig::default(), &mut rng)?;
    let nets_points = nets.config.obstacle_points;
    let mut models = Vec::new();
    for (name, weights, obstacles) in [
        (
            "MπFormer (paper)",
            &former as &dyn NetWeights,
            former.config.obstacle_points,
        ),
        ("MπNets (paper)", &nets as &dyn NetWeights, nets_points),
    ] {
        let scene = crate::bench::policy::BenchScene::new(obstacles)?;
        let mut policy = Policy::new(gpu, weights, &robot, 1)?;
        let obs = Observation {
            q: &robot.neutral,
            target: scene.target,
            obstacle_points: &scene.obstacles,
        };
        // Once to build everything lazily made (and count this scene's real
        // SA edges, which the packed edge products run over), then the step
        // that is traced.
        policy.step(gpu, &[obs])?;
        policy.net.count_edges(gpu)?;
        let (stepped, trace) = counters::trace(|| policy.step(gpu, &[obs]));
        stepped?;
        models.push(estimate(name, &trace, device));
    }
    Ok(Report {
        device: device.clone(),
        recorded_on: gpu.adapter_info().name,
        models,
    })
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let d = &self.device;
        writeln!(
            f,
            "ESTIMATE (not a measurement) of a batch-1 policy step on {}: {:.0} GFLOP/s, {:.0} GB/s, {:.0} % of both reached by a grid filling its {} SMs, {} µs per dispatch, {} µs per dependent iteration; dispatches recorded on {}.\n",
            d.name, d.peak_gflops, d.bandwidth_gbs, 100.0 * d.efficiency, d.sms, d.launch_us, d.iteration_us, self.recorded_on
        )?;
        writeln!(f, "| model | dispatches | GFLOP | MB bound | serial iterations | roofline ms | launch ms | serial ms | estimate ms | Hz |")?;
        writeln!(f, "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")?;
        for m in &self.models {
            writeln!(
                f,
                "| {} | {} | {:.2} | {:.1} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.0} |",
                m.model,
                m.dispatches,
                m.sum(|l| l.gflop),
                m.sum(|l| l.mbytes),
                m.labels.iter().map(|l| l.serial).sum::<u64>(),
                m.sum(|l| l.roofline_us) / 1e3,
                m.sum(|l| l.launch_us) / 1e3,
                m.sum(|l| l.serial_us) / 1e3,
                m.total_ms(),
                m.hz()
            )?;
        }
        if let [a, b] = &self.models[..] {
            writeln!(f, "\nMπFormer / MπNets time: {:.2} (goal ≤ 3; paper 4.5 on an RTX 4090). Goals: MπFormer ≥ 300 Hz ({}), MπNets ≥ 1000 Hz ({}).",
                a.total_ms() / b.total_ms(),
                if a.hz() >= 300.0 { "within the estimate" } else { "not within the estimate" },
                if b.hz() >= 1000.0 { "within the estimate" } else { "not within the estimate" })?;
        }
        for m in &self.models {
            writeln!(
                f,
                "\n{}: the dispatches that bound it (slowest first)\n",
                m.model
            )?;
            writeln!(f, "| dispatch | calls | GFLOP | MB bound | serial | roofline µs | launch µs | serial µs | estimate µs |")?;
            writeln!(f, "|---|---:|---:|---:|---:|---:|---:|---:|---:|")?;
            for l in m.labels.iter().take(12) {
                writeln!(
                    f,
                    "| {} | {} | {:.3} | {:.2} | {} | {:.1} | {:.1} | {:.1} | {:.1} |",
                    l.label,
                    l.calls,
                    l.gflop,
                    l.mbytes,
                    l.serial,
                    l.roofline_us,
                    l.launch_us,
                    l.serial_us,
                    l.total_us()
                )?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_term_of_the_model_counts_where_it_should() {
        let d = DeviceFigures {
            name: "test".into(),
            peak_gflops: 1000.0,
            bandwidth_gbs: 100.0,
            launch_us: 2.0,
            iteration_us: 0.5,
            efficiency: 1.0,
            sms: 1,
        };
        let c = |label: &str, flops, bytes, serial| DispatchCost {
            label: label.into(),
            flops,
            bytes,
            serial,
            workgroups: 1,
        };
        // 1 GFLOP at 1000 GFLOP/s = 1000 µs (compute-bound); 1 MB at 100 GB/s = 10 µs.
        let trace = [
            c("gemm", 1_000_000_000, 1_000_000, 0),
            c("fps", 0, 1_000_000, 100),
            c("gemm", 0, 0, 0),
        ];
        let half = estimate(
            "m",
            &trace,
            &DeviceFigures {
                efficiency: 0.5,
                ..d.clone()
            },
        );
        let m = estimate("m", &trace, &d);
        assert_eq!(m.dispatches, 3);
        assert!(
            (half.labels[0].roofline_us - 2000.0).abs() < 1e-9,
            "half the peak, twice the time"
        );
        let gemm = m.labels.iter().find(|l| l.label == "gemm").unwrap();
        assert_eq!(gemm.calls, 2);
        assert!((gemm.roofline_us - 1000.0).abs() < 1e-9 && (gemm.launch_us - 4.0).abs() < 1e-9);
        let fps = m.labels.iter().find(|l| l.label == "fps").unwrap();
        assert!((fps.roofline_us - 10.0).abs() < 1e-9 && (fps.serial_us - 50.0).abs() < 1e-9);
        assert_eq!(m.labels[0].label, "gemm", "slowest first");
        assert!((m.total_ms() - (1004.0 + 62.0) / 1e3).abs() < 1e-12);
        // A grid of one workgroup on a 4-SM device reaches a quarter of the peaks.
        let wide = estimate(
            "m",
            &trace[..1],
            &DeviceFigures {
                sms: 4,
                ..d.clone()
            },
        );
        assert!((wide.labels[0].roofline_us - 4000.0).abs() < 1e-9);
    }
}
