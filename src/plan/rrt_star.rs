//! Informed RRT* (Karaman & Frazzoli 2011; Gammell et al. 2014) with a
//! path-length objective: the asymptotically optimal planner in the role of
//! the released pipeline's AIT*. One tree from the start; each new state
//! takes the cheapest valid parent among its k nearest (k = k_rrt·ln n) and
//! rewires those it makes cheaper; once a solution exists, states are drawn
//! from the prolate hyperspheroid of states that could still improve it.
//!
//! By default the tree is seeded with an RRT-Connect solution (cut into
//! `range`-long edges), so the informed phase starts at once and a problem
//! RRT-Connect solves is never lost; RRT* then shortens it.
//!
//! Terminates on the first of: the iteration budget, the time cap, or cost
//! convergence — the best length improved by less than `convergence_tolerance`
//! (relative) over the last `convergence_window` iterations. Iteration-based
//! rules keep it deterministic for a seed; the time cap is a safety net (the
//! released AIT* runs 15–20 s per problem; a budget that only a time cap ends
//! is not reproducible across machines).

use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};

use crate::plan::rrt::{distance, rrt_connect, steer, Plan, RrtOptions};
use crate::plan::validity::Validity;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RrtStarOptions {
    /// Longest extension, Euclidean in joint space (rad).
    pub range: f64,
    /// Probability of drawing the goal before a solution exists.
    pub goal_bias: f64,
    /// k_rrt = rewire_factor · e · (1 + 1/d), above the asymptotic bound.
    pub rewire_factor: f64,
    pub max_iterations: usize,
    pub max_time: Duration,
    pub convergence_window: usize,
    pub convergence_tolerance: f64,
    /// Start from an RRT-Connect solution.
    pub seed_with_rrt_connect: bool,
    pub seed: u64,
}

impl Default for RrtStarOptions {
    fn default() -> Self {
        RrtStarOptions {
            range: 0.5,
            goal_bias: 0.05,
            rewire_factor: 1.1,
            max_iterations: 6000,
            max_time: Duration::from_secs(20),
            convergence_window: 1000,
            convergence_tolerance: 0.01,
            seed_with_rrt_connect: true,
            seed: 0,
        }
    }
}

struct Tree {
    nodes: Vec<Vec<f64>>,
    parent: Vec<usize>,
    cost: Vec<f64>,
    children: Vec<Vec<usize>>,
}

impl Tree {
    fn add(&mut self, q: Vec<f64>, parent: usize, cost: f64) -> usize {
        let id = self.nodes.len();
        self.nodes.push(q);
        self.parent.push(parent);
        self.cost.push(cost);
        self.children.push(Vec::new());
        if parent != usize::MAX {
            self.children[parent].push(id);
        }
        id
    }

    /// Indices of the k nearest nodes to `q`, nearest first.
    fn k_nearest(&self, q: &[f64], k: usize) -> Vec<(usize, f64)> {
        let mut d: Vec<(usize, f64)> = self
            .nodes
            .iter()
            .enumerate()
            .map(|(i, n)| (i, distance(n, q)))
            .collect();
        let k = k.min(d.len());
        if k < d.len() {
            d.select_nth_unstable_by(k, |a, b| a.1.total_cmp(&b.1));
            d.truncate(k);
        }
        d.sort_by(|a, b| a.1.total_cmp(&b.1));
        d
    }

    /// Moves `node` under `parent` and updates the costs below it.
    fn rewire(&mut self, node: usize, parent: usize, cost: f64) {
        let old = self.parent[node];
        self.children[old].retain(|&c| c != node);
        self.parent[node] = parent;
        self.children[parent].push(node);
        let delta = cost - self.cost[node];
        let mut stack = vec![node];
        while let Some(n) = stack.pop() {
            self.cost[n] += delta;
            stack.extend(self.children[n].iter().copied());
        }
    }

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

/// A standard normal draw (Box–Muller).
pub(crate) fn normal(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::MIN_POSITIVE..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// The informed set of a solution of length `best`: states whose straight
/// distances to start and goal sum to less than `best`.
struct Informed {
    centre: Vec<f64>,
    /// Unit axis from start to goal.
    axis: Vec<f64>,
    c_min: f64,
}

impl Informed {
    fn new(start: &[f64], goal: &[f64]) -> Self {
        let c_min = distance(start, goal);
        Informed {
            centre: start.iter().zip(goal).map(|(a, b)| (a + b) / 2.0).collect(),
            axis: start
                .iter()
                .zip(goal)
                .map(|(a, b)| (b - a) / c_min)
                .collect(),
            c_min,
        }
    }

    /// Uniform in the hyperspheroid: a uniform unit-ball draw, scaled per
    /// axis, rotated onto the start–goal axis by a Householder reflection.
    fn sample(&self, best: f64, rng: &mut impl Rng) -> Vec<f64> {
        let d = self.centre.len();
        let mut x: Vec<f64> = (0..d).map(|_| normal(rng)).collect();
        let norm = x.iter().map(|v| v * v).sum::<f64>().sqrt();
        let radius = rng.random::<f64>().powf(1.0 / d as f64);
        let (r1, r2) = (
            best / 2.0,
            (best * best - self.c_min * self.c_min).max(0.0).sqrt() / 2.0,
        );
        for (j, v) in x.iter_mut().enumerate() {
            *v *= radius / norm * if j == 0 { r1 } else { r2 };
        }
        // H = I − 2uuᵀ with u ∝ e₁ − axis maps e₁ onto the axis.
        let mut u = self.axis.iter().map(|a| -a).collect::<Vec<_>>();
        u[0] += 1.0;
        let un = u.iter().map(|v| v * v).sum::<f64>().sqrt();
        if un > 1e-12 {
            let dot: f64 = u.iter().zip(&x).map(|(a, b)| a * b).sum::<f64>() / (un * un);
            for (v, a) in x.iter_mut().zip(&u) {
                *v -= 2.0 * dot * a;
            }
        }
        x.iter().zip(&self.centre).map(|(v, c)| v + c).collect()
    }
}

/// A path from `start` to `goal` of (locally) short joint-space length, or
/// None when no exact solution is found within the budget.
pub fn rrt_star(v: &Validity, start: &[f64], goal: &[f64], opts: &RrtStarOptions) -> Option<Plan> {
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
    let dof = lo.len();
    let k_rrt = opts.rewire_factor * std::f64::consts::E * (1.0 + 1.0 / dof as f64);
    let informed = Informed::new(start, goal);
    let mut tree = Tree {
        nodes: Vec::new(),
        parent: Vec::new(),
        cost: Vec::new(),
        children: Vec::new(),
    };
    tree.add(start.to_vec(), usize::MAX, 0.0);
    // Nodes with a valid straight motion to the goal.
    let mut to_goal: Vec<(usize, f64)> = Vec::new();
    let best_goal = |tree: &Tree, to_goal: &[(usize, f64)]| {
        to_goal
            .iter()
            .map(|&(n, d)| (n, tree.cost[n] + d))
            .min_by(|a, b| a.1.total_cmp(&b.1))
    };
    if opts.seed_with_rrt_connect {
        let ro = RrtOptions {
            range: opts.range,
            max_time: opts.max_time,
            seed: opts.seed,
            ..RrtOptions::default()
        };
        if let Some(plan) = rrt_connect(v, start, goal, &ro) {
            // The path as a chain of tree nodes (the goal stays outside the tree).
            let mut last = 0;
            for w in plan.path.windows(2) {
                let steps = (distance(&w[0], &w[1]) / opts.range).ceil().max(1.0) as usize;
                for k in 1..=steps {
                    let t = k as f64 / steps as f64;
                    // The segment's end exactly (a + 1·(b − a) can miss b by an ulp).
                    let q: Vec<f64> = if k == steps {
                        w[1].clone()
                    } else {
                        w[0].iter()
                            .zip(&w[1])
                            .map(|(a, b)| a + t * (b - a))
                            .collect()
                    };
                    let cost = tree.cost[last] + distance(&tree.nodes[last], &q);
                    last = tree.add(q, last, cost);
                }
            }
            // The chain ends on the goal itself: a zero-length connection, so
            // rewiring that shortens the chain also shortens the solution.
            to_goal.push((last, 0.0));
        }
    }
    let (mut reference, mut improved_at) = (f64::INFINITY, 0usize);
    let mut iterations = 0;
    for it in 1..=opts.max_iterations {
        iterations = it;
        if began.elapsed() > opts.max_time {
            break;
        }
        let best = best_goal(&tree, &to_goal).map(|b| b.1);
        if let Some(b) = best {
            if b < reference * (1.0 - opts.convergence_tolerance) {
                (reference, improved_at) = (b, it);
            } else if it - improved_at >= opts.convergence_window {
                break;
            }
        }
        let sample: Vec<f64> = match best {
            Some(b) => {
                let mut s = None;
                for _ in 0..100 {
                    let q = informed.sample(b, &mut rng);
                    if (0..dof).all(|j| q[j] >= lo[j] && q[j] <= hi[j]) {
                        s = Some(q);
                        break;
                    }
                }
                match s {
                    Some(q) => q,
                    None => continue,
                }
            }
            None if rng.random::<f64>() < opts.goal_bias => goal.to_vec(),
            None => (0..dof).map(|j| rng.random_range(lo[j]..hi[j])).collect(),
        };
        let nearest = tree.k_nearest(&sample, 1)[0].0;
        let new = steer(&tree.nodes[nearest], &sample, opts.range);
        if !v.is_valid(&new) {
            continue;
        }
        let n = tree.nodes.len() as f64;
        let k = (k_rrt * (n + 1.0).ln()).ceil() as usize;
        let near = tree.k_nearest(&new, k);
        // The cheapest valid parent: candidates in order of cost through them.
        let mut order: Vec<(usize, f64)> =
            near.iter().map(|&(i, d)| (i, tree.cost[i] + d)).collect();
        order.sort_by(|a, b| a.1.total_cmp(&b.1));
        let Some(&(parent, cost)) = order
            .iter()
            .find(|&&(i, _)| v.motion_valid(&tree.nodes[i], &new))
        else {
            continue;
        };
        let id = tree.add(new.clone(), parent, cost);
        for &(i, d) in &near {
            if i != parent
                && cost + d < tree.cost[i] - 1e-12
                && v.motion_valid(&new, &tree.nodes[i])
            {
                tree.rewire(i, id, cost + d);
            }
        }
        let dg = distance(&new, goal);
        let could_improve = best.is_none_or(|b| cost + dg < b);
        if could_improve && v.motion_valid(&new, goal) {
            to_goal.push((id, dg));
        }
    }
    let (last, _) = best_goal(&tree, &to_goal)?;
    let mut path = tree.branch(last);
    if path.last().map(Vec::as_slice) != Some(goal) {
        path.push(goal.to_vec());
    }
    Some(finish(path, iterations))
}
