//! Furthest point sampling: where it starts, how many it keeps, and the CPU
//! twin of the kernel (`shaders/fps.wgsl`, bound by `model::sampling`). Start
//! at index 0 by default (deterministic); `FpsStart::Seeded` draws a start per
//! example as the official `random_start=True` does.

use rand::{Rng, SeedableRng};

/// Where FPS starts in each example.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FpsStart {
    /// Index 0 in every example (reproducible; our default).
    First,
    /// floor(U·n) per example from a seeded generator (the official default
    /// draws U on the device; this makes the draw reproducible).
    Seeded(u64),
}

impl FpsStart {
    pub fn starts(self, batch: usize, n: usize) -> Vec<u32> {
        match self {
            FpsStart::First => vec![0; batch],
            FpsStart::Seeded(seed) => {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                (0..batch).map(|_| rng.random_range(0..n as u32)).collect()
            }
        }
    }
}

/// Points kept from `n`: ceil(ratio·n) (ratio 0.25: 6272 → 1568 → 392 → 98).
pub fn kept(n: usize, ratio: f64) -> usize {
    (ratio * n as f64).ceil() as usize
}

/// Which implementation's FPS rules to follow.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FpsRule {
    /// torch_cluster (MπFormer): running distances start at 5e4.
    TorchCluster,
    /// pointnet2_ops (MπNets): start at 1e10, never pick a point with ‖p‖² ≤ 1e-3.
    Pointnet2,
}

impl FpsRule {
    /// (initial running distance, skip radius² — negative for none).
    pub fn constants(self) -> (f32, f32) {
        match self {
            FpsRule::TorchCluster => (5e4, -1.0),
            FpsRule::Pointnet2 => (1e10, 1e-3),
        }
    }
}

pub mod cpu {
    use super::FpsRule;

    /// FPS over one example's points (xyz) from `start`: k local indices in
    /// selection order, torch_cluster's rules.
    pub fn fps(points: &[[f32; 3]], k: usize, start: u32) -> Vec<u32> {
        fps_with(points, k, start, FpsRule::TorchCluster)
    }

    /// FPS with the rules of `rule`.
    pub fn fps_with(points: &[[f32; 3]], k: usize, start: u32, rule: FpsRule) -> Vec<u32> {
        let (init, skip_r2) = rule.constants();
        let mut dist = vec![init; points.len()];
        let mut out = Vec::with_capacity(k);
        let mut last = start as usize;
        out.push(start);
        for _ in 1..k {
            let c = points[last];
            let (mut bv, mut bi) = (-1.0f32, 0usize);
            for (i, p) in points.iter().enumerate() {
                if p[0] * p[0] + p[1] * p[1] + p[2] * p[2] <= skip_r2 {
                    continue;
                }
                let e = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
                // Same expression order as the kernel's dot(e, e).
                let d = dist[i].min(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
                dist[i] = d;
                if d > bv {
                    bv = d;
                    bi = i;
                }
            }
            last = bi;
            out.push(bi as u32);
        }
        out
    }
}
