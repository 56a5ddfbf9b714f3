//! `avoid rope-collect`: ROPE's batched half, offline. Expert states are drawn
//! from expert trajectories; per batch of b states the policy rolls out
//! (`RolloutMode::Rope`: up to 50 steps, stop at reaching or the first scene
//! collision, the early exit past r·b collisions; states whose expert next
//! state already reaches are not rolled out); each colliding state is
//! corrected on the GPU (`correct`), in groups of K = ⌊r·b⌋ that succeed
//! together as in the released code. The corrected examples — the state the
//! policy was in, the corrected next state, the scene and the target — go to a
//! safetensors file for fine-tuning.
//!
//! Differences from the released code, on purpose: the policy runs in eval
//! mode (the released rollout keeps dropout and BatchNorm batch statistics on),
//! and the examples are collected offline instead of inside a training step.

use std::collections::HashMap;
use std::path::Path;

use rand::seq::SliceRandom;
use rand::SeedableRng;

use crate::error::{Error, Result};
use crate::gpu::Gpu;
use crate::model::any::{ModelWeights, NetWeights};
use crate::model::net::PolicyNet;
use crate::observe::{observe, robot_for, Observe};
use crate::robot::Robot;
use crate::rollout::correct::{CorrectOptions, Corrector, Optimizer};
use crate::rollout::rope_round::{rope_round, RopeStart, RoundStats};
use crate::rollout::{Rollout, RolloutMode};
use crate::scene::max_primitives;
use crate::scene::Problem;

/// An expert state: problem `problem`, trajectory row `t` (its supervision is row t + 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ExpertState {
    pub problem: usize,
    pub t: usize,
}

#[derive(Clone, Debug)]
pub struct CollectOptions {
    /// At most this many expert states (drawn without replacement).
    pub max_states: usize,
    pub seed: u64,
    pub observe: Observe,
    pub correct: CorrectOptions,
}

/// Counts of what happened.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct CollectStats {
    pub expert_states: usize,
    /// Expert next state already reaching: not rolled out.
    pub skipped_reaching: usize,
    pub rollouts: usize,
    pub reached: usize,
    pub collisions: usize,
    pub corrections_succeeded: usize,
    pub corrections_given_up: usize,
    pub corrections_exhausted: usize,
    pub batches: usize,
    pub early_exits: usize,
}

impl CollectStats {
    fn add(&mut self, r: &RoundStats) {
        self.batches += 1;
        self.early_exits += r.early_exit as usize;
        self.skipped_reaching += r.skipped_reaching;
        self.rollouts += r.rolled_out;
        self.reached += r.reached;
        self.collisions += r.collided;
        self.corrections_succeeded += r.corrections_succeeded;
        self.corrections_given_up += r.corrections_given_up;
        self.corrections_exhausted += r.corrections_exhausted;
    }
}

/// One corrected example (radians).
#[derive(Clone, Debug, PartialEq)]
pub struct CorrectedExample {
    pub problem: usize,
    /// The state the policy was in before it collided.
    pub state: Vec<f64>,
    /// Its corrected next state (clear of the scene by the margin).
    pub next: Vec<f64>,
}

/// Every (problem, t) with a next row, shuffled with `seed`, at most `max`.
pub fn expert_states(rows: &[Vec<Vec<f64>>], max: usize, seed: u64) -> Vec<ExpertState> {
    let mut all: Vec<ExpertState> = rows
        .iter()
        .enumerate()
        .flat_map(|(problem, r)| {
            (0..r.len().saturating_sub(1)).map(move |t| ExpertState { problem, t })
        })
        .collect();
    all.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
    all.truncate(max);
    all
}

/// `avoid rope-collect` as a library call: the expert trajectories of an
/// official-layout file, the model's ROPE rollouts from them (batches of
/// `batch`, groups of ⌊0.2·batch⌋ corrected together), the examples written
/// to `out` (`to_safetensors`).
pub struct CollectRun<'a> {
    /// The arm (all its point sets; the model's subset is taken here).
    pub robot: &'a Robot,
    pub weights: &'a ModelWeights,
    pub data: &'a Path,
    pub out: &'a Path,
    pub batch: usize,
    pub max_states: usize,
    pub seed: u64,
    pub optimizer: Optimizer,
}

/// Runs `run`; returns the number of examples written and the counts.
pub fn collect_file(
    gpu: &Gpu,
    run: &CollectRun,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<(usize, CollectStats)> {
    let full = run.robot;
    let robot = robot_for(full, run.weights.robot_points())?;
    let bytes = std::fs::read(run.data).map_err(|e| Error::io(run.data, e))?;
    let file = crate::data::official::read_file(&bytes, full)?;
    if file.key == "satisfiable_problems" {
        return Err(Error::invalid(
            run.data.display().to_string(),
            "holds only start and goal (satisfiable_problems); rope-collect needs expert trajectories (global_solutions or hybrid_solutions)",
        ));
    }
    let max_prims = max_primitives(&file.problems);
    let net = run.weights.build(gpu, run.batch.max(1))?;
    let mut rollout = Rollout::new(gpu, net, &robot, RolloutMode::ROPE, max_prims)?;
    let opts = CollectOptions {
        max_states: run.max_states,
        seed: run.seed,
        observe: Observe::FullyObserved { seed: run.seed },
        correct: CorrectOptions {
            optimizer: run.optimizer,
            ..CorrectOptions::default()
        },
    };
    let group = ((0.2 * run.batch as f64) as usize).max(1);
    let mut corrector = Corrector::new(gpu, &robot, group, max_prims, opts.correct)?;
    let (examples, stats) = collect(
        gpu,
        &mut rollout,
        &mut corrector,
        &robot,
        &file.problems,
        &file.rows,
        &opts,
        progress,
    )?;
    let bytes = to_safetensors(
        &examples,
        &file.problems,
        &stats,
        &run.data.display().to_string(),
    )?;
    crate::fsutil::write_atomic(run.out, &bytes)?;
    Ok((examples.len(), stats))
}

/// Runs the collection with `rollout` (ROPE mode) and `corrector`.
#[allow(clippy::too_many_arguments)]
pub fn collect<N: PolicyNet>(
    gpu: &Gpu,
    rollout: &mut Rollout<N>,
    corrector: &mut Corrector,
    robot: &Robot,
    problems: &[Problem],
    rows: &[Vec<Vec<f64>>],
    opts: &CollectOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<(Vec<CorrectedExample>, CollectStats)> {
    let RolloutMode::Rope {
        hard_negative_ratio,
        ..
    } = rollout.mode()
    else {
        return Err(Error::invalid("rope-collect", "needs a ROPE-mode rollout"));
    };
    if rows.len() != problems.len() {
        return Err(Error::shape(
            "expert trajectories",
            problems.len(),
            rows.len(),
        ));
    }
    let b = rollout.batch();
    let group = ((hard_negative_ratio * b as f64) as usize).clamp(1, corrector.batch);
    let states = expert_states(rows, opts.max_states, opts.seed);
    let n_obstacles = rollout.net.layout().obstacles;
    let mut stats = CollectStats {
        expert_states: states.len(),
        ..CollectStats::default()
    };
    let mut points: HashMap<usize, Vec<[f32; 3]>> = HashMap::new();
    let mut examples = Vec::new();
    for (c, chunk) in states.chunks(b).enumerate() {
        for s in chunk {
            if let std::collections::hash_map::Entry::Vacant(slot) = points.entry(s.problem) {
                slot.insert(observe(
                    opts.observe,
                    &problems[s.problem],
                    s.problem,
                    n_obstacles,
                )?);
            }
        }
        let starts: Vec<RopeStart> = chunk
            .iter()
            .map(|s| RopeStart {
                state: &rows[s.problem][s.t],
                expert_next: &rows[s.problem][s.t + 1],
                target: problems[s.problem].target.matrix(),
                obstacles: &problems[s.problem].obstacles,
                obstacle_points: &points[&s.problem],
            })
            .collect();
        let (corrected, round) = rope_round(gpu, rollout, corrector, robot, &starts, group)?;
        stats.add(&round);
        examples.extend(corrected.into_iter().map(|c| CorrectedExample {
            problem: chunk[c.start].problem,
            state: c.state,
            next: c.next,
        }));
        progress(c + 1, states.len().div_ceil(b));
    }
    Ok((examples, stats))
}

/// The examples as safetensors: `configuration` and `supervision` [M, dof]
/// (radians), `problem_index` [M] (i64, into the data file), `target_pose`
/// [M, 4, 4] (row-major), and the scenes padded as the official layout
/// (`cuboid_dims` / `cuboid_centers` [M, Mc, 3], `cuboid_quaternions` [M, Mc, 4],
/// `cylinder_radii` / `cylinder_heights` [M, Mk, 1], `cylinder_centers`
/// [M, Mk, 3], `cylinder_quaternions` [M, Mk, 4]); the counts in the metadata.
pub fn to_safetensors(
    examples: &[CorrectedExample],
    problems: &[Problem],
    stats: &CollectStats,
    source: &str,
) -> Result<Vec<u8>> {
    let m = examples.len();
    let mc = examples
        .iter()
        .map(|e| problems[e.problem].obstacles.cuboids.len())
        .max()
        .unwrap_or(0);
    let mk = examples
        .iter()
        .map(|e| problems[e.problem].obstacles.cylinders.len())
        .max()
        .unwrap_or(0);
    let mut t: Vec<(&str, Vec<usize>, Vec<f32>)> = Vec::new();
    let flat = |f: &dyn Fn(&CorrectedExample) -> Vec<f64>| -> Vec<f32> {
        examples.iter().flat_map(f).map(|v| v as f32).collect()
    };
    let dof = examples.first().map_or(7, |e| e.state.len());
    t.push(("configuration", vec![m, dof], flat(&|e| e.state.clone())));
    t.push(("supervision", vec![m, dof], flat(&|e| e.next.clone())));
    t.push((
        "target_pose",
        vec![m, 4, 4],
        flat(&|e| {
            problems[e.problem]
                .target
                .matrix()
                .transpose()
                .to_cols_array()
                .to_vec()
        }),
    ));
    let padded = |count: usize,
                  width: usize,
                  f: &dyn Fn(&Problem, usize) -> Vec<f64>,
                  len: &dyn Fn(&Problem) -> usize| {
        let mut v = vec![0.0f32; m * count * width];
        for (i, e) in examples.iter().enumerate() {
            let p = &problems[e.problem];
            for k in 0..len(p) {
                for (c, x) in f(p, k).into_iter().enumerate() {
                    v[(i * count + k) * width + c] = x as f32;
                }
            }
        }
        v
    };
    let cub = |p: &Problem| p.obstacles.cuboids.len();
    let cyl = |p: &Problem| p.obstacles.cylinders.len();
    t.push((
        "cuboid_dims",
        vec![m, mc, 3],
        padded(mc, 3, &|p, k| p.obstacles.cuboids[k].dims.to_vec(), &cub),
    ));
    t.push((
        "cuboid_centers",
        vec![m, mc, 3],
        padded(mc, 3, &|p, k| p.obstacles.cuboids[k].centre.to_vec(), &cub),
    ));
    t.push((
        "cuboid_quaternions",
        vec![m, mc, 4],
        padded(
            mc,
            4,
            &|p, k| p.obstacles.cuboids[k].quaternion.to_vec(),
            &cub,
        ),
    ));
    t.push((
        "cylinder_radii",
        vec![m, mk, 1],
        padded(mk, 1, &|p, k| vec![p.obstacles.cylinders[k].radius], &cyl),
    ));
    t.push((
        "cylinder_heights",
        vec![m, mk, 1],
        padded(mk, 1, &|p, k| vec![p.obstacles.cylinders[k].height], &cyl),
    ));
    t.push((
        "cylinder_centers",
        vec![m, mk, 3],
        padded(
            mk,
            3,
            &|p, k| p.obstacles.cylinders[k].centre.to_vec(),
            &cyl,
        ),
    ));
    t.push((
        "cylinder_quaternions",
        vec![m, mk, 4],
        padded(
            mk,
            4,
            &|p, k| p.obstacles.cylinders[k].quaternion.to_vec(),
            &cyl,
        ),
    ));
    let index: Vec<i64> = examples.iter().map(|e| e.problem as i64).collect();
    let fail = |e: safetensors::SafeTensorError| Error::Format {
        what: "corrections file".into(),
        message: e.to_string(),
    };
    let mut views = Vec::new();
    for (name, shape, data) in &t {
        views.push((
            name.to_string(),
            safetensors::tensor::TensorView::new(
                safetensors::Dtype::F32,
                shape.clone(),
                bytemuck::cast_slice(data),
            )
            .map_err(fail)?,
        ));
    }
    views.push((
        "problem_index".to_string(),
        safetensors::tensor::TensorView::new(
            safetensors::Dtype::I64,
            vec![m],
            bytemuck::cast_slice(&index),
        )
        .map_err(fail)?,
    ));
    let meta = HashMap::from([
        ("format".to_string(), "avoid-rope-corrections/1".to_string()),
        ("source".to_string(), source.to_string()),
        (
            "stats".to_string(),
            serde_json::to_string(stats).expect("plain data"),
        ),
    ]);
    safetensors::serialize(views, Some(meta)).map_err(fail)
}
