//! A rolled-out trajectory in one picture: the robot ghosted at a few states
//! (pale at the start, the robot's colour at the end), states that collide
//! with the scene in red, the gripper at the target in green.

use crate::error::Result;
use crate::render::{scene_picture, two_views, ROBOT, TARGET};
use crate::robot::Robot;
use crate::scene::Problem;

/// Colour of a colliding state.
pub const COLLIDING: [f64; 3] = [0.9, 0.12, 0.1];

/// Indices of at most `n` states spread over `len` (first and last included).
pub fn ghost_states(len: usize, n: usize) -> Vec<usize> {
    if len <= n || n < 2 {
        return (0..len).collect();
    }
    let mut v: Vec<usize> = (0..n).map(|i| i * (len - 1) / (n - 1)).collect();
    v.dedup();
    v
}

/// The picture of `trajectory` (radians per state) on `problem`;
/// `colliding[t]` marks state t in red. Two views side by side.
pub fn trajectory_picture(
    robot: &Robot,
    problem: &Problem,
    trajectory: &[Vec<f64>],
    colliding: &[bool],
    ghosts: usize,
    width: u32,
    height: u32,
) -> Result<image::RgbImage> {
    let mut pic = scene_picture(problem).gripper(robot, problem.target.matrix(), TARGET);
    let shown = ghost_states(trajectory.len(), ghosts);
    for (k, &t) in shown.iter().enumerate() {
        // Pale → full colour along the path.
        let a = if shown.len() > 1 {
            0.25 + 0.75 * k as f64 / (shown.len() - 1) as f64
        } else {
            1.0
        };
        let colour = if colliding.get(t).copied().unwrap_or(false) {
            COLLIDING
        } else {
            [0, 1, 2].map(|c| 1.0 - a * (1.0 - ROBOT[c]))
        };
        pic = pic.robot(robot, &trajectory[t], colour)?;
    }
    Ok(two_views(&pic, problem, width, height))
}
