//! CPU twins of the FK kernels, on the same flat layouts (f64 inside).

use glam::{DMat4, DVec3};

use crate::robot::kinematics::{pose_rows, POSE_FLOATS};
use crate::robot::Robot;

/// fk_frames: `vars` [B, n_vars], `roots` [B] → frames [B, n_frames, 12].
/// Frames outside the root's subtree are left as zeros (the kernel never writes them).
pub fn fk_frames(
    robot: &Robot,
    vars: &[f32],
    roots: &[DMat4],
    root: usize,
    root_offset: DMat4,
) -> Vec<f32> {
    let chain = &robot.chain;
    let n_vars = chain.variables.len();
    let n_frames = chain.frames.len();
    let written: Vec<usize> = std::iter::once(root)
        .chain(chain.subtree(root).map(|j| chain.joints[j].child))
        .collect();
    let mut out = vec![0.0f32; roots.len() * n_frames * POSE_FLOATS];
    for (b, root_pose) in roots.iter().enumerate() {
        let v: Vec<f64> = vars[b * n_vars..(b + 1) * n_vars]
            .iter()
            .map(|&x| x as f64)
            .collect();
        let poses = chain.forward_from(&v, root, *root_pose * root_offset);
        for &f in &written {
            let at = (b * n_frames + f) * POSE_FLOATS;
            out[at..at + POSE_FLOATS].copy_from_slice(&pose_rows(poses[f]).concat());
        }
    }
    out
}

/// place_points for one configuration's frames: world (xyz, w) per point.
pub fn place_points(
    frames: &[f32],
    b: usize,
    n_frames: usize,
    local: &[[f32; 4]],
    frame_of: &[u32],
) -> Vec<[f32; 4]> {
    local
        .iter()
        .zip(frame_of)
        .map(|(l, &f)| {
            let at = (b * n_frames + f as usize) * POSE_FLOATS;
            let r = &frames[at..at + POSE_FLOATS];
            let p = DVec3::new(l[0] as f64, l[1] as f64, l[2] as f64);
            let row = |i: usize| {
                r[4 * i] as f64 * p.x
                    + r[4 * i + 1] as f64 * p.y
                    + r[4 * i + 2] as f64 * p.z
                    + r[4 * i + 3] as f64
            };
            [row(0) as f32, row(1) as f32, row(2) as f32, l[3]]
        })
        .collect()
}
