//! `avoid bench perception`: per-frame time of the depth pipeline at the
//! default 640 × 480 — render (FK, spheres, ray casting) + back-projection
//! for a synthetic frame; back-projection + robot masking for a real one;
//! then the downsampling to 4096 points — with the GPU time per dispatch.

use std::fmt;
use std::time::Instant;

use crate::error::Result;
use crate::gpu::{Gpu, GpuInfo};
use crate::perception::camera::{CameraJitter, DepthCamera, Intrinsics};
use crate::perception::depth::{downsample, CameraFrame, DepthRig, View};
use crate::robot::Robot;
use crate::scene::env::cubby::CubbyParams;
use crate::scene::env::EnvKind;

#[derive(Clone, Debug, serde::Serialize)]
pub struct Row {
    pub what: String,
    pub frames: usize,
    /// Wall time per frame (median of the reps), ms.
    pub ms_per_frame: f64,
    pub points: usize,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    pub adapter: GpuInfo,
    pub width: u32,
    pub height: u32,
    pub reps: usize,
    pub rows: Vec<Row>,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

pub fn run(
    gpu: &Gpu,
    reps: usize,
    batches: &[usize],
    mut progress: impl FnMut(&str),
) -> Result<Report> {
    let robot = Robot::panda()?;
    let mut rng = crate::testing::rng(9);
    let scene = CubbyParams::sample(&mut rng).obstacles();
    let k = Intrinsics::default();
    let camera = DepthCamera::for_env(EnvKind::Cubby, CameraJitter::default(), &mut rng).pose;
    let q = robot.neutral.clone();
    let bounds = crate::perception::depth::DEPTH_BOUNDS;
    let mut rows = Vec::new();
    for &b in batches {
        progress(&format!("depth frames, B = {b}"));
        let mut rig = DepthRig::new(gpu, &robot, b, scene.primitives().len(), k, bounds)?;
        let views = vec![
            View {
                camera,
                obstacles: &scene,
                q: Some(&q),
            };
            b
        ];
        let frames = rig.render(gpu, &views)?; // warm-up: pipelines compile at first dispatch
        let mut times = Vec::new();
        for _ in 0..reps.max(1) {
            let t = Instant::now();
            rig.render(gpu, &views)?;
            times.push(t.elapsed().as_secs_f64() * 1e3 / b as f64);
        }
        rows.push(Row {
            what: "synthetic: FK + ray cast + back-projection + readback".into(),
            frames: b,
            ms_per_frame: median(times),
            points: frames[0].points.len(),
        });
        let real: Vec<CameraFrame> = frames
            .iter()
            .map(|f| CameraFrame {
                camera,
                depth: &f.depth,
                q: &q,
            })
            .collect();
        let observed = rig.observe(gpu, &real)?;
        let mut times = Vec::new();
        for _ in 0..reps.max(1) {
            let t = Instant::now();
            rig.observe(gpu, &real)?;
            times.push(t.elapsed().as_secs_f64() * 1e3 / b as f64);
        }
        rows.push(Row {
            what: "real: upload + back-projection + robot masking + readback".into(),
            frames: b,
            ms_per_frame: median(times),
            points: observed[0].len(),
        });
        let mut times = Vec::new();
        for _ in 0..reps.max(1) {
            let t = Instant::now();
            for o in &observed {
                downsample(o, 4096, &mut rng)?;
            }
            times.push(t.elapsed().as_secs_f64() * 1e3 / b as f64);
        }
        rows.push(Row {
            what: "downsampling to 4096 (CPU)".into(),
            frames: b,
            ms_per_frame: median(times),
            points: 4096,
        });
    }
    Ok(Report {
        adapter: GpuInfo::of(gpu),
        width: k.width,
        height: k.height,
        reps,
        rows,
    })
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "Depth pipeline at {} × {} (a cubby, the randomised cubby camera, the robot at NEUTRAL) on {}; median of {} runs.\n",
            self.width,
            self.height,
            self.adapter.summary(),
            self.reps
        )?;
        writeln!(f, "| stage | frames per batch | ms per frame | points |")?;
        writeln!(f, "|---|---:|---:|---:|")?;
        for r in &self.rows {
            writeln!(
                f,
                "| {} | {} | {:.2} | {} |",
                r.what, r.frames, r.ms_per_frame, r.points
            )?;
        }
        Ok(())
    }
}
