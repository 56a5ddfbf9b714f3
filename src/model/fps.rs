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

pub mod cpu {
    /// FPS over one example's points (xyz) from `start`: k local indices in selection order.
    pub fn fps(points: &[[f32; 3]], k: usize, start: u32) -> Vec<u32> {
        let mut dist = vec![5e4f32; points.len()];
        let mut out = Vec::with_capacity(k);
        let mut last = start as usize;
        out.push(start);
        for _ in 1..k {
            let c = points[last];
            let (mut bv, mut bi) = (-1.0f32, 0usize);
            for (i, p) in points.iter().enumerate() {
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
