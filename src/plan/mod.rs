//! The expert, in progress (issue 6): validity checking for planning on the
//! CPU, RRT-Connect, and the released pipeline's shortcut pass. Still to
//! come: the asymptotically optimal planner, the time-parametrised spline
//! smoothing and resampling, and data generation into the official HDF5 layout.

pub mod rrt;
pub mod shortcut;
pub mod validity;

pub use rrt::{rrt_connect, Plan, RrtOptions};
pub use validity::Validity;
