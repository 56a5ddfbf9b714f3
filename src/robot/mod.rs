//! The robot as data: the URDF chain, joint limits and normalisation, the
//! sphere model, point sets, CPU FK, and batched FK on the GPU.

pub mod chain;
pub mod config;
pub mod curobo;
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
pub use limits::JointLimits;
pub use model::{Robot, RobotFiles};
pub use points::{PointSet, PointSets};
pub use spheres::{Sphere, SphereModel};
