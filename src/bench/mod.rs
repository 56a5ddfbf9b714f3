//! Benchmarks that print markdown tables and write JSON; shared by the
//! `avoid bench` command and `cargo bench`. A benchmark never fails a build.

pub mod gemm;
pub mod kinematics;

use std::time::Duration;

/// Median of a set of durations (the mean is skewed by a contended machine).
pub fn median(times: &mut [Duration]) -> Duration {
    if times.is_empty() {
        return Duration::ZERO;
    }
    times.sort();
    times[times.len() / 2]
}
