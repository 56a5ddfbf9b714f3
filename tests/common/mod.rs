//! Helpers shared by the integration tests (`mod common;` in each; not every
//! test uses every helper).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// A scratch folder under the system's temp dir, unique to this process and
/// this call, removed when dropped — also when the test fails, as the drop
/// runs while a panic unwinds.
pub struct TempDir(PathBuf);

static NEXT: AtomicUsize = AtomicUsize::new(0);

impl TempDir {
    /// The path, reserved but not made (for commands that make their own output folder).
    pub fn unmade(name: &str) -> Self {
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let path = std::env::temp_dir().join(format!("avoid-{name}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&path);
        TempDir(path)
    }

    /// An empty folder.
    pub fn new(name: &str) -> Self {
        let dir = Self::unmade(name);
        std::fs::create_dir_all(&dir.0).expect("making a scratch folder");
        dir
    }

    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl std::ops::Deref for TempDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for TempDir {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// `bench::train::synthetic_data` (two cubby and two tabletop problems, ten
/// states each), made once per test binary: generating its problems (IK and
/// collision checks) is most of a short training test's time, and it is
/// seeded, so every test gets the same set either way.
pub fn synthetic_data() -> &'static avoid_everything::data::expert::ExpertSet {
    static SET: std::sync::OnceLock<avoid_everything::data::expert::ExpertSet> =
        std::sync::OnceLock::new();
    SET.get_or_init(|| {
        let robot = avoid_everything::robot::Robot::panda().expect("the Panda");
        avoid_everything::bench::train::synthetic_data(&robot).expect("the synthetic set")
    })
}

/// Every joint of trajectory `t` (samples `TIMESTEP_S` apart) within its
/// velocity and acceleration limits; f32 storage rounds positions to ~1e-7
/// rad, hence the small slack. `problem` names it in failures.
pub fn assert_within_speed_limits(
    t: &[Vec<f64>],
    velocity_limits: &[f64],
    acceleration_limits: &[f64],
    problem: usize,
) {
    use avoid_everything::plan::smooth::TIMESTEP_S;
    let limits = velocity_limits.iter().zip(acceleration_limits);
    for (j, (&vmax, &amax)) in limits.enumerate() {
        for w in t.windows(2) {
            let vel = (w[1][j] - w[0][j]).abs() / TIMESTEP_S;
            assert!(
                vel <= vmax + 1e-4,
                "problem {problem}: joint {j} at {vel} rad/s"
            );
        }
        for w in t.windows(3) {
            let acc = (w[2][j] - 2.0 * w[1][j] + w[0][j]).abs() / (TIMESTEP_S * TIMESTEP_S);
            assert!(
                acc <= amax + 0.1,
                "problem {problem}: joint {j} at {acc} rad/s²"
            );
        }
    }
}
