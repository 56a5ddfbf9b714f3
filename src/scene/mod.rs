//! The world: primitives and their SDFs, obstacle points, the SDF and
//! collision kernels, environment generators and problems.

pub mod collision;
pub mod obstacles;
pub mod primitives;

pub use obstacles::Obstacles;
pub use primitives::{Cuboid, Cylinder, Primitive};
