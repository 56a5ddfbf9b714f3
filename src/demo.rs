//! `avoid demo`, the README's main job, needing no files: a small problem set
//! built from fixed seeds (cubby and tabletop), the policy rolled out on the
//! device in one batch, the paper's metrics, the step rate, and a picture per
//! problem with its ghosted trajectory.
//!
//! The policy is the project's trained default model
//! (`assets/weights/default.safetensors`, compiled into the binary; its card
//! is `assets/weights/README.md`), or any weights file given. With
//! `untrained` it runs seeded random weights instead and says so: a small
//! model (d 64, 2 layers; 512 robot points — every 4th of the 2048-point set
//! — 512 obstacle points) on a CPU device, the paper's on a GPU.

use std::path::{Path, PathBuf};

use rand::SeedableRng;

use crate::error::Result;
use crate::eval::report::{self, RunInfo};
use crate::eval::{evaluate, Evaluation};
use crate::gpu::Gpu;
use crate::model::any::{ModelWeights, NetWeights};
use crate::model::config::MpiFormerConfig;
use crate::model::weights::MpiFormerWeights;
use crate::observe::{robot_for, Observe};
use crate::render::trajectory::trajectory_picture;
use crate::robot::Robot;
use crate::rollout::{Rollout, RolloutMode};
use crate::scene::collision::{self, CollisionRule};
use crate::scene::env::{generate_set, EnvKind, EnvOptions};
use crate::scene::max_primitives;
use crate::scene::Problem;

/// Which model the demo runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum DemoModel {
    /// The paper's on a GPU, the small one on a software adapter.
    Auto,
    Small,
    Full,
}

/// Which policy the demo rolls out.
#[derive(Clone, Debug, PartialEq)]
pub enum DemoPolicy {
    /// The shipped default model.
    Default,
    /// A weights file (`avoid train`'s, or a converted official one).
    Weights(PathBuf),
    /// Seeded random weights of this size.
    Untrained(DemoModel),
}

/// The default model, compiled in so the demo needs no files.
pub const DEFAULT_WEIGHTS: &[u8] = include_bytes!("../assets/weights/default.safetensors");

/// What the shipped default model is today (its card, assets/weights/README.md, has the numbers).
pub const DEFAULT_STATUS: &str =
    "NOTE: the default model (8800 training steps of a d 128, 4-layer MπFormer \
on 2 CPU cores) does not reach targets yet: 0 % RSR on 128 held-out problems, where it ends 22 cm \
(tabletop) and 44 cm (cubby) from the target on average (untrained: 138 and 151 cm). \
See assets/weights/README.md.";

/// The shipped default model's weights.
pub fn default_weights() -> Result<ModelWeights> {
    ModelWeights::from_safetensors(DEFAULT_WEIGHTS, None)
}

#[derive(Clone, Debug)]
pub struct DemoOptions {
    /// Problems per environment (cubby, tabletop).
    pub per_env: usize,
    pub policy: DemoPolicy,
    pub out: PathBuf,
    pub pictures: bool,
    /// `--robot`: `None` is the shipped Panda (the default model is a Panda model;
    /// another arm runs with `--untrained` or weights made for it).
    pub robot: Option<PathBuf>,
}

impl Default for DemoOptions {
    fn default() -> Self {
        DemoOptions {
            per_env: 2,
            policy: DemoPolicy::Default,
            out: PathBuf::from("demo-out"),
            pictures: true,
            robot: None,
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
        dof: robot.dof(),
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
    /// The shipped default model ran.
    pub default_model: bool,
    pub pictures: Vec<PathBuf>,
}

impl DemoReport {
    /// The text the command prints.
    pub fn text(&self) -> String {
        let mut s = String::new();
        if self.default_model {
            s.push_str(DEFAULT_STATUS);
            s.push_str("\n\n");
        }
        if !self.trained {
            s.push_str(
                "NOTE: the policy is UNTRAINED (seeded random weights, as asked by \
                 --untrained). The numbers below exercise the engine, not a policy.\n\n",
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

/// The demo's weights, the robot the model sees, a description, and whether
/// they were trained.
fn policy_weights(
    gpu: &Gpu,
    policy: &DemoPolicy,
    full_robot: &Robot,
) -> Result<(ModelWeights, Robot, String, bool)> {
    let (weights, what, trained) = match policy {
        DemoPolicy::Default => (
            default_weights()?,
            "the default model (assets/weights)".to_string(),
            true,
        ),
        DemoPolicy::Weights(path) => {
            let bytes = std::fs::read(path).map_err(|e| crate::error::Error::io(path, e))?;
            (
                ModelWeights::from_safetensors(&bytes, None)?,
                path.display().to_string(),
                true,
            )
        }
        DemoPolicy::Untrained(model) => {
            let small = match model {
                DemoModel::Auto => gpu.is_software(),
                DemoModel::Small => true,
                DemoModel::Full => false,
            };
            let config = if small {
                small_model(full_robot).0
            } else {
                MpiFormerConfig {
                    dof: full_robot.dof(),
                    ..MpiFormerConfig::default()
                }
            };
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(WEIGHT_SEED);
            let what = if small {
                "the small demo model"
            } else {
                "the paper's size"
            };
            (
                ModelWeights::MpiFormer(MpiFormerWeights::random(config, &mut rng)?),
                format!("seeded random weights, {what}"),
                false,
            )
        }
    };
    let robot = robot_for(full_robot, weights.robot_points())?;
    Ok((weights, robot, what, trained))
}

/// Runs the demo; `progress(message)` as it goes.
pub fn run(gpu: &Gpu, opts: &DemoOptions, progress: &mut dyn FnMut(String)) -> Result<DemoReport> {
    let full_robot = Robot::load(opts.robot.as_deref())?;
    let (weights, robot, what, trained) = policy_weights(gpu, &opts.policy, &full_robot)?;
    progress("building the problem set".into());
    let problems = problems(&full_robot, opts.per_env)?;

    let net = weights.build(gpu, problems.len())?;
    let described = net.describe();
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
            "{} {}: {what}",
            if trained { "trained" } else { "UNTRAINED" },
            described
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
        default_model: opts.policy == DemoPolicy::Default,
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
