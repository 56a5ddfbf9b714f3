//! The expert for one start/goal pair, as the released pipeline (spec-world
//! §5.1–5.2): plan once, cut corners (B-spline rounds), run the shortcut
//! pass, then time-parametrise and smooth twice — forward and reversed, each
//! randomised — and resample at 0.055 s. The pair is rejected if planning
//! fails, either trajectory has more than 60 samples, or any sample is invalid.

use rand::{Rng, SeedableRng};

use crate::plan::bspline::smooth_bspline;
use crate::plan::rrt::{rrt_connect, RrtOptions};
use crate::plan::rrt_star::{rrt_star, RrtStarOptions};
use crate::plan::shortcut::shortcut;
use crate::plan::smooth::{smooth, SmoothOptions};
use crate::plan::validity::Validity;

/// The data's longest trajectory (samples).
pub const SEQUENCE_LENGTH: usize = crate::data::expert::SEQUENCE_LENGTH;

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Planner {
    /// Informed RRT*, refined to convergence (the released AIT*'s role).
    RrtStar,
    /// RRT-Connect: the first solution found.
    RrtConnect,
}

impl std::str::FromStr for Planner {
    type Err = crate::error::Error;
    fn from_str(s: &str) -> crate::error::Result<Self> {
        match s {
            "rrt-star" => Ok(Planner::RrtStar),
            "rrt-connect" => Ok(Planner::RrtConnect),
            _ => Err(crate::error::Error::invalid(
                "planner",
                format!("{s:?}: expected rrt-star or rrt-connect"),
            )),
        }
    }
}

impl std::fmt::Display for Planner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Planner::RrtStar => "rrt-star",
            Planner::RrtConnect => "rrt-connect",
        })
    }
}

#[derive(Clone, Copy, Debug)]
pub struct ExpertOptions {
    pub planner: Planner,
    pub rrt_connect: RrtOptions,
    pub rrt_star: RrtStarOptions,
    pub smooth: SmoothOptions,
    pub max_samples: usize,
    /// Smoothings tried per direction before the pair is rejected (the
    /// released pipeline: 1). Each draws fresh shortcuts, so a retry can
    /// avoid the graze that made a sample invalid.
    pub smooth_attempts: usize,
}

impl Default for ExpertOptions {
    fn default() -> Self {
        ExpertOptions {
            planner: Planner::RrtStar,
            rrt_connect: RrtOptions::default(),
            rrt_star: RrtStarOptions::default(),
            smooth: SmoothOptions::default(),
            max_samples: SEQUENCE_LENGTH,
            smooth_attempts: 3,
        }
    }
}

/// Why a pair produced no data.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Rejection {
    NoPlan,
    TooLong,
    InvalidSample,
}

/// A planned, corner-cut and shortcut waypoint path from `start` to `goal`.
pub fn plan_path(
    v: &Validity,
    start: &[f64],
    goal: &[f64],
    opts: &ExpertOptions,
    seed: u64,
) -> Option<Vec<Vec<f64>>> {
    let plan = match opts.planner {
        Planner::RrtStar => rrt_star(
            v,
            start,
            goal,
            &RrtStarOptions {
                seed,
                ..opts.rrt_star
            },
        ),
        Planner::RrtConnect => rrt_connect(
            v,
            start,
            goal,
            &RrtOptions {
                seed,
                ..opts.rrt_connect
            },
        ),
    }?;
    let cut = smooth_bspline(v, &plan.path);
    Some(shortcut(v, &cut, seed ^ 0x5eed))
}

/// One smoothing's samples, or why they cannot be stored.
fn smoothed(
    v: &Validity,
    path: &[Vec<f64>],
    opts: &ExpertOptions,
    rng: &mut impl Rng,
) -> Result<Vec<Vec<f64>>, Rejection> {
    let samples = smooth(v, path, &opts.smooth, rng);
    if samples.len() > opts.max_samples {
        return Err(Rejection::TooLong);
    }
    if !samples.iter().all(|q| v.is_valid(q)) {
        return Err(Rejection::InvalidSample);
    }
    Ok(samples)
}

/// The sampled trajectory along `path` (up to `smooth_attempts` smoothings),
/// or why the last attempt was rejected.
pub fn trajectory(
    v: &Validity,
    path: &[Vec<f64>],
    opts: &ExpertOptions,
    rng: &mut impl Rng,
) -> Result<Vec<Vec<f64>>, Rejection> {
    let mut last = Err(Rejection::NoPlan);
    for _ in 0..opts.smooth_attempts.max(1) {
        last = smoothed(v, path, opts, rng);
        if last.is_ok() {
            break;
        }
    }
    last
}

/// Both stored trajectories of a pair: start → goal, then goal → start.
pub fn expert_pair(
    v: &Validity,
    start: &[f64],
    goal: &[f64],
    opts: &ExpertOptions,
    seed: u64,
) -> Result<[Vec<Vec<f64>>; 2], Rejection> {
    let path = plan_path(v, start, goal, opts, seed).ok_or(Rejection::NoPlan)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let forward = trajectory(v, &path, opts, &mut rng)?;
    let reversed: Vec<Vec<f64>> = path.iter().rev().cloned().collect();
    let backward = trajectory(v, &reversed, opts, &mut rng)?;
    Ok([forward, backward])
}
