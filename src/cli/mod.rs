//! The CLI's parts beside main.rs (the binary crate, not the library).

pub mod bench;
pub mod robot;
