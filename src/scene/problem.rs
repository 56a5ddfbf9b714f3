//! Problems and problem sets, and their file format.
//!
//! A problem set is one JSON file:
//! ```text
//! { "format": "avoid-everything/problems/1",
//!   "problems": [ { "env": "cubby", "seed": 1, "index": 0,
//!                   "obstacles": { "cuboids":   [{"centre": [x,y,z], "dims": [dx,dy,dz], "quaternion": [w,x,y,z]}],
//!                                  "cylinders": [{"centre": [x,y,z], "radius": r, "height": h, "quaternion": [w,x,y,z]}] },
//!                   "start": [q1..q7],
//!                   "target": { "position": [x,y,z], "quaternion": [w,x,y,z] },
//!                   "goal": [q1..q7] } ] }
//! ```
//! Radians and metres; `target` is the right_gripper pose; `goal` (optional)
//! is a configuration that reaches it; env/seed/index say how it was made.

use std::path::Path;

use glam::{DMat3, DMat4, DQuat, DVec3};

use crate::error::{Error, Result};
use crate::scene::kind::EnvKind;
use crate::scene::Obstacles;

pub const FORMAT: &str = "avoid-everything/problems/1";

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Pose {
    pub position: [f64; 3],
    /// w, x, y, z.
    pub quaternion: [f64; 4],
}

impl Pose {
    pub fn of(m: DMat4) -> Self {
        let q = DQuat::from_mat3(&DMat3::from_mat4(m)).normalize();
        Pose {
            position: m.w_axis.truncate().to_array(),
            quaternion: [q.w, q.x, q.y, q.z],
        }
    }
    pub fn matrix(&self) -> DMat4 {
        let r = crate::scene::primitives::rotation(self.quaternion);
        DMat4::from_mat3_translation(r, DVec3::from(self.position))
    }
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Problem {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub env: Option<EnvKind>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub index: Option<u64>,
    pub obstacles: Obstacles,
    pub start: Vec<f64>,
    pub target: Pose,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal: Option<Vec<f64>>,
}

impl Problem {
    pub fn new(
        obstacles: Obstacles,
        start: Vec<f64>,
        target: DMat4,
        goal: Option<Vec<f64>>,
    ) -> Self {
        Problem {
            env: None,
            seed: None,
            index: None,
            obstacles,
            start,
            target: Pose::of(target),
            goal,
        }
    }

    fn validate(&self, i: usize, dof: usize) -> Result<()> {
        let bad = |why: String| {
            Err(Error::Format {
                what: format!("problem {i}"),
                message: why,
            })
        };
        self.obstacles.validate().or_else(|e| bad(e.to_string()))?;
        if self.start.len() != dof || self.start.iter().any(|v| !v.is_finite()) {
            return bad(format!(
                "start must be {dof} finite joint angles, got {:?}",
                self.start
            ));
        }
        if let Some(g) = &self.goal {
            if g.len() != dof || g.iter().any(|v| !v.is_finite()) {
                return bad(format!("goal must be {dof} finite joint angles, got {g:?}"));
            }
        }
        let t = &self.target;
        if t.position
            .iter()
            .chain(&t.quaternion)
            .any(|v| !v.is_finite())
        {
            return bad("target has a non-finite value".into());
        }
        let n: f64 = t.quaternion.iter().map(|v| v * v).sum::<f64>().sqrt();
        if (n - 1.0).abs() > 1e-3 {
            return bad(format!("target quaternion has norm {n}, expected 1"));
        }
        Ok(())
    }
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ProblemSet {
    pub format: String,
    pub problems: Vec<Problem>,
}

impl ProblemSet {
    pub fn new(problems: Vec<Problem>) -> Self {
        ProblemSet {
            format: FORMAT.into(),
            problems,
        }
    }

    pub fn from_json(text: &str, dof: usize) -> Result<Self> {
        let set: ProblemSet = serde_json::from_str(text).map_err(|e| Error::Format {
            what: "problem set".into(),
            message: e.to_string(),
        })?;
        if set.format != FORMAT {
            return Err(Error::Format {
                what: "problem set".into(),
                message: format!("format {:?}, expected {FORMAT:?}", set.format),
            });
        }
        for (i, p) in set.problems.iter().enumerate() {
            p.validate(i, dof)?;
        }
        Ok(set)
    }

    pub fn load(path: &Path, dof: usize) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_json(&text, dof).map_err(|e| match e {
            Error::Format { what, message } => Error::Format {
                what: format!("{}: {what}", path.display()),
                message,
            },
            other => other,
        })
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(|e| Error::Format {
            what: "problem set".into(),
            message: e.to_string(),
        })?;
        crate::fsutil::write_atomic(path, text.as_bytes())
    }
}
