//! `Robot`: the arm as data — chain (URDF), limits, sphere model, point sets —
//! and CPU forward kinematics (f64), the reference for the GPU kernels.

use std::path::Path;

use glam::DMat4;

use crate::error::{Error, Result};
use crate::robot::chain::Chain;
use crate::robot::limits::JointLimits;
use crate::robot::points::{sample_set, PointSets};
use crate::robot::spheres::SphereModel;

#[derive(Clone, Debug, serde::Deserialize)]
struct PointSetsConfig {
    file: String,
    seed: u64,
    robot: Vec<(String, usize)>,
    loss_source: Vec<(String, usize)>,
    gripper: Vec<(String, usize)>,
    loss_exclude_links: Vec<String>,
}

#[derive(Clone, Debug, serde::Deserialize)]
struct RobotConfig {
    urdf: String,
    base_link: String,
    arm_joints: Vec<String>,
    finger_joints: Vec<String>,
    finger_opening: f64,
    target_frame: String,
    frames: Vec<String>,
    gripper_root: String,
    real_limits: Vec<[f64; 2]>,
    planning_limit_scale: f64,
    acceleration_limits: Vec<f64>,
    neutral: Vec<f64>,
    point_sets: PointSetsConfig,
}

/// Where a robot's files come from: embedded in the binary, or a folder.
pub struct RobotFiles {
    pub robot_json: String,
    pub urdf: String,
    pub spheres_json: String,
    /// `None`: sample the point sets from the sphere model.
    pub points: Option<Vec<u8>>,
}

impl RobotFiles {
    /// The Panda of `assets/panda/`, compiled into the binary.
    pub fn panda() -> Self {
        RobotFiles {
            robot_json: include_str!("../../assets/panda/robot.json").into(),
            urdf: include_str!("../../assets/panda/panda.urdf").into(),
            spheres_json: include_str!("../../assets/panda/spheres.json").into(),
            points: Some(include_bytes!("../../assets/panda/points.safetensors").to_vec()),
        }
    }

    /// A robot folder laid out like `assets/panda/` (robot.json names the rest).
    pub fn from_dir(dir: &Path) -> Result<Self> {
        let read = |name: &str| {
            std::fs::read_to_string(dir.join(name)).map_err(|e| Error::io(dir.join(name), e))
        };
        let robot_json = read("robot.json")?;
        let config: RobotConfig = parse_config(&robot_json)?;
        let points_path = dir.join(&config.point_sets.file);
        let points = if points_path.exists() {
            Some(std::fs::read(&points_path).map_err(|e| Error::io(&points_path, e))?)
        } else {
            None
        };
        Ok(RobotFiles {
            urdf: read(&config.urdf)?,
            spheres_json: read("spheres.json")?,
            robot_json,
            points,
        })
    }
}

fn parse_config(text: &str) -> Result<RobotConfig> {
    serde_json::from_str(text).map_err(|e| Error::Format {
        what: "robot.json".into(),
        message: e.to_string(),
    })
}

#[derive(Clone, Debug)]
pub struct Robot {
    pub chain: Chain,
    pub base: usize,
    /// The reaching frame (`right_gripper`).
    pub target_frame: usize,
    /// The frames reported by FK, in the official order (robofin's 14 arm links).
    pub named_frames: Vec<usize>,
    /// Root of the gripper subtree (`panda_link8`): the gripper at a target pose
    /// is FK of this subtree from `gripper_root_pose(target)`.
    pub gripper_root: usize,
    pub finger_opening: f64,
    pub hard_limits: JointLimits,
    pub published_limits: JointLimits,
    /// The limits the model normalises with.
    pub real_limits: JointLimits,
    pub planning_limit_scale: f64,
    pub velocity_limits: Vec<f64>,
    pub acceleration_limits: Vec<f64>,
    pub neutral: Vec<f64>,
    pub spheres: SphereModel,
    pub points: PointSets,
    /// Links whose points the losses drop.
    pub loss_exclude_links: Vec<String>,
    /// gripper_root ← target frame, at zero finger motion.
    root_to_target: DMat4,
    point_config: PointSetsConfig,
}

impl Robot {
    pub fn panda() -> Result<Self> {
        Self::from_files(RobotFiles::panda())
    }

    pub fn from_files(files: RobotFiles) -> Result<Self> {
        let config = parse_config(&files.robot_json)?;
        let mut variables = config.arm_joints.clone();
        variables.push(
            config
                .finger_joints
                .first()
                .cloned()
                .ok_or_else(|| Error::Format {
                    what: "robot.json".into(),
                    message: "finger_joints is empty".into(),
                })?,
        );
        let chain = Chain::from_urdf(&files.urdf, &config.base_link, &variables)?;
        let arm: Vec<&crate::robot::chain::ChainJoint> = config
            .arm_joints
            .iter()
            .map(|n| chain.joint(n))
            .collect::<Result<_>>()?;
        let hard_limits = JointLimits::new(
            arm.iter().map(|j| j.hard_limits.0).collect(),
            arm.iter().map(|j| j.hard_limits.1).collect(),
        )?;
        let soft: Vec<(f64, f64)> = arm
            .iter()
            .map(|j| j.soft_limits.unwrap_or(j.hard_limits))
            .collect();
        let published_limits = JointLimits::new(
            soft.iter().map(|s| s.0).collect(),
            soft.iter().map(|s| s.1).collect(),
        )?;
        let real_limits = JointLimits::new(
            config.real_limits.iter().map(|l| l[0]).collect(),
            config.real_limits.iter().map(|l| l[1]).collect(),
        )?;
        let dof = config.arm_joints.len();
        for (what, len) in [
            ("real_limits", real_limits.dof()),
            ("acceleration_limits", config.acceleration_limits.len()),
            ("neutral", config.neutral.len()),
        ] {
            if len != dof {
                return Err(Error::shape(
                    format!("robot.json {what}"),
                    format!("{dof} joints"),
                    len,
                ));
            }
        }
        let velocity_limits = arm.iter().map(|j| j.velocity_limit).collect();
        let spheres = SphereModel::from_json(&files.spheres_json, &chain)?;
        let target_frame = chain.frame(&config.target_frame)?;
        let gripper_root = chain.frame(&config.gripper_root)?;
        let named_frames = config
            .frames
            .iter()
            .map(|f| chain.frame(f))
            .collect::<Result<_>>()?;

        // gripper_root ← target: FK of the gripper subtree from an identity root.
        let mut vars = vec![0.0; variables.len()];
        vars[dof] = config.finger_opening;
        let sub = chain.forward_from(&vars, gripper_root, DMat4::IDENTITY);
        if !chain
            .subtree(gripper_root)
            .any(|j| chain.joints[j].child == target_frame)
        {
            return Err(Error::Format {
                what: "robot.json".into(),
                message: "target_frame is not below gripper_root".into(),
            });
        }
        let root_to_target = sub[target_frame];

        let points = match &files.points {
            Some(bytes) => PointSets::from_safetensors(bytes)?,
            None => sample_points(&spheres, &chain, &config.point_sets)?,
        };
        Ok(Robot {
            base: chain.frame(&config.base_link)?,
            chain,
            target_frame,
            named_frames,
            gripper_root,
            finger_opening: config.finger_opening,
            hard_limits,
            published_limits,
            real_limits,
            planning_limit_scale: config.planning_limit_scale,
            velocity_limits,
            acceleration_limits: config.acceleration_limits.clone(),
            neutral: config.neutral.clone(),
            spheres,
            points,
            loss_exclude_links: config.point_sets.loss_exclude_links.clone(),
            root_to_target,
            point_config: config.point_sets,
        })
    }

    /// Arm joints (7 for the Panda).
    pub fn dof(&self) -> usize {
        self.real_limits.dof()
    }

    /// 0.95 × Real: where the planner and IK work.
    pub fn planning_limits(&self) -> JointLimits {
        self.real_limits.scaled(self.planning_limit_scale)
    }

    /// The chain's variables for arm configuration `q`: q then the finger opening.
    pub fn variables(&self, q: &[f64]) -> Result<Vec<f64>> {
        self.real_limits.check(q)?;
        let mut v = q.to_vec();
        v.push(self.finger_opening);
        Ok(v)
    }

    /// World ← frame for every frame of the chain at `q` (base at the origin).
    pub fn fk(&self, q: &[f64]) -> Result<Vec<DMat4>> {
        Ok(self
            .chain
            .forward_from(&self.variables(q)?, self.base, DMat4::IDENTITY))
    }

    /// World ← target frame (`right_gripper`) at `q`.
    pub fn target_pose(&self, q: &[f64]) -> Result<DMat4> {
        Ok(self.fk(q)?[self.target_frame])
    }

    /// World ← gripper root (`panda_link8`) for a target-frame pose.
    pub fn gripper_root_pose(&self, target: DMat4) -> DMat4 {
        target * self.root_to_target.inverse()
    }

    /// The gripper's frames (hand, fingers, …) placed with its target frame at `target`.
    pub fn gripper_fk(&self, target: DMat4) -> Vec<DMat4> {
        let mut vars = vec![0.0; self.dof() + 1];
        vars[self.dof()] = self.finger_opening;
        self.chain
            .forward_from(&vars, self.gripper_root, self.gripper_root_pose(target))
    }

    /// The gripper's scene spheres (hand and fingers; 22 for the Panda) in the
    /// world, with the target frame at `target`: (centre, radius).
    pub fn gripper_spheres(&self, target: DMat4) -> Vec<(glam::DVec3, f64)> {
        let frames = self.gripper_fk(target);
        let below: Vec<usize> = self
            .chain
            .subtree(self.gripper_root)
            .map(|j| self.chain.joints[j].child)
            .collect();
        self.spheres
            .scene
            .iter()
            .filter(|s| below.contains(&s.frame))
            .map(|s| (frames[s.frame].transform_point3(s.centre), s.radius))
            .collect()
    }

    /// Samples fresh point sets from the sphere model with the configured seed
    /// (how `assets/panda/points.safetensors` was made).
    pub fn sample_point_sets(&self, seed: Option<u64>) -> Result<PointSets> {
        let config = PointSetsConfig {
            seed: seed.unwrap_or(self.point_config.seed),
            ..self.point_config.clone()
        };
        sample_points(&self.spheres, &self.chain, &config)
    }

    /// The point set the losses use: the loss source without the excluded links.
    pub fn loss_points(&self) -> crate::robot::points::PointSet {
        self.loss_exclude_links
            .iter()
            .fold(self.points.loss_source.clone(), |set, link| {
                set.without_link(link)
            })
    }
}

fn sample_points(spheres: &SphereModel, chain: &Chain, c: &PointSetsConfig) -> Result<PointSets> {
    // The union of each link's scene spheres (base sphere included) is our link geometry.
    let all = &spheres.scene_all;
    Ok(PointSets {
        robot: sample_set(all, chain, &c.robot, c.seed)?,
        loss_source: sample_set(all, chain, &c.loss_source, c.seed + 1)?,
        gripper: sample_set(all, chain, &c.gripper, c.seed + 2)?,
        source: format!(
            "avoid-everything sphere-union surface sampler, seed {}",
            c.seed
        ),
    })
}
