//! One ROPE round (paper Algorithm 1, the rollout and correction half): the
//! policy rolls out from a batch of expert states (`RolloutMode::Rope`: stop
//! at reaching or the first scene collision, the early exit past r·b
//! collisions; a state whose expert next state already reaches is not
//! rolled out), and every colliding state is corrected on the device in
//! groups that succeed or fail together, as in the released code. `avoid
//! rope-collect` (offline, `collect`) and `avoid rope` (online,
//! `train::rope`) both run exactly this.

use glam::DMat4;

use crate::error::Result;
use crate::gpu::Gpu;
use crate::model::net::PolicyNet;
use crate::robot::kinematics::pose_rows;
use crate::robot::Robot;
use crate::rollout::correct::{Correction, Corrector};
use crate::rollout::kernels::cpu::reaches;
use crate::rollout::{Rollout, RolloutProblem};
use crate::scene::Obstacles;

/// One expert state to roll out from.
pub struct RopeStart<'a> {
    pub state: &'a [f64],
    /// The expert's next state (a start whose next state reaches is skipped).
    pub expert_next: &'a [f64],
    /// World ← target pose.
    pub target: DMat4,
    pub obstacles: &'a Obstacles,
    /// What the policy sees: exactly the network's obstacle count.
    pub obstacle_points: &'a [[f32; 3]],
}

/// A corrected collision: the state the policy was in before it collided
/// and that state's corrected next state (radians).
#[derive(Clone, Debug, PartialEq)]
pub struct Corrected {
    /// Index into the round's starts.
    pub start: usize,
    pub state: Vec<f64>,
    pub next: Vec<f64>,
}

/// What happened in one round.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RoundStats {
    pub skipped_reaching: usize,
    pub rolled_out: usize,
    pub reached: usize,
    pub collided: usize,
    pub early_exit: bool,
    pub corrections_succeeded: usize,
    pub corrections_given_up: usize,
    pub corrections_exhausted: usize,
}

impl RoundStats {
    pub fn corrections_failed(&self) -> usize {
        self.corrections_given_up + self.corrections_exhausted
    }
}

/// Rolls out from `starts` (at most the rollout's batch) and corrects the
/// collisions in groups of `group`.
pub fn rope_round<N: PolicyNet>(
    gpu: &Gpu,
    rollout: &mut Rollout<N>,
    corrector: &mut Corrector,
    robot: &Robot,
    starts: &[RopeStart],
    group: usize,
) -> Result<(Vec<Corrected>, RoundStats)> {
    let batch: Vec<RolloutProblem> = starts
        .iter()
        .map(|s| {
            let next = pose_rows(robot.target_pose(s.expert_next)?).concat();
            Ok(RolloutProblem {
                start: s.state,
                target: s.target,
                obstacles: s.obstacles,
                obstacle_points: s.obstacle_points,
                skip: reaches(&next, &pose_rows(s.target).concat()),
            })
        })
        .collect::<Result<_>>()?;
    let mut stats = RoundStats {
        skipped_reaching: batch.iter().filter(|p| p.skip).count(),
        ..RoundStats::default()
    };
    stats.rolled_out = batch.len() - stats.skipped_reaching;
    let run = rollout.run(gpu, &batch, &mut |_| {})?;
    stats.early_exit = run.early_exit;
    stats.reached = run
        .outcomes
        .iter()
        .filter(|o| o.reached_at().is_some())
        .count();
    let hits: Vec<(usize, &crate::rollout::Outcome)> = run
        .outcomes
        .iter()
        .enumerate()
        .filter(|(_, o)| o.colliding.is_some())
        .collect();
    stats.collided = hits.len();
    let mut corrected = Vec::new();
    for g in hits.chunks(group.max(1)) {
        let configs: Vec<Vec<f64>> = g
            .iter()
            .map(|(_, o)| o.colliding.clone().expect("filtered"))
            .collect();
        let scenes: Vec<&Obstacles> = g.iter().map(|(i, _)| starts[*i].obstacles).collect();
        match corrector.correct(gpu, &configs, &scenes)? {
            Correction::Succeeded { configs: fixed, .. } => {
                stats.corrections_succeeded += g.len();
                for ((i, o), next) in g.iter().zip(fixed) {
                    corrected.push(Corrected {
                        start: *i,
                        state: o.preceding.clone(),
                        next,
                    });
                }
            }
            Correction::GaveUp { .. } => stats.corrections_given_up += g.len(),
            Correction::Exhausted { .. } => stats.corrections_exhausted += g.len(),
        }
    }
    Ok((corrected, stats))
}
