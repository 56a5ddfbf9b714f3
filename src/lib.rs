//! avoid-everything: a GPU-native engine for *Avoid Everything* (MπFormer +
//! ROPE) on wgpu. See DESIGN.md in the shared folder and the README.

pub mod args;
pub mod bench;
pub mod data;
pub mod demo;
pub mod error;
pub mod eval;
pub mod fsutil;
pub mod gpu;
pub mod model;
pub mod observe;
pub mod ops;
pub mod perception;
pub mod plan;
pub mod policy;
pub mod progress;
pub mod render;
pub mod robot;
pub mod rollout;
pub mod scene;
pub mod selftest;
pub mod tensor_file;
pub mod testing;
pub mod train;

pub use error::{Error, Result};
