//! `avoid bench gemm`: GFLOP/s of the GEMM kernels at the shapes MπFormer
//! uses, beside the host GEMM's library (the `gemm` crate, one thread) and
//! `matrixmultiply`'s sgemm (the library it replaced, one thread), both
//! measured in the same run.

use std::fmt;

use crate::bench::{time_cpu, time_step};
use crate::error::Result;
use crate::gpu::gemm::{Gemm, GemmSpec, GemmTuning, GemmVariant};
use crate::gpu::{Gpu, GpuInfo, Profiler};

/// One benchmarked product: C (M×N) = A (M×K) · B (K×N).
#[derive(Clone, Copy, Debug)]
pub struct Shape {
    pub what: &'static str,
    pub m: usize,
    pub k: usize,
    pub n: usize,
}

const fn shape(what: &'static str, m: usize, k: usize, n: usize) -> Shape {
    Shape { what, m, k, n }
}

/// The GEMMs of one MπFormer forward at batch 1 (d 512, FF 2048, 100 tokens;
/// SA edges = centres × 64 neighbours), spec-models §1.2.
pub const MPIFORMER: &[Shape] = &[
    shape("joint token 7→512", 1, 7, 512),
    shape("SA1 layer 1, per source point", 6272, 7, 64),
    shape("SA1 layers 2-3, per edge", 1568 * 64, 64, 64),
    shape("SA2 layer 2, per edge", 392 * 64, 128, 128),
    shape("SA2 layer 3, per edge", 392 * 64, 128, 256),
    shape("SA3 layer 2, per edge", 98 * 64, 256, 512),
    shape("SA3 layer 3, per edge", 98 * 64, 512, 512),
    shape("attention q/k/v/out", 100, 512, 512),
    shape("FF up", 100, 512, 2048),
    shape("FF down", 100, 2048, 512),
    shape("action decoder 512→7", 1, 512, 7),
];

/// A short set for smoke runs (`--quick`).
pub const QUICK: &[Shape] = &[
    shape("joint token 7→512", 1, 7, 512),
    shape("SA1 layer 1, per source point", 6272, 7, 64),
    shape("FF up", 100, 512, 2048),
];

#[derive(Clone, Debug, serde::Serialize)]
pub struct Row {
    pub what: String,
    pub m: usize,
    pub k: usize,
    pub n: usize,
    pub variant: GemmVariant,
    /// Median wall time of record + submit + wait, ms.
    pub gpu_wall_ms: f64,
    /// Median GPU time from timestamp queries, ms (when the adapter has them).
    pub gpu_kernel_ms: Option<f64>,
    pub gpu_gflops: f64,
    pub cpu_ms: f64,
    pub cpu_gflops: f64,
    /// The same product by `matrixmultiply`'s sgemm, one thread.
    pub matrixmultiply_gflops: f64,
    /// max |gpu − cpu| / max |cpu|.
    pub max_rel_err: f64,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    pub adapter: GpuInfo,
    pub reps: usize,
    pub rows: Vec<Row>,
}

pub struct Options {
    pub reps: usize,
    pub shapes: &'static [Shape],
}

impl Default for Options {
    fn default() -> Self {
        Options {
            reps: 5,
            shapes: MPIFORMER,
        }
    }
}

/// Benchmarks every shape with every variant its layout allows (so a faster
/// variant is shown beside the one it would replace).
pub fn run(gpu: &Gpu, opts: &Options, mut progress: impl FnMut(&Shape)) -> Result<Report> {
    let mut rows = Vec::new();
    let mut profiler = if gpu.has_timestamps() {
        Some(Profiler::new(gpu, 1)?)
    } else {
        None
    };
    let reps = opts.reps.max(1);
    for (i, s) in opts.shapes.iter().enumerate() {
        progress(s);
        let mut rng = crate::testing::rng(1000 + i as u64);
        let a = crate::testing::uniform(&mut rng, s.m * s.k, -1.0, 1.0);
        let b = crate::testing::uniform(&mut rng, s.k * s.n, -1.0, 1.0);
        let (want, cpu_s) = time_cpu_gemm(s, &a, &b, reps, CPU_SGEMM);
        let (_, mm_s) = time_cpu_gemm(s, &a, &b, reps, MATRIXMULTIPLY_SGEMM);
        let spec = GemmSpec::new(s.m, s.k, s.n);
        let variants: &[GemmVariant] = if spec.fits_vec4() {
            &[GemmVariant::Vec4, GemmVariant::Strided]
        } else {
            &[GemmVariant::Strided]
        };
        for &variant in variants {
            let (got, wall, kernel) =
                time_gpu(gpu, spec, variant, &a, &b, reps, profiler.as_mut())?;
            let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-30);
            let max_err = got
                .iter()
                .zip(&want)
                .fold(0.0f32, |m, (g, w)| m.max((g - w).abs()));
            rows.push(Row {
                what: s.what.to_string(),
                m: s.m,
                k: s.k,
                n: s.n,
                variant,
                gpu_wall_ms: wall * 1e3,
                gpu_kernel_ms: kernel.map(|k| k * 1e3),
                gpu_gflops: spec.flops() / kernel.unwrap_or(wall) / 1e9,
                cpu_ms: cpu_s * 1e3,
                cpu_gflops: spec.flops() / cpu_s / 1e9,
                matrixmultiply_gflops: spec.flops() / mm_s / 1e9,
                max_rel_err: (max_err / scale) as f64,
            });
        }
    }
    Ok(Report {
        adapter: GpuInfo::of(gpu),
        reps,
        rows,
    })
}

/// Result, median wall seconds and median kernel seconds (from timestamps).
fn time_gpu(
    gpu: &Gpu,
    spec: GemmSpec,
    variant: GemmVariant,
    a: &[f32],
    b: &[f32],
    reps: usize,
    profiler: Option<&mut Profiler>,
) -> Result<(Vec<f32>, f64, Option<f64>)> {
    let ga = gpu.tensor("a", &[spec.m, spec.k], a)?;
    let gb = gpu.tensor("b", &[spec.k, spec.n], b)?;
    let gc = gpu.zeros::<f32>("c", &[spec.m, spec.n]);
    let gemm = Gemm::with_variant(
        gpu,
        spec,
        variant,
        GemmTuning::for_gpu(gpu),
        &ga,
        &gb,
        None,
        &gc,
    )?;

    let times = time_step(gpu, reps, profiler, &|rec| gemm.record(rec))?;
    Ok((gpu.read(&gc)?, times.wall_s, times.kernel_s()))
}

/// An sgemm-shaped product (both libraries share matrixmultiply's signature).
type Sgemm = unsafe fn(
    usize,
    usize,
    usize,
    f32,
    *const f32,
    isize,
    isize,
    *const f32,
    isize,
    isize,
    f32,
    *mut f32,
    isize,
    isize,
);

/// The host GEMM's library (the `gemm` crate) and the one it replaced.
const CPU_SGEMM: Sgemm = crate::gpu::gemm::cpu_sgemm::sgemm;
const MATRIXMULTIPLY_SGEMM: Sgemm = matrixmultiply::sgemm;

fn time_cpu_gemm(s: &Shape, a: &[f32], b: &[f32], reps: usize, sgemm: Sgemm) -> (Vec<f32>, f64) {
    let mut c = vec![0.0f32; s.m * s.n];
    // SAFETY: a, b and c are row-major M×K, K×N and M×N slices of exactly those sizes.
    let t = time_cpu(reps, || unsafe {
        sgemm(
            s.m,
            s.k,
            s.n,
            1.0,
            a.as_ptr(),
            s.k as isize,
            1,
            b.as_ptr(),
            s.n as isize,
            1,
            0.0,
            c.as_mut_ptr(),
            s.n as isize,
            1,
        )
    });
    (c, t)
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "GEMM on {} ({}, {}), median of {} runs; GPU GFLOP/s from {} time; CPU = the host GEMM's library (gemm crate), 1 thread; matrixmultiply's sgemm beside it.\n",
            self.adapter.name,
            self.adapter.backend,
            self.adapter.driver_info,
            self.reps,
            if self.rows.iter().any(|r| r.gpu_kernel_ms.is_some()) { "timestamp (kernel)" } else { "wall" }
        )?;
        writeln!(f, "| product | M×K×N | variant | GPU wall ms | GPU kernel ms | GPU GFLOP/s | CPU ms | CPU GFLOP/s | matrixmultiply GFLOP/s | max rel err |")?;
        writeln!(f, "|---|---|---|---:|---:|---:|---:|---:|---:|---:|")?;
        for r in &self.rows {
            writeln!(
                f,
                "| {} | {}×{}×{} | {:?} | {:.3} | {} | {:.2} | {:.3} | {:.2} | {:.2} | {:.1e} |",
                r.what,
                r.m,
                r.k,
                r.n,
                r.variant,
                r.gpu_wall_ms,
                r.gpu_kernel_ms
                    .map_or("–".to_string(), |k| format!("{k:.3}")),
                r.gpu_gflops,
                r.cpu_ms,
                r.cpu_gflops,
                r.matrixmultiply_gflops,
                r.max_rel_err
            )?;
        }
        Ok(())
    }
}
