//! The minimum time between two (position, velocity) states of one joint
//! under |v| ≤ vmax and |a| ≤ amax (Hauser's parabolic ramps): accelerate at
//! ±amax, coast at ±vmax if the peak would exceed it, decelerate at ∓amax.

/// Minimum time from (x0, v0) to (x1, v1); None if an end velocity is over
/// `vmax` or the limits are not positive.
pub fn min_time(x0: f64, v0: f64, x1: f64, v1: f64, vmax: f64, amax: f64) -> Option<f64> {
    const EPS: f64 = 1e-12;
    if vmax <= 0.0 || amax <= 0.0 || v0.abs() > vmax + EPS || v1.abs() > vmax + EPS {
        return None;
    }
    let dx = x1 - x0;
    let mut best: Option<f64> = None;
    for sign in [1.0, -1.0] {
        let a = sign * amax;
        // Two ramps: v0 → peak at +a, peak → v1 at −a; the peak follows
        // from the distance: peak² = a·dx + (v0² + v1²)/2.
        let peak2 = a * dx + (v0 * v0 + v1 * v1) / 2.0;
        if peak2 < 0.0 {
            continue;
        }
        let peak = sign * peak2.sqrt();
        let t = if peak.abs() <= vmax {
            let (t1, t2) = ((peak - v0) / a, (peak - v1) / a);
            if t1 < -EPS || t2 < -EPS {
                continue;
            }
            t1.max(0.0) + t2.max(0.0)
        } else {
            // Ramp to ±vmax, coast, ramp down.
            let vm = sign * vmax;
            let (t1, t2) = ((vm - v0) / a, (vm - v1) / a);
            let ramps = (vm * vm - v0 * v0) / (2.0 * a) + (vm * vm - v1 * v1) / (2.0 * a);
            let coast = (dx - ramps) / vm;
            if t1 < -EPS || t2 < -EPS || coast < -EPS {
                continue;
            }
            t1.max(0.0) + t2.max(0.0) + coast.max(0.0)
        };
        best = Some(best.map_or(t, |b: f64| b.min(t)));
    }
    best
}

#[cfg(test)]
mod tests {
    use super::min_time;
    use rand::{Rng, SeedableRng};

    /// Simulates bang-coast-bang with the sign pattern found by brute force on
    /// a fine grid of switch times, as an independent check.
    fn brute(x0: f64, v0: f64, x1: f64, v1: f64, vmax: f64, amax: f64) -> f64 {
        let mut best = f64::INFINITY;
        for sign in [1.0f64, -1.0] {
            let a = sign * amax;
            // Peak velocity candidates on a grid; the time to reach it and back.
            for k in 0..=4000 {
                let vp = -vmax + 2.0 * vmax * k as f64 / 4000.0;
                let (t1, t2) = ((vp - v0) / a, (vp - v1) / a);
                if t1 < 0.0 || t2 < 0.0 {
                    continue;
                }
                let ramps = (v0 + vp) / 2.0 * t1 + (vp + v1) / 2.0 * t2;
                let rest = x1 - x0 - ramps;
                let coast = if rest.abs() < 1e-9 {
                    0.0
                } else if vp.abs() > 1e-9 && rest / vp >= 0.0 {
                    rest / vp
                } else {
                    continue;
                };
                best = best.min(t1 + t2 + coast);
            }
        }
        best
    }

    #[test]
    fn rest_to_rest_is_triangle_or_trapezoid() {
        // Triangle: 2·sqrt(d/a) when the peak sqrt(a·d) stays under vmax.
        let t = min_time(0.0, 0.0, 0.1, 0.0, 2.0, 10.0).unwrap();
        assert!((t - 2.0 * (0.1f64 / 10.0).sqrt()).abs() < 1e-12);
        // Trapezoid: v/a + d/v.
        let t = min_time(0.0, 0.0, 2.0, 0.0, 1.0, 10.0).unwrap();
        assert!((t - (0.1 + 2.0)).abs() < 1e-12);
        assert_eq!(min_time(0.0, 0.0, 0.0, 0.0, 1.0, 1.0), Some(0.0));
        assert_eq!(min_time(0.0, 2.0, 1.0, 0.0, 1.0, 1.0), None);
    }

    #[test]
    fn matches_a_brute_force_search() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..200 {
            let (vmax, amax) = (rng.random_range(0.5..3.0), rng.random_range(2.0..20.0));
            let x0 = rng.random_range(-1.0..1.0);
            let x1 = rng.random_range(-1.0..1.0);
            let v0 = rng.random_range(-vmax..vmax);
            let v1 = rng.random_range(-vmax..vmax);
            let t = min_time(x0, v0, x1, v1, vmax, amax).unwrap();
            let b = brute(x0, v0, x1, v1, vmax, amax);
            assert!(
                t <= b + 1e-9,
                "closed form {t} slower than a found profile {b}"
            );
            assert!(b - t < 2e-3 * (1.0 + t), "closed form {t}, grid {b}");
        }
    }
}
