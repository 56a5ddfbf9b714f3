//! The world: primitives and their SDFs, obstacle points, the SDF and
//! collision kernels, environment generators and problems.

pub mod collision;
pub mod env;
pub(crate) mod host_sdf;
pub mod obstacles;
pub mod primitives;
pub mod problem;

pub use obstacles::Obstacles;
pub use primitives::{Cuboid, Cylinder, Primitive};
pub use problem::{Problem, ProblemSet};
