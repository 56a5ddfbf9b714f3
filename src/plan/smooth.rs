//! Time parametrisation and spline shortcutting (spec-world §5.2, the
//! released pipeline's `smooth`): a rest-to-rest cubic through the
//! waypoints, randomised shortcuts that replace a stretch of the curve by
//! one cubic between its end states when that is faster and valid, and
//! resampling at a fixed 0.055 s.
//!
//! Two timing rules. `Timing::Released` is the released code: durations from
//! the bang-bang profiles, so the cubics can exceed the acceleration limit
//! by up to 1.5× (and, on long rest-to-rest segments, the velocity limit),
//! and samples past the end extrapolate the last cubic. `Timing::Strict`
//! (the default) lengthens any cubic that would break a limit until it keeps
//! both, and holds the final configuration past the end, so every stored
//! trajectory respects the Panda's velocity and acceleration limits at
//! 0.055 s and ends exactly at its goal.

use rand::Rng;

use crate::plan::curve::{span_within_limits, Curve, Knot};
use crate::plan::ramp::min_time;
use crate::plan::validity::Validity;

/// The data's timestep (s).
pub const TIMESTEP_S: f64 = 0.055;
/// The released pipeline's shortcut iterations.
pub const SHORTCUT_ITERATIONS: usize = 1000;
/// Spline collision checks: every 10 ms along a new cubic, keeping states
/// that moved more than 3° in some joint since the last kept one.
const CHECK_DT_S: f64 = 0.01;
const CHECK_MOVE_RAD: f64 = 1.0 * std::f64::consts::PI / 180.0;

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Timing {
    Released,
    Strict,
}

impl std::str::FromStr for Timing {
    type Err = crate::error::Error;
    fn from_str(s: &str) -> crate::error::Result<Self> {
        match s {
            "strict" => Ok(Timing::Strict),
            "released" => Ok(Timing::Released),
            _ => Err(crate::error::Error::invalid(
                "timing",
                format!("{s:?}: expected strict or released"),
            )),
        }
    }
}

#[derive(Clone, Copy, Debug)]
pub struct SmoothOptions {
    pub iterations: usize,
    pub timestep: f64,
    pub timing: Timing,
}

impl Default for SmoothOptions {
    fn default() -> Self {
        SmoothOptions {
            iterations: SHORTCUT_ITERATIONS,
            timestep: TIMESTEP_S,
            timing: Timing::Strict,
        }
    }
}

/// Drops waypoints that barely move (every joint < 1e-3 from the last kept)
/// and interior waypoints whose incoming and outgoing directions agree within 1e-3.
pub fn simplify_waypoints(path: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let mut kept: Vec<Vec<f64>> = Vec::new();
    for q in path {
        let moved = kept
            .last()
            .is_none_or(|p| p.iter().zip(q).any(|(a, b)| (a - b).abs() >= 1e-3));
        if moved {
            kept.push(q.clone());
        }
    }
    if kept.len() == 1 && path.len() > 1 {
        // Start and goal closer than the threshold: keep both ends.
        kept.push(path.last().expect("non-empty").clone());
    }
    let direction = |a: &[f64], b: &[f64]| {
        let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| y - x).collect();
        let n = d.iter().map(|x| x * x).sum::<f64>().sqrt();
        d.into_iter().map(|x| x / n).collect::<Vec<_>>()
    };
    let mut out: Vec<Vec<f64>> = Vec::with_capacity(kept.len());
    for (i, q) in kept.iter().enumerate() {
        if i > 0 && i + 1 < kept.len() {
            let prev = out.last().expect("the first waypoint is kept");
            let (a, b) = (direction(prev, q), direction(q, &kept[i + 1]));
            if a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-3) {
                continue;
            }
        }
        out.push(q.clone());
    }
    out
}

/// Duration of a rest-to-rest straight segment of joint deltas `delta`.
fn segment_duration(delta: &[f64], vmax: &[f64], amax: &[f64], timing: Timing) -> f64 {
    // Scalar limits of the path parameter 0 → 1.
    let (mut v, mut a) = (f64::INFINITY, f64::INFINITY);
    for j in 0..delta.len() {
        if delta[j].abs() > 0.0 {
            v = v.min(vmax[j] / delta[j].abs());
            a = a.min(amax[j] / delta[j].abs());
        }
    }
    if !v.is_finite() {
        return 1e-3;
    }
    let released = if a.sqrt() <= v {
        2.0 / a.sqrt()
    } else {
        v / a + 1.0 / v
    };
    let t = match timing {
        Timing::Released => released,
        // A rest-to-rest cubic of duration T peaks at 1.5/T in velocity and
        // 6/T² in acceleration.
        Timing::Strict => released.max(1.5 / v).max((6.0 / a).sqrt()),
    };
    t.max(1e-3)
}

/// The initial rest-to-rest curve through `path`.
pub fn initial_curve(path: &[Vec<f64>], vmax: &[f64], amax: &[f64], timing: Timing) -> Curve {
    let mut times = vec![0.0];
    for w in path.windows(2) {
        let delta: Vec<f64> = w[0].iter().zip(&w[1]).map(|(a, b)| b - a).collect();
        let last = *times.last().expect("starts at 0");
        times.push(last + segment_duration(&delta, vmax, amax, timing));
    }
    Curve::through_at_rest(path, &times)
}

/// Whether the cubic from `a` to `b` is valid, checked at the sparse states
/// of `CHECK_DT_S` / `CHECK_MOVE_RAD` in bisection order.
fn span_valid(v: &Validity, a: &Knot, b: &Knot) -> bool {
    let span = Curve::from_span(a, b);
    let steps = ((b.t - a.t) / CHECK_DT_S).ceil().max(1.0) as usize;
    let mut kept: Vec<Vec<f64>> = Vec::new();
    for k in 0..=steps {
        let t = (a.t + k as f64 * CHECK_DT_S).min(b.t);
        let q = span.position(t);
        let far = kept.last().is_none_or(|p: &Vec<f64>| {
            p.iter()
                .zip(&q)
                .any(|(x, y)| (x - y).abs() > CHECK_MOVE_RAD)
        });
        if far || k == steps {
            kept.push(q);
        }
    }
    crate::plan::validity::bisection_order(kept.len())
        .into_iter()
        .all(|i| v.is_valid(&kept[i]))
}

/// One shortcut attempt between times t1 < t2; true if it was spliced in.
fn try_shortcut(curve: &mut Curve, v: &Validity, t1: f64, t2: f64, opts: &SmoothOptions) -> bool {
    let (vmax, amax) = (&v.velocity_limits, &v.acceleration_limits);
    let (q1, v1) = curve.state(t1);
    let (q2, v2) = curve.state(t2);
    let over = |vel: &[f64]| vel.iter().zip(vmax).any(|(x, m)| x.abs() > *m);
    if over(&v1) || over(&v2) {
        return false;
    }
    let mut duration: f64 = 1e-3;
    for j in 0..q1.len() {
        match min_time(q1[j], v1[j], q2[j], v2[j], vmax[j], amax[j]) {
            Some(t) => duration = duration.max(t),
            None => return false,
        }
    }
    let (a, mut b) = (
        Knot {
            t: t1,
            q: q1,
            v: v1,
        },
        Knot {
            t: t1 + duration,
            q: q2,
            v: v2,
        },
    );
    if opts.timing == Timing::Strict {
        while !span_within_limits(&a, &b, vmax, amax) {
            duration *= 1.05;
            b.t = t1 + duration;
            if duration >= t2 - t1 {
                return false;
            }
        }
    }
    if duration >= t2 - t1 {
        return false;
    }
    if !span_valid(v, &a, &b) {
        return false;
    }
    curve.splice(t1, t2, duration);
    true
}

/// The smoothed curve of a valid waypoint path.
pub fn smooth_curve(
    v: &Validity,
    path: &[Vec<f64>],
    opts: &SmoothOptions,
    rng: &mut impl Rng,
) -> Curve {
    let path = simplify_waypoints(path);
    let mut curve = initial_curve(
        &path,
        &v.velocity_limits,
        &v.acceleration_limits,
        opts.timing,
    );
    for _ in 0..opts.iterations {
        let d = curve.duration();
        if d <= 0.0 {
            break;
        }
        let (a, b) = (rng.random_range(0.0..d), rng.random_range(0.0..d));
        let (t1, t2) = (a.min(b), a.max(b));
        if t2 - t1 > 1e-9 {
            try_shortcut(&mut curve, v, t1, t2, opts);
        }
    }
    curve
}

/// Smooths `path` and resamples it at the timestep.
pub fn smooth(
    v: &Validity,
    path: &[Vec<f64>],
    opts: &SmoothOptions,
    rng: &mut impl Rng,
) -> Vec<Vec<f64>> {
    smooth_curve(v, path, opts, rng).resample(opts.timestep, opts.timing == Timing::Released)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn simplify_drops_duplicates_and_collinear_points() {
        let p = vec![
            vec![0.0, 0.0],
            vec![0.0, 0.0005],
            vec![0.5, 0.5],
            vec![1.0, 1.0],
            vec![1.0, 2.0],
        ];
        assert_eq!(
            simplify_waypoints(&p),
            vec![vec![0.0, 0.0], vec![1.0, 1.0], vec![1.0, 2.0]]
        );
    }

    #[test]
    fn strict_segments_keep_the_limits_released_ones_need_not() {
        let (vmax, amax) = ([2.175, 2.175], [15.0, 7.5]);
        for delta in [[0.05, 0.0], [1.0, 0.2], [2.5, -1.0]] {
            let path = vec![vec![0.0, 0.0], delta.to_vec()];
            let strict = initial_curve(&path, &vmax, &amax, Timing::Strict);
            let k = strict.knots();
            assert!(span_within_limits(&k[0], &k[1], &vmax, &amax), "{delta:?}");
            let released = initial_curve(&path, &vmax, &amax, Timing::Released);
            assert!(released.duration() <= strict.duration());
        }
        // The released rule's triangle breaks the acceleration limit (1.5×).
        let released = initial_curve(
            &[vec![0.0, 0.0], vec![0.05, 0.0]],
            &vmax,
            &amax,
            Timing::Released,
        );
        let k = released.knots();
        assert!(!span_within_limits(&k[0], &k[1], &vmax, &amax));
    }
}
