//! A device's peak rates for the per-dispatch breakdowns of `bench policy`
//! and `bench hz`: given by flags (a datasheet's figures), or measured here —
//! the GEMM rate of a 1024³ product and the bandwidth of a 64 MiB buffer
//! copy on the same device. Measured peaks are what this engine reaches at
//! its best, not the hardware's ceiling: a dispatch near 100 % is as fast as
//! our best kernel, not necessarily as fast as the chip.

use crate::bench::time_step;
use crate::error::Result;
use crate::gpu::gemm::{Gemm, GemmSpec};
use crate::gpu::{Gpu, Peaks, ProfileReport, Profiler};

/// Side of the square product timed for the GEMM peak.
const GEMM_SIDE: usize = 1024;
/// Floats copied for the bandwidth peak (64 MiB).
const COPY_FLOATS: usize = 16 << 20;
const REPS: usize = 3;

/// The peaks given on the command line, if both are.
pub fn given(gflops: Option<f64>, gbs: Option<f64>) -> Option<Peaks> {
    Some(Peaks {
        gflops: gflops?,
        gbs: gbs?,
        source: "given".into(),
    })
}

/// `report` with the peaks to compare with: `given`, else measured on
/// `gpu` (a failed measurement leaves the fractions out, not the report).
pub fn attach(
    report: Option<ProfileReport>,
    gpu: &Gpu,
    given: &Option<Peaks>,
) -> Option<ProfileReport> {
    let mut report = report?;
    report.peaks = given.clone().or_else(|| measure(gpu).ok());
    Some(report)
}

/// Measures both peaks on `gpu` (about a second on a CPU).
pub fn measure(gpu: &Gpu) -> Result<Peaks> {
    let mut profiler = if gpu.has_timestamps() {
        Some(Profiler::new(gpu, 1)?)
    } else {
        None
    };
    let n = GEMM_SIDE;
    let spec = GemmSpec::new(n, n, n);
    let mut rng = crate::testing::rng(77);
    let a = gpu.tensor(
        "peak a",
        &[n, n],
        &crate::testing::uniform(&mut rng, n * n, -1.0, 1.0),
    )?;
    let b = gpu.tensor(
        "peak b",
        &[n, n],
        &crate::testing::uniform(&mut rng, n * n, -1.0, 1.0),
    )?;
    let c = gpu.zeros::<f32>("peak c", &[n, n]);
    let gemm = Gemm::new(gpu, spec, &a, &b, None, &c)?;
    let t = time_step(gpu, REPS, profiler.as_mut(), &|rec| gemm.record(rec))?;
    let gemm_s = t.kernel_s().unwrap_or(t.wall_s);

    let src = gpu.zeros::<f32>("peak copy src", &[COPY_FLOATS]);
    let dst = gpu.zeros::<f32>("peak copy dst", &[COPY_FLOATS]);
    let copy = |rec: &mut crate::gpu::Recorder| {
        rec.copy(&src, &dst).expect("same-sized tensors");
    };
    let t = time_step(gpu, REPS, None, &copy)?;
    let moved = 2.0 * (COPY_FLOATS * 4) as f64; // read + write
    Ok(Peaks {
        gflops: spec.flops() / gemm_s / 1e9,
        gbs: moved / t.wall_s / 1e9,
        source: format!(
            "measured here: a {n}³ GEMM and a {} MiB buffer copy, best of our kernels, not the hardware's ceiling",
            (COPY_FLOATS * 4) >> 20
        ),
    })
}
