//! The robot as data: the URDF chain, joint limits and normalisation, the
//! sphere model, point sets, CPU FK, and batched FK on the GPU.

pub mod chain;
pub mod config;
pub mod curobo;
pub mod files;
pub mod fit_spheres;
pub mod ik;
pub mod kinematics;
pub mod limits;
pub mod model;
pub mod points;
pub mod pose;
pub mod report;
pub mod self_collision;
pub mod spheres;

pub use chain::{Chain, ChainJoint, JointKind};
pub use files::RobotFiles;
pub use limits::JointLimits;
pub use model::Robot;
pub use points::{PointSet, PointSets};
pub use spheres::{Sphere, SphereModel};

/// The most joints an arm may have: the kernels keep a robot's joint vectors
/// in fixed arrays of this size (WGSL private arrays, uniform fields).
pub const MAX_DOF: usize = 8;

/// The Panda's arm joints: the default of every config saved before arms varied.
pub const PANDA_DOF: usize = 7;

/// Refuses an arm of no joints or more than [`MAX_DOF`].
pub fn check_dof(what: &str, dof: usize) -> crate::error::Result<()> {
    if (1..=MAX_DOF).contains(&dof) {
        Ok(())
    } else {
        Err(crate::error::Error::invalid(
            what,
            format!("an arm of {dof} joints; 1 to {MAX_DOF} are supported (robot::MAX_DOF)"),
        ))
    }
}
