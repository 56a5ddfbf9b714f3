//! The expert (issue 6): validity checking for planning on the CPU,
//! RRT-Connect and an informed RRT* (the asymptotically optimal planner in
//! the role of the released AIT*), the released pipeline's path
//! post-processing (B-spline corner cutting, the shortcut pass, the
//! time-parametrised spline with randomised shortcuts, resampling at
//! 0.055 s), and data generation into the official HDF5 layout.

pub mod bspline;
pub mod curve;
pub mod expert;
pub mod gen;
pub mod ramp;
pub mod rrt;
pub mod rrt_star;
pub mod shortcut;
pub mod smooth;
pub mod validity;

pub use rrt::{rrt_connect, Plan, RrtOptions};
pub use rrt_star::{rrt_star, RrtStarOptions};
pub use validity::Validity;
