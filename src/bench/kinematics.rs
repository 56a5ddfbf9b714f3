//! `avoid bench kinematics`: batched FK + sphere centres + the 2048-point robot
//! cloud for B configurations, and batched collision checks per second, beside
//! the f64 CPU reference measured in the same run.
//!
//! Large batches are split into chunks whose point cloud fits one storage
//! binding (128 MiB on lavapipe); all chunks are recorded into one submit.

use std::fmt;
use std::time::Instant;

use crate::bench::{median, time_cpu, time_step};
use crate::error::Result;
use crate::gpu::{Dispatch, Gpu, GpuInfo, Profiler, Recorder};
use crate::robot::ik::random_configuration;
use crate::robot::kinematics::{FkStep, GpuRobot};
use crate::robot::Robot;
use crate::scene::collision::{CollisionCheck, CollisionRule};
use crate::scene::env::cubby::CubbyParams;

#[derive(Clone, Debug, serde::Serialize)]
pub struct Row {
    pub what: String,
    pub batch: usize,
    pub chunks: usize,
    pub gpu_wall_ms: f64,
    pub gpu_kernel_ms: Option<f64>,
    /// Kernel time of the FK dispatches alone (frames only), ms.
    pub fk_kernel_ms: Option<f64>,
    pub configs_per_s: f64,
    /// The same work on the CPU (f64, one thread), median ms.
    pub cpu_ms: f64,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    /// `Robot::describe`.
    pub robot: String,
    pub adapter: GpuInfo,
    pub reps: usize,
    pub rows: Vec<Row>,
}

pub struct Options {
    pub reps: usize,
    pub batches: Vec<usize>,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            reps: 5,
            batches: vec![1, 1024, 16384],
        }
    }
}

/// One chunk: FK, then spheres and robot points placed on its frames.
struct Chunk {
    fk: FkStep,
    dispatches: Vec<Dispatch>,
    _outputs: (crate::gpu::GpuTensor<f32>, crate::gpu::GpuTensor<f32>),
}

pub fn run(
    gpu: &Gpu,
    robot: &Robot,
    opts: &Options,
    mut progress: impl FnMut(&str),
) -> Result<Report> {
    let gr = GpuRobot::new(gpu, &robot)?;
    let points = gr.upload_points(gpu, &robot.points.robot, 0.0)?;
    let spheres = gr.upload_spheres(gpu, &robot.spheres.scene)?;
    let (np, ns) = (points.len(), spheres.len());
    let max_binding = gpu.limits().max_storage_buffer_binding_size as usize;
    let max_chunk = (max_binding / (np * 16)).max(1);
    let mut rng = crate::testing::rng(7);
    let limits = robot.real_limits.clone();
    let mut rows = Vec::new();
    let mut profiler = if gpu.has_timestamps() {
        Some(Profiler::new(gpu, 2048)?)
    } else {
        None
    };

    for &batch in &opts.batches {
        progress(&format!("FK + spheres + points, B = {batch}"));
        let q: Vec<f64> = (0..batch)
            .flat_map(|_| random_configuration(&limits, &mut rng))
            .collect();
        // The largest power of two whose cloud fits one binding.
        let chunk = batch.min(1 << (usize::BITS - 1 - max_chunk.leading_zeros()));
        let mut chunks = Vec::new();
        for start in (0..batch).step_by(chunk) {
            let b = chunk.min(batch - start);
            let fk = gr.arm_fk(gpu, b)?;
            let n = limits.dof();
            let q32: Vec<f32> = q[start * n..(start + b) * n]
                .iter()
                .map(|&v| v as f32)
                .collect();
            fk.set_configurations(gpu, &q32)?;
            let cloud = gpu.zeros::<f32>("bench cloud", &[b, np, 4]);
            let centres = gpu.zeros::<f32>("bench spheres", &[b, ns, 4]);
            let dispatches = vec![
                gr.place(gpu, &fk, &spheres, &centres, 0, ns)?,
                gr.place(gpu, &fk, &points, &cloud, 0, np)?,
            ];
            chunks.push(Chunk {
                fk,
                dispatches,
                _outputs: (cloud, centres),
            });
        }
        let record = |rec: &mut Recorder| {
            for c in &chunks {
                c.fk.record(rec);
                for d in &c.dispatches {
                    rec.dispatch(d);
                }
            }
        };
        let times = time_step(gpu, opts.reps, profiler.as_mut(), &record)?;
        let (wall, kernel, fk_only) = (times.wall_s, times.kernel_s(), times.label_s("fk_frames"));
        let mut cpu_out = vec![0.0f32; batch * (np + ns) * 4];
        let cpu = time_cpu(opts.reps, || {
            cpu_fk_spheres_points(&robot, &q, &mut cpu_out)
        });
        rows.push(Row {
            what: format!("FK + {ns} spheres + {np} robot points"),
            batch,
            chunks: chunks.len(),
            gpu_wall_ms: wall * 1e3,
            gpu_kernel_ms: kernel.map(|k| k * 1e3),
            fk_kernel_ms: fk_only.map(|k| k * 1e3),
            configs_per_s: batch as f64 / wall,
            cpu_ms: cpu * 1e3,
        });
    }

    // Scene + self collision checks against one cubby (8 boxes), end to end:
    // upload q, FK, spheres, SDF, self pairs, minima, one readback.
    let scene = CubbyParams::sample(&mut rng).obstacles();
    for &batch in opts.batches.iter().filter(|&&b| b > 1) {
        progress(&format!("collision checks, B = {batch}"));
        let mut check =
            CollisionCheck::new(gpu, &gr, batch, 1, scene.len(), CollisionRule::EVALUATION)?;
        check.scenes.set(gpu, &[&scene])?;
        let q: Vec<f64> = (0..batch)
            .flat_map(|_| random_configuration(&limits, &mut rng))
            .collect();
        let q32: Vec<f32> = q.iter().map(|&v| v as f32).collect();
        check.check(gpu, &q32)?; // warm-up
        let mut walls = Vec::new();
        for _ in 0..opts.reps {
            let t = Instant::now();
            check.check(gpu, &q32)?;
            walls.push(t.elapsed());
        }
        let wall = median(&mut walls).as_secs_f64();
        let cpu = time_cpu(opts.reps.min(3), || {
            for c in q.chunks(robot.dof()) {
                let _ = crate::scene::collision::cpu::check(
                    &robot,
                    &scene,
                    c,
                    CollisionRule::EVALUATION,
                );
            }
        });
        rows.push(Row {
            what: "collision check (scene + self), upload to flags".into(),
            batch,
            chunks: 1,
            gpu_wall_ms: wall * 1e3,
            gpu_kernel_ms: None,
            fk_kernel_ms: None,
            configs_per_s: batch as f64 / wall,
            cpu_ms: cpu * 1e3,
        });
    }
    Ok(Report {
        robot: robot.describe(),
        adapter: GpuInfo::of(gpu),
        reps: opts.reps,
        rows,
    })
}

/// The CPU twin of the timed GPU work: FK, then sphere centres and robot
/// points written out (as the GPU writes them), f64 inside.
fn cpu_fk_spheres_points(robot: &Robot, q: &[f64], out: &mut [f32]) {
    let frames = robot.points.robot.frames(&robot.chain).unwrap_or_default();
    let mut k = 0;
    let mut put = |p: glam::DVec3, w: f32| {
        out[k..k + 4].copy_from_slice(&[p.x as f32, p.y as f32, p.z as f32, w]);
        k += 4;
    };
    for c in q.chunks(robot.dof()) {
        // Drawn inside the limits: FK cannot refuse them.
        let poses = robot.fk(c).expect("a configuration inside the limits");
        for s in &robot.spheres.scene {
            put(poses[s.frame].transform_point3(s.centre), s.radius as f32);
        }
        for (p, &f) in robot.points.robot.points.iter().zip(&frames) {
            put(
                poses[f as usize].transform_point3(glam::DVec3::new(
                    p[0] as f64,
                    p[1] as f64,
                    p[2] as f64,
                )),
                0.0,
            );
        }
    }
    std::hint::black_box(&out);
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "Kinematics of {} on {} ({}, {}), median of {} runs; CPU = our f64 reference, one thread.\n",
            self.robot,
            self.adapter.name, self.adapter.backend, self.adapter.driver_info, self.reps
        )?;
        writeln!(f, "| work | B | chunks | GPU wall ms | GPU kernel ms | of which FK frames ms | configs/s | CPU ms |")?;
        writeln!(f, "|---|---:|---:|---:|---:|---:|---:|---:|")?;
        for r in &self.rows {
            writeln!(
                f,
                "| {} | {} | {} | {:.3} | {} | {} | {:.0} | {:.3} |",
                r.what,
                r.batch,
                r.chunks,
                r.gpu_wall_ms,
                r.gpu_kernel_ms.map_or("–".into(), |k| format!("{k:.3}")),
                r.fk_kernel_ms.map_or("–".into(), |k| format!("{k:.3}")),
                r.configs_per_s,
                r.cpu_ms
            )?;
        }
        Ok(())
    }
}
