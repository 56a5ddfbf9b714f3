//! The checks every start and target candidate passes (spec-world §4.0): the
//! gripper alone at the pose keeps 5 mm from the scene, and collision-free IK
//! (scene buffer 5 mm strict, self buffer 0, 0.95 × Real limits) succeeds.

use glam::DMat4;
use rand::Rng;

use crate::error::Result;
use crate::robot::Robot;
use crate::scene::collision::{cpu, CollisionRule};
use crate::scene::Obstacles;

/// A candidate: the target-frame pose and an IK configuration reaching it.
#[derive(Clone, Debug)]
pub struct Candidate {
    pub pose: DMat4,
    pub q: Vec<f64>,
}

/// Whether the gripper's spheres (hand and fingers) placed with the target
/// frame at `pose` keep `buffer` from every obstacle (sdf ≥ r + buffer).
pub fn gripper_clear(robot: &Robot, scene: &Obstacles, pose: DMat4, buffer: f64) -> bool {
    let prims = scene.primitives();
    robot
        .gripper_spheres(pose)
        .iter()
        .all(|&(c, r)| prims.iter().all(|p| p.sdf(c) >= r + buffer))
}

/// Gripper check, then collision-free IK; `close_to` picks the nearest of all
/// valid solutions (tabletop passes NEUTRAL), else the first is taken (cubby).
pub fn check_candidate(
    robot: &Robot,
    scene: &Obstacles,
    pose: DMat4,
    retries: usize,
    close_to: Option<&[f64]>,
    rng: &mut impl Rng,
) -> Result<Option<Candidate>> {
    let rule = CollisionRule::PLANNING;
    if !gripper_clear(robot, scene, pose, rule.scene_buffer as f64) {
        return Ok(None);
    }
    let limits = robot.planning_limits();
    let q = robot.collision_free_ik(pose, &limits, retries, close_to, rng, |q| {
        let r = cpu::check(robot, scene, q, rule)?;
        Ok(!r.scene_collision && !r.self_collision)
    })?;
    Ok(q.map(|q| Candidate { pose, q }))
}

/// Pose from a position and the rotation's x, y, z axes (columns).
pub fn pose_from_axes(p: glam::DVec3, x: glam::DVec3, y: glam::DVec3, z: glam::DVec3) -> DMat4 {
    DMat4::from_cols(x.extend(0.0), y.extend(0.0), z.extend(0.0), p.extend(1.0))
}
