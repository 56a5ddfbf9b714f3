//! The sphere choice: a greedy set cover of surface samples by candidate
//! spheres (redundant ones pruned), the output rounding, and the measured
//! protrusion of a sphere beyond its shape.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};

use glam::DVec3;

use super::shapes::Shape;
use super::{FitSphere, RESOLUTION};

/// Points per sphere in the measured protrusion.
const PROTRUSION_POINTS: usize = 256;

pub(super) fn rounded(c: DVec3, r: f64) -> FitSphere {
    // Divided by an exact 10⁶: the nearest double to the decimal written.
    let scale = 1.0 / RESOLUTION;
    let round = |v: f64| (v * scale).round() / scale;
    FitSphere {
        center: [round(c.x), round(c.y), round(c.z)],
        // Up by at least the centre's move, so nothing covered is lost.
        radius: ((r * scale).ceil() + 1.0) / scale,
    }
}

/// Largest distance beyond `shape` of points spread over the sphere.
pub(super) fn sampled_protrusion(shape: &Shape, c: DVec3, r: f64) -> f64 {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..PROTRUSION_POINTS)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / PROTRUSION_POINTS as f64;
            let rho = (1.0 - z * z).sqrt();
            let phi = golden * i as f64;
            let u = DVec3::new(rho * phi.cos(), rho * phi.sin(), z);
            shape.sdf(c + r * u).max(0.0)
        })
        .fold(0.0, f64::max)
}

/// Greedy set cover of `samples` (each covered once `margin` inside a
/// sphere) by `candidates`; samples left over get `fallback(sample)`. Then
/// spheres whose samples all lie in others are dropped, last picked first.
pub(super) fn cover(
    samples: &[DVec3],
    margin: f64,
    candidates: &[(DVec3, f64)],
    fallback: impl Fn(DVec3) -> (DVec3, f64),
) -> Vec<(DVec3, f64)> {
    let cell = candidates
        .iter()
        .map(|c| c.1)
        .fold(0.0, f64::max)
        .max(4.0 * margin)
        * 0.5;
    let key = |p: DVec3| {
        let q = (p / cell).floor();
        (q.x as i64, q.y as i64, q.z as i64)
    };
    let mut grid: HashMap<(i64, i64, i64), Vec<u32>> = HashMap::new();
    for (i, &p) in samples.iter().enumerate() {
        grid.entry(key(p)).or_default().push(i as u32);
    }
    let inside = |c: DVec3, r: f64, out: &mut Vec<u32>| {
        out.clear();
        let reach = r - margin;
        if reach <= 0.0 {
            return;
        }
        let (lo, hi) = (key(c - DVec3::splat(reach)), key(c + DVec3::splat(reach)));
        for x in lo.0..=hi.0 {
            for y in lo.1..=hi.1 {
                for z in lo.2..=hi.2 {
                    if let Some(ids) = grid.get(&(x, y, z)) {
                        out.extend(ids.iter().filter(|&&i| {
                            (samples[i as usize] - c).length_squared() <= reach * reach
                        }));
                    }
                }
            }
        }
    };

    let mut covered = vec![false; samples.len()];
    let mut left = samples.len();
    let mut ids = Vec::new();
    let mut heap: BinaryHeap<(usize, Reverse<usize>)> = BinaryHeap::new();
    for (i, &(c, r)) in candidates.iter().enumerate() {
        inside(c, r, &mut ids);
        if !ids.is_empty() {
            heap.push((ids.len(), Reverse(i)));
        }
    }
    let mut chosen: Vec<(DVec3, f64)> = Vec::new();
    while left > 0 {
        let Some((stale, Reverse(i))) = heap.pop() else {
            break;
        };
        let (c, r) = candidates[i];
        inside(c, r, &mut ids);
        let gain = ids.iter().filter(|&&k| !covered[k as usize]).count();
        if gain == 0 {
            continue;
        }
        let next = heap.peek().map_or(0, |t| t.0);
        if gain < stale && gain < next {
            heap.push((gain, Reverse(i)));
            continue;
        }
        for &k in &ids {
            if !covered[k as usize] {
                covered[k as usize] = true;
                left -= 1;
            }
        }
        chosen.push((c, r));
    }
    for (k, &p) in samples.iter().enumerate() {
        if !covered[k] {
            let (c, r) = fallback(p);
            inside(c, r, &mut ids);
            for &j in &ids {
                covered[j as usize] = true;
            }
            covered[k] = true;
            chosen.push((c, r));
        }
    }

    // Drop spheres whose samples others cover too, the last (smallest gain) first.
    let held: Vec<Vec<u32>> = chosen
        .iter()
        .map(|&(c, r)| {
            let mut v = Vec::new();
            inside(c, r, &mut v);
            v
        })
        .collect();
    let mut count = vec![0u32; samples.len()];
    for v in &held {
        for &k in v {
            count[k as usize] += 1;
        }
    }
    let mut keep = vec![true; chosen.len()];
    for i in (0..chosen.len()).rev() {
        // A fallback sphere may hold only its own sample (margin > radius):
        // never dropped then, as `held` is empty.
        if !held[i].is_empty() && held[i].iter().all(|&k| count[k as usize] > 1) {
            keep[i] = false;
            for &k in &held[i] {
                count[k as usize] -= 1;
            }
        }
    }
    chosen
        .into_iter()
        .zip(keep)
        .filter_map(|(s, k)| k.then_some(s))
        .collect()
}
