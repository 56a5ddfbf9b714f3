//! DAgger's expert queries: from every chosen state a policy visited before
//! it collided, the expert (the planner and post-processing of `plan`)
//! demonstrates the way to the problem's goal. The conservative variant
//! plans with the 2 cm buffer and drops states that are invalid under it or
//! that it cannot solve (paper §5.1.4, Table 3's "Cons. DAgger").

use rayon::prelude::*;

use crate::plan::expert::{plan_path, trajectory, ExpertOptions, Rejection};
use crate::plan::validity::Validity;
use crate::robot::Robot;
use crate::scene::Obstacles;

/// One expert query: a visited state of problem `problem` and the goal to reach.
#[derive(Clone, Debug)]
pub struct Query {
    pub problem: usize,
    pub state: Vec<f64>,
    pub goal: Vec<f64>,
}

/// A demonstration: the problem it belongs to and its trajectory (radians).
pub type Demonstration = (usize, Vec<Vec<f64>>);

/// What happened to the queries.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct RelabelStats {
    pub queries: usize,
    pub demonstrations: usize,
    /// The state itself is invalid under the expert's buffer.
    pub invalid_state: usize,
    pub no_plan: usize,
    pub rejected_trajectory: usize,
}

/// Up to `per_trajectory` states, evenly spaced, of `visited[..before]`.
pub fn choose_states(visited: &[Vec<f64>], before: usize, per_trajectory: usize) -> Vec<Vec<f64>> {
    let n = before.min(visited.len());
    if n == 0 || per_trajectory == 0 {
        return Vec::new();
    }
    let k = per_trajectory.min(n);
    (0..k).map(|i| visited[i * n / k].clone()).collect()
}

/// The demonstrations (problem, trajectory) for `queries`, planned in
/// parallel; each query's seed is `seed` + its index, so results do not
/// depend on the thread count.
pub fn relabel(
    robot: &Robot,
    scenes: &[Obstacles],
    queries: &[Query],
    buffer: f64,
    opts: &ExpertOptions,
    seed: u64,
) -> (Vec<Demonstration>, RelabelStats) {
    let results: Vec<Result<Demonstration, Option<Rejection>>> = queries
        .par_iter()
        .enumerate()
        .map(|(i, q)| {
            let v = Validity::new(robot, &scenes[q.problem], buffer);
            if !v.is_valid(&q.state) {
                return Err(None);
            }
            let s = seed.wrapping_add(i as u64);
            let path = plan_path(&v, &q.state, &q.goal, opts, s).ok_or(Some(Rejection::NoPlan))?;
            let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(s);
            let t = trajectory(&v, &path, opts, &mut rng).map_err(Some)?;
            Ok((q.problem, t))
        })
        .collect();
    let mut stats = RelabelStats {
        queries: queries.len(),
        ..RelabelStats::default()
    };
    let mut out = Vec::new();
    for r in results {
        match r {
            Ok(d) => {
                stats.demonstrations += 1;
                out.push(d);
            }
            Err(None) => stats.invalid_state += 1,
            Err(Some(Rejection::NoPlan)) => stats.no_plan += 1,
            Err(Some(_)) => stats.rejected_trajectory += 1,
        }
    }
    (out, stats)
}
