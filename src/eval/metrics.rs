//! The evaluation metrics (spec-models §7.1; the paper's §5.1), from rolled-out
//! trajectories. Per problem: reaching, scene and self collision over the
//! trajectory cut at its first reaching state, the final errors, joint-limit
//! violations. Over a set: the paper's SR (self-collision included), SCR, RSR,
//! and the released code's numbers beside them.

use glam::DMat4;

use crate::error::Result;
use crate::robot::Robot;
use crate::rollout::Outcome;

/// One problem's result.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ProblemResult {
    pub index: usize,
    /// First reaching state (0 = the start), if any.
    pub reached_at: Option<usize>,
    pub scene_collision: bool,
    pub self_collision: bool,
    /// Any state of the cut trajectory outside the published limits (± 1e-5).
    pub joint_limit_violation: bool,
    /// Of the cut trajectory's last state: ‖p − p_target‖ (cm) and the rotation angle (°).
    pub position_error_cm: f64,
    pub orientation_error_deg: f64,
    /// The closest the gripper came to the target's position over the cut
    /// trajectory (cm): the paper's "reaching error" (§5.1). A policy that
    /// passes the target and drifts on shows it where the final error cannot.
    pub closest_position_cm: f64,
    /// States in the cut trajectory.
    pub states: usize,
}

impl ProblemResult {
    pub fn reached(&self) -> bool {
        self.reached_at.is_some()
    }
    /// The paper's success: reaches, and no scene or self collision on the way.
    pub fn success(&self) -> bool {
        self.reached() && !self.scene_collision && !self.self_collision
    }
    /// The released code's success: reaches with no scene collision (no self check).
    pub fn released_success(&self) -> bool {
        self.reached() && !self.scene_collision
    }
}

/// Position (m) and rotation-angle (°) error of `pose` against `target`, as
/// the reaching check measures them.
pub fn pose_errors(pose: DMat4, target: DMat4) -> (f64, f64) {
    let pos = (pose.w_axis.truncate() - target.w_axis.truncate()).length();
    let r = glam::DMat3::from_mat4(pose) * glam::DMat3::from_mat4(target).transpose();
    let tr = r.x_axis.x + r.y_axis.y + r.z_axis.z;
    let ang = ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
    (pos, ang.abs())
}

/// Judges one rolled-out problem (errors in f64 from the CPU FK).
pub fn judge(robot: &Robot, index: usize, target: DMat4, o: &Outcome) -> Result<ProblemResult> {
    let cut = o.cut();
    let last = cut.last().expect("a trajectory holds at least its start");
    let (pos, ang) = pose_errors(robot.target_pose(last)?, target);
    let mut closest = f64::INFINITY;
    for q in cut {
        closest = closest.min(pose_errors(robot.target_pose(q)?, target).0);
    }
    Ok(ProblemResult {
        index,
        reached_at: o.reached_at(),
        scene_collision: o.scene_collision(),
        self_collision: o.self_collision(),
        joint_limit_violation: cut.iter().any(|q| !robot.published_limits.contains(q)),
        position_error_cm: pos * 100.0,
        orientation_error_deg: ang,
        closest_position_cm: closest * 100.0,
        states: cut.len(),
    })
}

/// A set's metrics, in percent where a rate.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Summary {
    pub problems: usize,
    /// Paper: % reaching without scene or self collision.
    pub success_rate: f64,
    /// Paper: % of the reaching problems whose path collides with the scene.
    pub scene_collision_rate_of_reached: Option<f64>,
    /// Paper: % reaching within 1 cm and 15°.
    pub reaching_success_rate: f64,
    /// Released code: % of all problems whose path collides with the scene.
    pub collision_rate: f64,
    /// Released code: % reaching with no scene collision (no self check).
    pub released_success_rate: f64,
    pub self_collision_rate: f64,
    pub joint_limit_violation_rate: f64,
    pub mean_position_error_cm: f64,
    pub mean_orientation_error_deg: f64,
    /// The mean of the problems' closest approach (the paper's reaching error).
    pub mean_closest_position_cm: f64,
    /// Over the problems that reach.
    pub mean_steps_to_reach: Option<f64>,
}

fn percent(n: usize, of: usize) -> f64 {
    if of == 0 {
        0.0
    } else {
        100.0 * n as f64 / of as f64
    }
}

impl Summary {
    pub fn of(results: &[ProblemResult]) -> Summary {
        let n = results.len();
        let count = |f: &dyn Fn(&ProblemResult) -> bool| results.iter().filter(|r| f(r)).count();
        let reached: Vec<&ProblemResult> = results.iter().filter(|r| r.reached()).collect();
        let mean = |f: &dyn Fn(&ProblemResult) -> f64| {
            if n == 0 {
                0.0
            } else {
                results.iter().map(f).sum::<f64>() / n as f64
            }
        };
        Summary {
            problems: n,
            success_rate: percent(count(&|r| r.success()), n),
            scene_collision_rate_of_reached: (!reached.is_empty()).then(|| {
                percent(
                    reached.iter().filter(|r| r.scene_collision).count(),
                    reached.len(),
                )
            }),
            reaching_success_rate: percent(reached.len(), n),
            collision_rate: percent(count(&|r| r.scene_collision), n),
            released_success_rate: percent(count(&|r| r.released_success()), n),
            self_collision_rate: percent(count(&|r| r.self_collision), n),
            joint_limit_violation_rate: percent(count(&|r| r.joint_limit_violation), n),
            mean_position_error_cm: mean(&|r| r.position_error_cm),
            mean_orientation_error_deg: mean(&|r| r.orientation_error_deg),
            mean_closest_position_cm: mean(&|r| r.closest_position_cm),
            mean_steps_to_reach: (!reached.is_empty()).then(|| {
                reached
                    .iter()
                    .map(|r| r.reached_at.unwrap() as f64)
                    .sum::<f64>()
                    / reached.len() as f64
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rollout::kernels::Status;

    #[test]
    fn the_closest_approach_is_the_nearest_state_not_the_last() {
        let robot = Robot::panda().unwrap();
        let at_target = robot.neutral.clone();
        let target = robot.target_pose(&at_target).unwrap();
        let mut away = at_target.clone();
        away[0] += 0.5;
        let mut further = at_target.clone();
        further[0] += 1.0;
        // Passes through the target and drifts on: never judged as reaching.
        let o = Outcome {
            trajectory: vec![away.clone(), at_target, further.clone()],
            status: Status::fresh(false),
            preceding: Vec::new(),
            colliding: None,
        };
        let r = judge(&robot, 0, target, &o).unwrap();
        assert!(r.closest_position_cm < 1e-9, "{r:?}");
        let last = pose_errors(robot.target_pose(&further).unwrap(), target).0;
        assert!(
            (r.position_error_cm - 100.0 * last).abs() < 1e-9 && last > 0.1,
            "{r:?}"
        );
    }
}
