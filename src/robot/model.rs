//! `Robot`: the arm as data — chain (URDF), limits, sphere model, point sets —
//! and CPU forward kinematics (f64), the reference for the GPU kernels.

use std::path::Path;

use glam::DMat4;

use crate::error::{Error, Result};
use crate::robot::chain::Chain;
use crate::robot::config::{share_by_weight, LinkCounts, RobotConfig, DEFAULT_ACCELERATION};
use crate::robot::files::RobotFiles;
use crate::robot::limits::JointLimits;
use crate::robot::points::{sample_set, PointSets};
use crate::robot::spheres::{parse_sphere_file, SelfCollisionRules, SphereModel};

#[derive(Clone, Debug)]
pub struct Robot {
    pub chain: Chain,
    pub base: usize,
    /// The reaching frame (the Panda's `right_gripper`).
    pub target_frame: usize,
    /// The frames reported by FK, in order (the Panda's: robofin's 14 arm links).
    pub named_frames: Vec<usize>,
    /// Root of the gripper subtree (`panda_link8`): the gripper at a target pose
    /// is FK of this subtree from `gripper_root_pose(target)`.
    pub gripper_root: usize,
    /// Values of the locked joints (the Panda's finger, 0.04 m), the chain's
    /// variables after the arm's.
    pub locked: Vec<f64>,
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
    point_counts: PointCounts,
}

/// Resolved per-link counts of the three point sets and their seed.
#[derive(Clone, Debug)]
struct PointCounts {
    seed: u64,
    robot: LinkCounts,
    loss_source: LinkCounts,
    gripper: LinkCounts,
}

fn format_error(message: impl Into<String>) -> Error {
    Error::Format {
        what: "robot.toml".into(),
        message: message.into(),
    }
}

impl Robot {
    pub fn panda() -> Result<Self> {
        Self::from_files(RobotFiles::panda())
    }

    /// `--robot PATH`, or the shipped Panda when `None`.
    pub fn load(path: Option<&Path>) -> Result<Self> {
        match path {
            None => Self::panda(),
            Some(p) => Self::from_files(RobotFiles::load(p)?),
        }
    }

    pub fn from_files(files: RobotFiles) -> Result<Self> {
        let config = RobotConfig::parse(&files.robot_toml, "robot.toml")?;
        let base_link = match &config.base_link {
            Some(b) => b.clone(),
            None => Chain::urdf_root(&files.urdf)?,
        };
        let locked_names: Vec<String> = config.lock_joints.keys().cloned().collect();
        let arm_joints = match &config.joints {
            Some(j) => j.clone(),
            None => Chain::free_joints(&files.urdf, &base_link)?
                .into_iter()
                .filter(|j| !config.lock_joints.contains_key(j))
                .collect(),
        };
        if arm_joints.is_empty() {
            return Err(format_error("the robot has no actuated joints"));
        }
        if let Some(j) = arm_joints
            .iter()
            .find(|j| config.lock_joints.contains_key(*j))
        {
            return Err(format_error(format!(
                "joint {j:?} is both actuated and locked"
            )));
        }
        let dof = arm_joints.len();
        crate::robot::check_dof("robot.toml joints", dof)?;
        let variables: Vec<String> = arm_joints.iter().chain(&locked_names).cloned().collect();
        let chain = Chain::from_urdf(&files.urdf, &base_link, &variables)?;
        let locked: Vec<f64> = config.lock_joints.values().copied().collect();
        let arm: Vec<&crate::robot::chain::ChainJoint> = arm_joints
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
        let real_limits = match &config.real_limits {
            Some(l) => JointLimits::new(
                l.iter().map(|l| l[0]).collect(),
                l.iter().map(|l| l[1]).collect(),
            )?,
            None => published_limits.clone(),
        };
        let acceleration_limits = config
            .acceleration_limits
            .clone()
            .unwrap_or_else(|| vec![DEFAULT_ACCELERATION; dof]);
        let neutral = config.neutral.clone().unwrap_or_else(|| {
            (0..dof)
                .map(|i| 0.5 * (real_limits.lower[i] + real_limits.upper[i]))
                .collect()
        });
        for (what, len) in [
            ("real_limits", real_limits.dof()),
            ("acceleration_limits", acceleration_limits.len()),
            ("neutral", neutral.len()),
        ] {
            if len != dof {
                return Err(Error::shape(
                    format!("robot.toml {what}"),
                    format!("{dof} joints"),
                    len,
                ));
            }
        }
        let velocity_limits = arm.iter().map(|j| j.velocity_limit).collect();

        let scene_spheres = parse_sphere_file(&files.collision_spheres, &config.collision_spheres)?;
        let self_spheres = match (&files.self_spheres, &config.self_collision_spheres) {
            (Some(text), Some(name)) => parse_sphere_file(text, name)?,
            _ => scene_spheres.clone(),
        };
        let base_only = vec![base_link.clone()];
        let spheres = SphereModel::new(
            &scene_spheres,
            &self_spheres,
            config.scene_exclude_links.as_ref().unwrap_or(&base_only),
            SelfCollisionRules {
                ignore: config.self_collision_ignore.as_ref(),
                buffer: &config.self_collision_buffer,
            },
            &chain,
        )?;
        let target_frame = chain.frame(&config.ee_link)?;
        let gripper_root = match &config.gripper_root {
            Some(g) => chain.frame(g)?,
            None => chain.joint(&arm_joints[dof - 1])?.child,
        };
        let named_frames = match &config.frames {
            Some(f) => f.iter().map(|f| chain.frame(f)).collect::<Result<_>>()?,
            None => std::iter::once(chain.frame(&base_link)?)
                .chain(chain.joints.iter().map(|j| j.child))
                .collect(),
        };

        // gripper_root ← target: FK of the gripper subtree from an identity root.
        let mut vars = vec![0.0; dof];
        vars.extend(&locked);
        let sub = chain.forward_from(&vars, gripper_root, DMat4::IDENTITY);
        if target_frame != gripper_root
            && !chain
                .subtree(gripper_root)
                .any(|j| chain.joints[j].child == target_frame)
        {
            return Err(format_error(format!(
                "ee_link {:?} is not below gripper_root {:?}",
                config.ee_link, chain.frames[gripper_root]
            )));
        }
        let root_to_target = sub[target_frame];

        let point_counts = point_counts(&config, &spheres, &chain, gripper_root)?;
        let points = match &files.points {
            Some(bytes) => PointSets::from_safetensors(bytes)?,
            None => sample_points(&spheres, &chain, &point_counts)?,
        };
        Ok(Robot {
            base: chain.frame(&base_link)?,
            chain,
            target_frame,
            named_frames,
            gripper_root,
            locked,
            hard_limits,
            published_limits,
            real_limits,
            planning_limit_scale: config.planning_limit_scale,
            velocity_limits,
            acceleration_limits,
            neutral,
            spheres,
            points,
            loss_exclude_links: config
                .points
                .loss_exclude_links
                .clone()
                .unwrap_or(base_only),
            root_to_target,
            point_counts,
        })
    }

    /// "panda (7 joints, 58 scene spheres)": what a report names.
    pub fn describe(&self) -> String {
        format!(
            "{} ({} joints, {} scene spheres)",
            self.chain.name,
            self.dof(),
            self.spheres.scene.len()
        )
    }

    /// Arm joints (7 for the Panda).
    pub fn dof(&self) -> usize {
        self.real_limits.dof()
    }

    /// 0.95 × Real: where the planner and IK work.
    pub fn planning_limits(&self) -> JointLimits {
        self.real_limits.scaled(self.planning_limit_scale)
    }

    /// The chain's variables for arm configuration `q`: q then the locked joints.
    pub fn variables(&self, q: &[f64]) -> Result<Vec<f64>> {
        self.real_limits.check(q)?;
        let mut v = q.to_vec();
        v.extend(&self.locked);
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
        let mut vars = vec![0.0; self.dof()];
        vars.extend(&self.locked);
        self.chain
            .forward_from(&vars, self.gripper_root, self.gripper_root_pose(target))
    }

    /// The gripper's frames: its root and every link below it.
    pub fn gripper_links(&self) -> Vec<usize> {
        std::iter::once(self.gripper_root)
            .chain(
                self.chain
                    .subtree(self.gripper_root)
                    .map(|j| self.chain.joints[j].child),
            )
            .collect()
    }

    /// The gripper's scene spheres (hand and fingers; 22 for the Panda) in the
    /// world, with the target frame at `target`: (centre, radius).
    pub fn gripper_spheres(&self, target: DMat4) -> Vec<(glam::DVec3, f64)> {
        let frames = self.gripper_fk(target);
        let below = self.gripper_links();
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
        let counts = PointCounts {
            seed: seed.unwrap_or(self.point_counts.seed),
            ..self.point_counts.clone()
        };
        sample_points(&self.spheres, &self.chain, &counts)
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

fn sample_points(spheres: &SphereModel, chain: &Chain, c: &PointCounts) -> Result<PointSets> {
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

/// The configured per-link counts, or the totals shared by sphere area over
/// the links that have scene spheres (the gripper's: below gripper_root).
fn point_counts(
    config: &RobotConfig,
    spheres: &SphereModel,
    chain: &Chain,
    gripper_root: usize,
) -> Result<PointCounts> {
    let area = |frames: &dyn Fn(usize) -> bool| -> Vec<(String, f64)> {
        let mut links: Vec<(String, f64)> = Vec::new();
        for s in spheres.scene_all.iter().filter(|s| frames(s.frame)) {
            let name = &chain.frames[s.frame];
            let a = 4.0 * std::f64::consts::PI * s.radius * s.radius;
            match links.iter_mut().find(|l| &l.0 == name) {
                Some(l) => l.1 += a,
                None => links.push((name.clone(), a)),
            }
        }
        links
    };
    let mut gripper: Vec<usize> = vec![gripper_root];
    gripper.extend(chain.subtree(gripper_root).map(|j| chain.joints[j].child));
    let p = &config.points;
    let pick = |given: &Option<LinkCounts>, total: usize, links: Vec<(String, f64)>| match given {
        Some(c) => Ok(c.clone()),
        None => share_by_weight(&links, total),
    };
    Ok(PointCounts {
        seed: p.seed,
        robot: pick(&p.robot, p.robot_total, area(&|_| true))?,
        loss_source: pick(&p.loss_source, p.loss_total, area(&|_| true))?,
        gripper: pick(&p.gripper, p.gripper_total, area(&|f| gripper.contains(&f)))?,
    })
}
