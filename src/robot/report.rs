//! FK as JSON for `avoid robot fk`: named frames, the target pose, spheres.

use glam::{DMat3, DMat4, DQuat};
use serde::Serialize;

use crate::error::Result;
use crate::robot::Robot;

#[derive(Serialize)]
pub struct PoseJson {
    pub position: [f64; 3],
    /// w, x, y, z (the project's convention).
    pub quaternion: [f64; 4],
    /// Row-major 4×4, world ← frame.
    pub matrix: [[f64; 4]; 4],
}

impl PoseJson {
    pub fn of(m: DMat4) -> Self {
        let q = DQuat::from_mat3(&DMat3::from_mat4(m)).normalize();
        let rows = m.transpose().to_cols_array_2d();
        PoseJson {
            position: m.w_axis.truncate().to_array(),
            quaternion: [q.w, q.x, q.y, q.z],
            matrix: rows,
        }
    }
}

#[derive(Serialize)]
pub struct FrameJson {
    pub name: String,
    #[serde(flatten)]
    pub pose: PoseJson,
}

#[derive(Serialize)]
pub struct SphereJson {
    pub link: String,
    pub centre: [f64; 3],
    pub radius: f64,
}

#[derive(Serialize)]
pub struct FkReport {
    pub q: Vec<f64>,
    /// Values of the locked joints (the Panda's finger opening).
    pub locked: Vec<f64>,
    pub target_frame: String,
    pub target: PoseJson,
    pub frames: Vec<FrameJson>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spheres: Option<Vec<SphereJson>>,
}

pub fn fk_report(robot: &Robot, q: &[f64], with_spheres: bool) -> Result<FkReport> {
    let poses = robot.fk(q)?;
    let frames = robot
        .named_frames
        .iter()
        .map(|&f| FrameJson {
            name: robot.chain.frames[f].clone(),
            pose: PoseJson::of(poses[f]),
        })
        .collect();
    let spheres = with_spheres.then(|| {
        robot
            .spheres
            .scene
            .iter()
            .map(|s| SphereJson {
                link: robot.chain.frames[s.frame].clone(),
                centre: poses[s.frame].transform_point3(s.centre).to_array(),
                radius: s.radius,
            })
            .collect()
    });
    Ok(FkReport {
        q: q.to_vec(),
        locked: robot.locked.clone(),
        target_frame: robot.chain.frames[robot.target_frame].clone(),
        target: PoseJson::of(poses[robot.target_frame]),
        frames,
        spheres,
    })
}
