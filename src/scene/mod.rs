//! The world: primitives and their SDFs, obstacle points, the SDF and
//! collision kernels, environment generators and problems.

pub mod collision;
pub mod env;
pub(crate) mod host_sdf;
pub mod kind;
pub mod obstacles;
pub mod primitives;
pub mod problem;

pub use obstacles::Obstacles;
pub use primitives::{Cuboid, Cylinder, Primitive};
pub use problem::{Problem, ProblemSet};

/// The most primitives any problem's scene has (sizes the GPU scene buffer).
pub fn max_primitives(problems: &[Problem]) -> usize {
    problems
        .iter()
        .map(|p| p.obstacles.primitives().len())
        .max()
        .unwrap_or(1)
        .max(1)
}

/// The same over scenes.
pub fn max_primitives_of(scenes: &[Obstacles]) -> usize {
    scenes
        .iter()
        .map(|o| o.primitives().len())
        .max()
        .unwrap_or(1)
        .max(1)
}
