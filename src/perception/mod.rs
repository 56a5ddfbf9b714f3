//! Partial observation: a depth camera on the GPU (`depth`), its model and
//! the paper's randomised poses (`camera`). Scene points come from what one
//! camera sees, the robot cut out of the image (it still occludes).

pub mod camera;
pub mod depth;
pub mod image;
pub mod pictures;
