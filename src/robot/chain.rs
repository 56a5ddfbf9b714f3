//! The kinematic chain read from a URDF: frames (one per link) and the joints
//! between them, ordered depth-first from the base so that every joint comes
//! after the joint that places its parent, and every subtree is a contiguous
//! range of joints (the gripper's FK from a link8 pose is one such range).

use std::ops::Range;

use glam::{DMat3, DMat4, DVec3, EulerRot};

use crate::error::{Error, Result};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    Fixed,
    Revolute,
    Prismatic,
}

/// How an actuated variable drives a joint: value = multiplier·var + offset.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Drive {
    pub variable: usize,
    pub multiplier: f64,
    pub offset: f64,
}

#[derive(Clone, Debug)]
pub struct ChainJoint {
    pub name: String,
    pub kind: JointKind,
    /// Frame indices.
    pub parent: usize,
    pub child: usize,
    /// Parent ← joint frame at zero motion (URDF origin).
    pub origin: DMat4,
    /// Unit axis in the joint frame.
    pub axis: DVec3,
    /// `None` for fixed joints.
    pub drive: Option<Drive>,
    /// URDF `<limit>` (hard) and `<safety_controller>` soft limits.
    pub hard_limits: (f64, f64),
    pub soft_limits: Option<(f64, f64)>,
    pub velocity_limit: f64,
}

impl ChainJoint {
    /// Joint-frame motion for joint value `v`.
    pub fn motion(&self, v: f64) -> DMat4 {
        match self.kind {
            JointKind::Fixed => DMat4::IDENTITY,
            JointKind::Revolute => DMat4::from_axis_angle(self.axis, v),
            JointKind::Prismatic => DMat4::from_translation(self.axis * v),
        }
    }
}

#[derive(Clone, Debug)]
pub struct Chain {
    /// The URDF's `<robot name>`.
    pub name: String,
    /// Link names; a frame's index is its position here.
    pub frames: Vec<String>,
    /// Depth-first from the base.
    pub joints: Vec<ChainJoint>,
    /// Names of the actuated variables, in the order a configuration lists them.
    pub variables: Vec<String>,
}

/// URDF `rpy` → rotation: R = Rz(yaw)·Ry(pitch)·Rx(roll).
pub fn rpy_matrix(rpy: [f64; 3]) -> DMat3 {
    DMat3::from_euler(EulerRot::ZYX, rpy[2], rpy[1], rpy[0])
}

impl Chain {
    /// Reads a URDF. `base` names the root link; `variables` the actuated joints
    /// in configuration order. Any other movable joint must mimic one of them.
    pub fn from_urdf(text: &str, base: &str, variables: &[String]) -> Result<Chain> {
        let urdf = parse(text)?;
        let frames: Vec<String> = urdf.links.iter().map(|l| l.name.clone()).collect();
        let frame = |name: &str| -> Result<usize> {
            frames
                .iter()
                .position(|f| f == name)
                .ok_or_else(|| Error::Format {
                    what: "URDF".into(),
                    message: format!("joint refers to unknown link {name:?}"),
                })
        };
        if !frames.iter().any(|f| f == base) {
            return Err(Error::Format {
                what: "URDF".into(),
                message: format!("base link {base:?} not found"),
            });
        }
        for v in variables {
            match urdf.joints.iter().find(|j| &j.name == v) {
                None => {
                    return Err(Error::Format {
                        what: "URDF".into(),
                        message: format!("actuated joint {v:?} not found"),
                    })
                }
                Some(j) if matches!(j.joint_type, urdf_rs::JointType::Fixed) => {
                    return Err(Error::Format {
                        what: "URDF".into(),
                        message: format!("actuated joint {v:?} is a fixed joint"),
                    })
                }
                Some(_) => {}
            }
        }

        let mut parsed = Vec::with_capacity(urdf.joints.len());
        for j in &urdf.joints {
            let kind = match j.joint_type {
                urdf_rs::JointType::Fixed => JointKind::Fixed,
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                    JointKind::Revolute
                }
                urdf_rs::JointType::Prismatic => JointKind::Prismatic,
                ref other => {
                    return Err(Error::Format {
                        what: "URDF".into(),
                        message: format!("joint {:?} has unsupported type {other:?}", j.name),
                    })
                }
            };
            let drive = if kind == JointKind::Fixed {
                None
            } else if let Some(v) = variables.iter().position(|v| v == &j.name) {
                Some(Drive {
                    variable: v,
                    multiplier: 1.0,
                    offset: 0.0,
                })
            } else if let Some(m) = &j.mimic {
                let v = variables
                    .iter()
                    .position(|v| v == &m.joint)
                    .ok_or_else(|| Error::Format {
                        what: "URDF".into(),
                        message: format!(
                            "joint {:?} mimics {:?}, which is not actuated",
                            j.name, m.joint
                        ),
                    })?;
                Some(Drive {
                    variable: v,
                    multiplier: m.multiplier.unwrap_or(1.0),
                    offset: m.offset.unwrap_or(0.0),
                })
            } else {
                return Err(Error::Format {
                    what: "URDF".into(),
                    message: format!("movable joint {:?} is neither actuated nor a mimic", j.name),
                });
            };
            let axis = DVec3::from(j.axis.xyz.0);
            check_joint_numbers(j, axis)?;
            let origin = DMat4::from_rotation_translation(
                glam::DQuat::from_mat3(&rpy_matrix(j.origin.rpy.0)),
                DVec3::from(j.origin.xyz.0),
            );
            parsed.push(ChainJoint {
                name: j.name.clone(),
                kind,
                parent: frame(&j.parent.link)?,
                child: frame(&j.child.link)?,
                origin,
                axis: axis.normalize(),
                drive,
                hard_limits: (j.limit.lower, j.limit.upper),
                soft_limits: j
                    .safety_controller
                    .as_ref()
                    .map(|s| (s.soft_lower_limit, s.soft_upper_limit)),
                velocity_limit: j.limit.velocity,
            });
        }

        // Depth-first order from the base; every link must be reached exactly once.
        let joints = depth_first(&parsed, frame(base)?, frames.len())?;
        if joints.len() + 1 != frames.len() {
            return Err(Error::Format {
                what: "URDF".into(),
                message: format!(
                    "{} links are not connected to {base:?}",
                    frames.len() - 1 - joints.len()
                ),
            });
        }
        Ok(Chain {
            name: urdf.name.clone(),
            frames,
            joints,
            variables: variables.to_vec(),
        })
    }

    /// The URDF's root: its one link that is no joint's child.
    pub fn urdf_root(text: &str) -> Result<String> {
        let urdf = parse(text)?;
        let roots: Vec<&str> = urdf
            .links
            .iter()
            .map(|l| l.name.as_str())
            .filter(|l| !urdf.joints.iter().any(|j| j.child.link == *l))
            .collect();
        match roots[..] {
            [root] => Ok(root.to_string()),
            _ => Err(Error::Format {
                what: "URDF".into(),
                message: format!("expected one root link, found {roots:?}; name base_link"),
            }),
        }
    }

    /// The movable joints that mimic no other, depth-first from `base`: a
    /// robot's actuated joints when its config does not list them.
    pub fn free_joints(text: &str, base: &str) -> Result<Vec<String>> {
        let urdf = parse(text)?;
        let free: Vec<String> = urdf
            .joints
            .iter()
            .filter(|j| j.mimic.is_none())
            .filter(|j| !matches!(j.joint_type, urdf_rs::JointType::Fixed))
            .map(|j| j.name.clone())
            .collect();
        let chain = Chain::from_urdf(text, base, &free)?;
        Ok(chain
            .joints
            .iter()
            .filter(|j| free.contains(&j.name))
            .map(|j| j.name.clone())
            .collect())
    }

    pub fn frame(&self, name: &str) -> Result<usize> {
        self.frames
            .iter()
            .position(|f| f == name)
            .ok_or_else(|| Error::invalid("frame", format!("{name:?} is not a link of the robot")))
    }

    pub fn joint(&self, name: &str) -> Result<&ChainJoint> {
        self.joints
            .iter()
            .find(|j| j.name == name)
            .ok_or_else(|| Error::invalid("joint", format!("{name:?} is not a joint of the robot")))
    }

    /// The joints below frame `root`: a contiguous range in depth-first order.
    pub fn subtree(&self, root: usize) -> Range<usize> {
        let mut inside = vec![false; self.frames.len()];
        inside[root] = true;
        let mut range: Option<Range<usize>> = None;
        for (i, j) in self.joints.iter().enumerate() {
            if inside[j.parent] {
                inside[j.child] = true;
                range = Some(match range {
                    None => i..i + 1,
                    Some(r) => r.start..i + 1,
                });
            }
        }
        range.unwrap_or(0..0)
    }

    /// Pose of every frame (world ← frame) with `root` placed at `root_pose`;
    /// frames outside `root`'s subtree are left at the identity.
    pub fn forward_from(&self, variables: &[f64], root: usize, root_pose: DMat4) -> Vec<DMat4> {
        let mut poses = vec![DMat4::IDENTITY; self.frames.len()];
        poses[root] = root_pose;
        for j in &self.joints[self.subtree(root)] {
            let v = j
                .drive
                .map_or(0.0, |d| d.multiplier * variables[d.variable] + d.offset);
            poses[j.child] = poses[j.parent] * j.origin * j.motion(v);
        }
        poses
    }
}

fn parse(text: &str) -> Result<urdf_rs::Robot> {
    urdf_rs::read_from_string(text).map_err(|e| Error::Format {
        what: "URDF".into(),
        message: e.to_string(),
    })
}

/// Joints in depth-first order from `base`; errors on a link with two parents.
fn depth_first(joints: &[ChainJoint], base: usize, n_frames: usize) -> Result<Vec<ChainJoint>> {
    let mut out = Vec::with_capacity(joints.len());
    let mut reached = vec![false; n_frames];
    reached[base] = true;
    // A stack of each open frame's unvisited children, reversed so that
    // children are visited in file order.
    let mut pending: Vec<Vec<usize>> = Vec::new();
    let children = |f: usize| -> Vec<usize> {
        (0..joints.len())
            .filter(|&i| joints[i].parent == f)
            .rev()
            .collect()
    };
    pending.push(children(base));
    while let Some(top) = pending.last_mut() {
        match top.pop() {
            None => {
                pending.pop();
            }
            Some(i) => {
                let child = joints[i].child;
                if reached[child] {
                    return Err(Error::Format {
                        what: "URDF".into(),
                        message: format!("link index {child} has two parents or closes a loop"),
                    });
                }
                reached[child] = true;
                out.push(joints[i].clone());
                pending.push(children(child));
            }
        }
    }
    Ok(out)
}

/// A joint's numbers, refused when not finite, when its origin lies
/// absurdly far (over 1 km: its FK would overflow), or when its axis is zero
/// (which direction was meant cannot be known).
fn check_joint_numbers(j: &urdf_rs::Joint, axis: DVec3) -> Result<()> {
    let bad = |why: String| {
        Err(Error::Format {
            what: "URDF".into(),
            message: format!("joint {:?}: {why}", j.name),
        })
    };
    let (xyz, rpy) = (j.origin.xyz.0, j.origin.rpy.0);
    if xyz.iter().chain(&rpy).any(|v| !v.is_finite()) {
        return bad(format!("origin xyz {xyz:?} rpy {rpy:?} is not finite"));
    }
    if xyz.iter().any(|v| v.abs() > 1e3) {
        return bad(format!(
            "origin xyz {xyz:?} is more than 1 km from its parent"
        ));
    }
    if !axis.is_finite() || axis.length() < 1e-9 {
        return bad(format!("axis {:?} is not a direction", j.axis.xyz.0));
    }
    let l = &j.limit;
    if [l.lower, l.upper, l.velocity, l.effort]
        .iter()
        .any(|v| !v.is_finite())
        || l.lower > l.upper
    {
        return bad(format!(
            "limit lower {} upper {} velocity {} is not a range",
            l.lower, l.upper, l.velocity
        ));
    }
    if let Some(m) = &j.mimic {
        if [m.multiplier, m.offset]
            .iter()
            .flatten()
            .any(|v| !v.is_finite())
        {
            return bad("mimic multiplier / offset is not finite".into());
        }
    }
    Ok(())
}
