//! `robot.toml`: what a URDF does not say about an arm as this project uses
//! it. Every field but `urdf` and `ee_link` has a default (documented on the
//! field and in assets/README.md), so a short file describes a new arm; the
//! shipped Panda states its values in full. cuRobo robot configs are read into
//! this same struct (`curobo.rs`), so there is one path from here on.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Per-link point counts, in label order.
pub type LinkCounts = Vec<(String, usize)>;

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// The URDF, relative to the folder.
    pub urdf: String,
    /// Root link. Default: the URDF's one link that is no joint's child.
    #[serde(default)]
    pub base_link: Option<String>,
    /// The reaching frame: targets are poses of this link.
    pub ee_link: String,
    /// Actuated joints in configuration order (cuRobo `cspace.joint_names`).
    /// Default: every movable joint that is neither locked nor a mimic, in
    /// depth-first order from the base.
    #[serde(default)]
    pub joints: Option<Vec<String>>,
    /// Joints held at a value (fingers): cuRobo `lock_joints`.
    #[serde(default)]
    pub lock_joints: BTreeMap<String, f64>,
    /// The neutral configuration (cuRobo `retract_config`). Default: the
    /// midpoint of the limits.
    #[serde(default)]
    pub neutral: Option<Vec<f64>>,
    /// Scene-collision spheres, cuRobo's sphere-file format, relative to the folder.
    #[serde(default = "default_sphere_file")]
    pub collision_spheres: String,
    /// Self-collision spheres when they differ from the scene ones (the Panda's
    /// have no fingers). Default: the scene spheres.
    #[serde(default)]
    pub self_collision_spheres: Option<String>,
    /// Link pairs whose spheres are never tested against each other (either
    /// direction); spheres of one link never are. Default: each link with its
    /// nearest ancestor that has spheres.
    #[serde(default)]
    pub self_collision_ignore: Option<BTreeMap<String, Vec<String>>>,
    /// Metres added to a link's self-collision radii (cuRobo's meaning).
    #[serde(default)]
    pub self_collision_buffer: BTreeMap<String, f64>,
    /// Links whose spheres the scene checks skip. Default: the base link.
    #[serde(default)]
    pub scene_exclude_links: Option<Vec<String>>,
    /// Root of the subtree drawn at the target (MπFormer's target points).
    /// Default: the child link of the last actuated joint.
    #[serde(default)]
    pub gripper_root: Option<String>,
    /// Limits the model normalises with. Default: the URDF's (its soft limits
    /// where it gives them).
    #[serde(default)]
    pub real_limits: Option<Vec<[f64; 2]>>,
    /// Planner and IK work within this fraction of the limits.
    #[serde(default = "default_planning_limit_scale")]
    pub planning_limit_scale: f64,
    /// rad/s² (or m/s²) per joint, for the expert's time parameterisation.
    /// Default: `DEFAULT_ACCELERATION` for every joint.
    #[serde(default)]
    pub acceleration_limits: Option<Vec<f64>>,
    /// Frames FK reports list, in order. Default: every link, depth-first.
    #[serde(default)]
    pub frames: Option<Vec<String>>,
    #[serde(default)]
    pub points: PointsConfig,
}

/// The point sets MπFormer and the losses use, sampled on the sphere model.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PointsConfig {
    /// A cached file of the sets (safetensors, relative to the folder); used
    /// when present, else the sets are sampled.
    #[serde(default = "default_points_file")]
    pub file: String,
    #[serde(default = "default_points_seed")]
    pub seed: u64,
    /// Per-link counts of the model's robot points. Default: `robot_total`
    /// shared over the links with scene spheres by their sphere area.
    #[serde(default)]
    pub robot: Option<LinkCounts>,
    #[serde(default = "default_robot_total")]
    pub robot_total: usize,
    /// The loss's source set (default: `loss_total` by sphere area).
    #[serde(default)]
    pub loss_source: Option<LinkCounts>,
    #[serde(default = "default_loss_total")]
    pub loss_total: usize,
    /// The target (gripper) set, over the links below `gripper_root`
    /// (default: `gripper_total` by sphere area).
    #[serde(default)]
    pub gripper: Option<LinkCounts>,
    #[serde(default = "default_gripper_total")]
    pub gripper_total: usize,
    /// Links whose points the losses drop. Default: the base link.
    #[serde(default)]
    pub loss_exclude_links: Option<Vec<String>>,
}

impl Default for PointsConfig {
    fn default() -> Self {
        PointsConfig {
            file: default_points_file(),
            seed: default_points_seed(),
            robot: None,
            robot_total: default_robot_total(),
            loss_source: None,
            loss_total: default_loss_total(),
            gripper: None,
            gripper_total: default_gripper_total(),
            loss_exclude_links: None,
        }
    }
}

/// rad/s² for joints whose limit the config does not give (about the
/// Panda's mean, 14 rad/s², rounded down).
pub const DEFAULT_ACCELERATION: f64 = 10.0;

fn default_sphere_file() -> String {
    "spheres.yml".into()
}
fn default_planning_limit_scale() -> f64 {
    0.95
}
fn default_points_file() -> String {
    "points.safetensors".into()
}
fn default_points_seed() -> u64 {
    20241
}
fn default_robot_total() -> usize {
    2048
}
fn default_loss_total() -> usize {
    1024
}
fn default_gripper_total() -> usize {
    128
}

impl RobotConfig {
    pub fn parse(text: &str, what: &str) -> Result<Self> {
        let config: RobotConfig = toml::from_str(text).map_err(|e| Error::Format {
            what: what.into(),
            message: e.to_string(),
        })?;
        #[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN is refused too
        if !(config.planning_limit_scale > 0.0 && config.planning_limit_scale <= 1.0) {
            return Err(Error::Format {
                what: what.into(),
                message: format!(
                    "planning_limit_scale {} is not in (0, 1]",
                    config.planning_limit_scale
                ),
            });
        }
        Ok(config)
    }

    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| Error::Format {
            what: "robot.toml".into(),
            message: e.to_string(),
        })
    }
}

/// `total` points shared over `links` in proportion to `weights`, largest
/// remainders first (ties to the earlier link), every link at least one.
pub fn share_by_weight(links: &[(String, f64)], total: usize) -> Result<LinkCounts> {
    if links.is_empty() || total < links.len() {
        return Err(Error::invalid(
            "point counts",
            format!("{total} points cannot cover {} links", links.len()),
        ));
    }
    let sum: f64 = links.iter().map(|l| l.1).sum();
    let spare = total - links.len();
    let exact: Vec<f64> = links.iter().map(|l| spare as f64 * l.1 / sum).collect();
    let mut counts: Vec<usize> = exact.iter().map(|e| e.floor() as usize).collect();
    let mut order: Vec<usize> = (0..links.len()).collect();
    order.sort_by(|&a, &b| {
        let (ra, rb) = (exact[a] - exact[a].floor(), exact[b] - exact[b].floor());
        rb.total_cmp(&ra).then(a.cmp(&b))
    });
    let short = spare - counts.iter().sum::<usize>();
    for &i in order.iter().take(short) {
        counts[i] += 1;
    }
    Ok(links
        .iter()
        .zip(counts)
        .map(|(l, c)| (l.0.clone(), c + 1))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shares_add_up_and_follow_the_weights() {
        let links = vec![("a".into(), 3.0), ("b".into(), 1.0), ("c".into(), 0.0)];
        let c = share_by_weight(&links, 10).unwrap();
        assert_eq!(c.iter().map(|x| x.1).sum::<usize>(), 10);
        assert_eq!(c[2].1, 1, "a zero-weight link still gets one point");
        assert!(c[0].1 > c[1].1);
        assert!(share_by_weight(&links, 2).is_err());
    }

    #[test]
    fn a_two_line_config_takes_every_default() {
        let c =
            RobotConfig::parse("urdf = \"a.urdf\"\nee_link = \"tool0\"\n", "robot.toml").unwrap();
        assert_eq!(c.collision_spheres, "spheres.yml");
        assert_eq!(c.planning_limit_scale, 0.95);
        assert_eq!(c.points.robot_total, 2048);
        let err = RobotConfig::parse("urdf = \"a.urdf\"\nee_link = \"t\"\nspeed = 1\n", "r.toml")
            .unwrap_err();
        assert!(err.to_string().contains("speed"), "{err}");
        let err = RobotConfig::parse(
            "urdf = \"a\"\nee_link = \"t\"\nplanning_limit_scale = 1.5\n",
            "r.toml",
        )
        .unwrap_err();
        assert!(err.to_string().contains("planning_limit_scale"), "{err}");
    }
}
