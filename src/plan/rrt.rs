//! RRT-Connect in joint space (Kuffner & LaValle 2000), the fast baseline
//! planner: two trees, one from the start and one from the goal; each
//! iteration extends one tree toward a random state by at most `range`, then
//! greedily connects the other tree to the new state; the trees swap roles.
//! Deterministic for a given seed. Nearest neighbours by linear scan.

use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};

use crate::plan::validity::Validity;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RrtOptions {
    /// Longest extension, Euclidean in joint space (rad).
    pub range: f64,
    pub max_iterations: usize,
    pub max_time: Duration,
    pub seed: u64,
}

impl Default for RrtOptions {
    fn default() -> Self {
        RrtOptions {
            range: 0.5,
            max_iterations: 20_000,
            max_time: Duration::from_secs(10),
            seed: 0,
        }
    }
}

/// A found path and what it took.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// Waypoints from start to goal; consecutive ones are a valid motion.
    pub path: Vec<Vec<f64>>,
    pub iterations: usize,
    pub seconds: f64,
}

struct Tree {
    nodes: Vec<Vec<f64>>,
    parent: Vec<usize>,
}

pub(crate) fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

impl Tree {
    fn new(root: &[f64]) -> Self {
        Tree {
            nodes: vec![root.to_vec()],
            parent: vec![usize::MAX],
        }
    }
    fn nearest(&self, q: &[f64]) -> usize {
        (0..self.nodes.len())
            .min_by(|&a, &b| distance(&self.nodes[a], q).total_cmp(&distance(&self.nodes[b], q)))
            .expect("a tree has its root")
    }
    fn add(&mut self, q: Vec<f64>, parent: usize) -> usize {
        self.nodes.push(q);
        self.parent.push(parent);
        self.nodes.len() - 1
    }
    /// Root … node.
    fn branch(&self, mut node: usize) -> Vec<Vec<f64>> {
        let mut out = Vec::new();
        while node != usize::MAX {
            out.push(self.nodes[node].clone());
            node = self.parent[node];
        }
        out.reverse();
        out
    }
}

enum Step {
    Reached(usize),
    Advanced(usize),
    Trapped,
}

/// The state at most `range` from `from` toward `q` (q itself if closer).
pub(crate) fn steer(from: &[f64], q: &[f64], range: f64) -> Vec<f64> {
    let d = distance(from, q);
    if d <= range {
        q.to_vec()
    } else {
        from.iter()
            .zip(q)
            .map(|(a, b)| a + (b - a) * range / d)
            .collect()
    }
}

/// One extension of `tree` toward `q` by at most `range`.
fn extend(tree: &mut Tree, q: &[f64], range: f64, v: &Validity) -> Step {
    let near = tree.nearest(q);
    let from = tree.nodes[near].clone();
    let reached = distance(&from, q) <= range;
    let to = steer(&from, q, range);
    if !v.motion_valid(&from, &to) {
        return Step::Trapped;
    }
    let id = tree.add(to, near);
    if reached {
        Step::Reached(id)
    } else {
        Step::Advanced(id)
    }
}

/// A path from `start` to `goal`, or None within the budget (or if either end is invalid).
pub fn rrt_connect(v: &Validity, start: &[f64], goal: &[f64], opts: &RrtOptions) -> Option<Plan> {
    let began = Instant::now();
    if !v.is_valid(start) || !v.is_valid(goal) {
        return None;
    }
    let finish = |path: Vec<Vec<f64>>, iterations| Plan {
        path,
        iterations,
        seconds: began.elapsed().as_secs_f64(),
    };
    if v.motion_valid(start, goal) {
        return Some(finish(vec![start.to_vec(), goal.to_vec()], 0));
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(opts.seed);
    let (lo, hi) = (&v.limits.lower, &v.limits.upper);
    let mut a = Tree::new(start);
    let mut b = Tree::new(goal);
    let mut a_is_start = true;
    for it in 1..=opts.max_iterations {
        if began.elapsed() > opts.max_time {
            return None;
        }
        let sample: Vec<f64> = (0..lo.len())
            .map(|j| rng.random_range(lo[j]..hi[j]))
            .collect();
        let new = match extend(&mut a, &sample, opts.range, v) {
            Step::Trapped => None,
            Step::Reached(id) | Step::Advanced(id) => Some(id),
        };
        if let Some(new) = new {
            let target = a.nodes[new].clone();
            loop {
                match extend(&mut b, &target, opts.range, v) {
                    Step::Advanced(_) => continue,
                    Step::Trapped => break,
                    Step::Reached(meet) => {
                        let (mut from_a, mut from_b) = (a.branch(new), b.branch(meet));
                        from_b.pop(); // the meeting state is in both branches
                        from_b.reverse();
                        from_a.extend(from_b);
                        if !a_is_start {
                            from_a.reverse();
                        }
                        return Some(finish(from_a, it));
                    }
                }
            }
        }
        std::mem::swap(&mut a, &mut b);
        a_is_start = !a_is_start;
    }
    None
}
