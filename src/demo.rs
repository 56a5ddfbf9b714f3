//! `avoid demo`, the README's main job, needing no files: a small problem set
//! built from fixed seeds (cubby and tabletop), the policy rolled out on the
//! GPU in one batch, the paper's metrics, the step rate, and a picture per
//! problem with its ghosted trajectory.
//!
//! No trained default model exists yet (issue 8 trains one into
//! `assets/weights/`), so the demo runs **seeded random weights** and says so:
//! its metrics show the machinery, not a policy. On a software adapter it
//! uses a small model (d 64, 2 layers; 512 robot points — every 4th of the
//! 2048-point set — 512 obstacle points) so it ends in about a minute; on a
//! GPU, the paper's model.

use std::path::{Path, PathBuf};

use rand::SeedableRng;

use crate::error::Result;
use crate::eval::report::{self, RunInfo};
use crate::eval::{evaluate, max_primitives, Evaluation, Observe};
use crate::gpu::Gpu;
use crate::model::config::MpiFormerConfig;
use crate::model::mpiformer::MpiFormer;
use crate::model::weights::MpiFormerWeights;
use crate::render::trajectory::trajectory_picture;
use crate::robot::Robot;
use crate::rollout::{Rollout, RolloutMode};
use crate::scene::collision::{self, CollisionRule};
use crate::scene::env::{generate_set, EnvKind, EnvOptions};
use crate::scene::Problem;

/// Which model the demo runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum DemoModel {
    /// The paper's on a GPU, the small one on a software adapter.
    Auto,
    Small,
    Full,
}

#[derive(Clone, Debug)]
pub struct DemoOptions {
    /// Problems per environment (cubby, tabletop).
    pub per_env: usize,
    pub model: DemoModel,
    pub out: PathBuf,
    pub pictures: bool,
}

impl Default for DemoOptions {
    fn default() -> Self {
        DemoOptions {
            per_env: 2,
            model: DemoModel::Auto,
            out: PathBuf::from("demo-out"),
            pictures: true,
        }
    }
}

/// Seeds of the embedded problem set and the stand-in weights.
const CUBBY_SEED: u64 = 2024;
const TABLETOP_SEED: u64 = 2025;
const WEIGHT_SEED: u64 = 7;
const OBSERVATION_SEED: u64 = 11;

/// The small model and the robot it sees (every 4th robot point).
pub fn small_model(robot: &Robot) -> (MpiFormerConfig, Robot) {
    let mut small = robot.clone();
    small.points.robot = robot.points.robot.every(4);
    let config = MpiFormerConfig {
        d_model: 64,
        n_layers: 2,
        ff_width: 256,
        robot_points: small.points.robot.len(),
        obstacle_points: 512,
        target_points: robot.points.gripper.len(),
        ..MpiFormerConfig::default()
    };
    (config, small)
}

/// What the demo ran and measured.
pub struct DemoReport {
    pub problems: Vec<Problem>,
    pub evaluation: Evaluation,
    pub info: RunInfo,
    pub trained: bool,
    pub pictures: Vec<PathBuf>,
}

impl DemoReport {
    /// The text the command prints.
    pub fn text(&self) -> String {
        let mut s = String::new();
        if !self.trained {
            s.push_str(
                "NOTE: the policy is UNTRAINED (seeded random weights; no trained default \
                 model ships yet). The numbers below exercise the engine, not a policy.\n\n",
            );
        }
        s.push_str(&report::markdown(&self.info, &self.evaluation));
        s.push_str(&format!(
            "\n{:.1} batched policy steps per second ({} problems per step, {:.1} ms per step).\n",
            1e3 / self.evaluation.ms_per_step(),
            self.evaluation.batch,
            self.evaluation.ms_per_step()
        ));
        for p in &self.pictures {
            s.push_str(&format!("wrote {}\n", p.display()));
        }
        s
    }
}

/// The embedded problem set: `per_env` cubby problems, then `per_env` tabletop ones.
pub fn problems(robot: &Robot, per_env: usize) -> Result<Vec<Problem>> {
    let opts = EnvOptions::default();
    let mut all = generate_set(robot, EnvKind::Cubby, CUBBY_SEED, per_env, &opts, &|| {})?;
    all.extend(generate_set(
        robot,
        EnvKind::Tabletop,
        TABLETOP_SEED,
        per_env,
        &opts,
        &|| {},
    )?);
    Ok(all)
}

/// Runs the demo; `progress(message)` as it goes.
pub fn run(gpu: &Gpu, opts: &DemoOptions, progress: &mut dyn FnMut(String)) -> Result<DemoReport> {
    let full_robot = Robot::panda()?;
    let small = match opts.model {
        DemoModel::Auto => gpu.is_software(),
        DemoModel::Small => true,
        DemoModel::Full => false,
    };
    let (config, robot) = if small {
        small_model(&full_robot)
    } else {
        (MpiFormerConfig::default(), full_robot.clone())
    };
    progress("building the problem set".into());
    let problems = problems(&full_robot, opts.per_env)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(WEIGHT_SEED);
    let weights = MpiFormerWeights::random(config.clone(), &mut rng)?;
    let trained = false;

    let net = MpiFormer::new(gpu, &weights, problems.len())?;
    let mut rollout = Rollout::new(
        gpu,
        net,
        &robot,
        RolloutMode::EVALUATION,
        max_primitives(&problems),
    )?;
    let evaluation = evaluate(
        gpu,
        &mut rollout,
        &robot,
        &problems,
        Observe::FullyObserved {
            seed: OBSERVATION_SEED,
        },
        &mut |done, total| progress(format!("rollout step {done}/{total}")),
    )?;
    let info = RunInfo {
        adapter: crate::gpu::GpuInfo::of(gpu).summary(),
        model: format!(
            "{} MπFormer (d {}, {} layers, {} points{})",
            if trained { "trained" } else { "UNTRAINED" },
            config.d_model,
            config.n_layers,
            config.points(),
            if small { ", the small demo model" } else { "" }
        ),
        problems_source: format!(
            "the demo set ({} cubby, seed {CUBBY_SEED}; {} tabletop, seed {TABLETOP_SEED})",
            opts.per_env, opts.per_env
        ),
        steps: 70,
        batch: problems.len(),
    };
    let mut pictures = Vec::new();
    if opts.pictures {
        for (i, (p, o)) in problems.iter().zip(&evaluation.outcomes).enumerate() {
            progress(format!("picture {}/{}", i + 1, problems.len()));
            pictures.push(picture(&full_robot, p, o.cut(), &opts.out, i)?);
        }
    }
    Ok(DemoReport {
        problems,
        evaluation,
        info,
        trained,
        pictures,
    })
}

/// Writes `demo_NN.png`: the cut trajectory ghosted, colliding states in red.
fn picture(robot: &Robot, p: &Problem, cut: &[Vec<f64>], out: &Path, i: usize) -> Result<PathBuf> {
    let colliding = cut
        .iter()
        .map(|q| {
            collision::cpu::check(robot, &p.obstacles, q, CollisionRule::EVALUATION)
                .map(|c| c.scene_collision)
        })
        .collect::<Result<Vec<_>>>()?;
    let img = trajectory_picture(robot, p, cut, &colliding, 6, 480, 360)?;
    let path = out.join(format!("demo_{i:02}.png"));
    crate::render::save_png(&img, &path)?;
    Ok(path)
}
