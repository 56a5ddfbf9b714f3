//! A piecewise cubic Hermite curve in joint space: knots carry a time, a
//! position and a velocity, and each span between two knots is the cubic
//! that matches both. Cutting a span at an interior time and re-using the
//! cut point as a knot reproduces the same cubic, which is what makes
//! splicing a shortcut exact.

/// One knot of the curve.
#[derive(Clone, Debug, PartialEq)]
pub struct Knot {
    pub t: f64,
    pub q: Vec<f64>,
    pub v: Vec<f64>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Curve {
    /// At least one knot, times strictly increasing, the first at 0.
    knots: Vec<Knot>,
}

/// Position, velocity and acceleration of the cubic between `a` and `b` at
/// time `t` (which may lie outside [a.t, b.t]: the cubic is extended).
fn hermite(a: &Knot, b: &Knot, t: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let h = b.t - a.t;
    let s = (t - a.t) / h;
    let (s2, s3) = (s * s, s * s * s);
    let (h00, h10, h01, h11) = (
        2.0 * s3 - 3.0 * s2 + 1.0,
        s3 - 2.0 * s2 + s,
        -2.0 * s3 + 3.0 * s2,
        s3 - s2,
    );
    let (d00, d10, d01, d11) = (
        6.0 * s2 - 6.0 * s,
        3.0 * s2 - 4.0 * s + 1.0,
        -6.0 * s2 + 6.0 * s,
        3.0 * s2 - 2.0 * s,
    );
    let (e00, e10, e01, e11) = (12.0 * s - 6.0, 6.0 * s - 4.0, 6.0 - 12.0 * s, 6.0 * s - 2.0);
    let n = a.q.len();
    let (mut q, mut v, mut acc) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    for j in 0..n {
        let (q0, v0, q1, v1) = (a.q[j], a.v[j] * h, b.q[j], b.v[j] * h);
        q[j] = h00 * q0 + h10 * v0 + h01 * q1 + h11 * v1;
        v[j] = (d00 * q0 + d10 * v0 + d01 * q1 + d11 * v1) / h;
        acc[j] = (e00 * q0 + e10 * v0 + e01 * q1 + e11 * v1) / (h * h);
    }
    (q, v, acc)
}

/// Whether the cubic from `a` to `b` keeps every joint's |velocity| ≤ `vmax`
/// and |acceleration| ≤ `amax` throughout (the velocity is quadratic in time,
/// so its extremes are at the ends or where the acceleration vanishes; the
/// acceleration is linear, so its extremes are at the ends).
pub fn span_within_limits(a: &Knot, b: &Knot, vmax: &[f64], amax: &[f64]) -> bool {
    const TOL: f64 = 1e-9;
    let (_, va, aa) = hermite(a, b, a.t);
    let (_, vb, ab) = hermite(a, b, b.t);
    (0..a.q.len()).all(|j| {
        let ok_ends = va[j].abs() <= vmax[j] * (1.0 + TOL) + TOL
            && vb[j].abs() <= vmax[j] * (1.0 + TOL) + TOL
            && aa[j].abs() <= amax[j] * (1.0 + TOL) + TOL
            && ab[j].abs() <= amax[j] * (1.0 + TOL) + TOL;
        if !ok_ends {
            return false;
        }
        // Acceleration is linear: zero at the fraction aa/(aa − ab).
        if aa[j] * ab[j] < 0.0 {
            let t = a.t + (b.t - a.t) * aa[j] / (aa[j] - ab[j]);
            let (_, v, _) = hermite(a, b, t);
            v[j].abs() <= vmax[j] * (1.0 + TOL) + TOL
        } else {
            true
        }
    })
}

impl Curve {
    /// Rest-to-rest: a curve through `waypoints` at `times` with zero velocity at every knot.
    pub fn through_at_rest(waypoints: &[Vec<f64>], times: &[f64]) -> Self {
        assert_eq!(waypoints.len(), times.len());
        assert!(!waypoints.is_empty());
        Curve {
            knots: waypoints
                .iter()
                .zip(times)
                .map(|(q, &t)| Knot {
                    t,
                    q: q.clone(),
                    v: vec![0.0; q.len()],
                })
                .collect(),
        }
    }

    /// The single cubic from `a` to `b`.
    pub fn from_span(a: &Knot, b: &Knot) -> Self {
        Curve {
            knots: vec![a.clone(), b.clone()],
        }
    }

    pub fn knots(&self) -> &[Knot] {
        &self.knots
    }

    pub fn duration(&self) -> f64 {
        self.knots.last().expect("a curve has a knot").t
    }

    /// The span index for time `t` (the first or last span outside the domain).
    fn span(&self, t: f64) -> usize {
        let n = self.knots.len();
        if n < 2 {
            return 0;
        }
        let i = self.knots.partition_point(|k| k.t <= t);
        i.clamp(1, n - 1) - 1
    }

    /// Position and velocity at `t`; outside [0, duration] the end spans'
    /// cubics are extended.
    pub fn state(&self, t: f64) -> (Vec<f64>, Vec<f64>) {
        if self.knots.len() == 1 {
            let k = &self.knots[0];
            return (k.q.clone(), k.v.clone());
        }
        let i = self.span(t);
        let (q, v, _) = hermite(&self.knots[i], &self.knots[i + 1], t);
        (q, v)
    }

    pub fn position(&self, t: f64) -> Vec<f64> {
        self.state(t).0
    }

    /// Replaces the curve between `t1` and `t2` (0 ≤ t1 < t2 ≤ duration) by
    /// one span of length `duration` from the state at t1 to the state at t2;
    /// later knots are shifted by duration − (t2 − t1).
    pub fn splice(&mut self, t1: f64, t2: f64, duration: f64) {
        let (q1, v1) = self.state(t1);
        let (q2, v2) = self.state(t2);
        let shift = duration - (t2 - t1);
        let mut knots: Vec<Knot> = self.knots.iter().filter(|k| k.t < t1).cloned().collect();
        knots.push(Knot {
            t: t1,
            q: q1,
            v: v1,
        });
        knots.push(Knot {
            t: t1 + duration,
            q: q2,
            v: v2,
        });
        knots.extend(self.knots.iter().filter(|k| k.t > t2).map(|k| Knot {
            t: k.t + shift,
            ..k.clone()
        }));
        self.knots = knots;
    }

    /// Samples at `timestep` from 0: ceil(1 + duration/timestep) of them.
    /// Samples past the end are extrapolated by the last cubic when
    /// `extrapolate` (the released pipeline), else hold the final knot.
    pub fn resample(&self, timestep: f64, extrapolate: bool) -> Vec<Vec<f64>> {
        let d = self.duration();
        let n = (1.0 + d / timestep - 1e-9).ceil().max(1.0) as usize;
        (0..n)
            .map(|k| {
                let t = k as f64 * timestep;
                if t > d && !extrapolate {
                    self.knots.last().expect("a curve has a knot").q.clone()
                } else {
                    self.position(t)
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn knot(t: f64, q: f64, v: f64) -> Knot {
        Knot {
            t,
            q: vec![q],
            v: vec![v],
        }
    }

    #[test]
    fn hermite_matches_its_ends_and_a_cut_reproduces_it() {
        let mut c = Curve {
            knots: vec![knot(0.0, 0.0, 1.0), knot(2.0, 1.0, -0.5)],
        };
        let (q, v) = c.state(2.0);
        assert!((q[0] - 1.0).abs() < 1e-12 && (v[0] + 0.5).abs() < 1e-12);
        let before: Vec<f64> = (0..=20).map(|i| c.position(i as f64 * 0.1)[0]).collect();
        // A zero-shift splice at interior times only adds knots.
        c.splice(0.5, 1.5, 1.0);
        assert_eq!(c.knots.len(), 4);
        for (i, b) in before.iter().enumerate() {
            assert!((c.position(i as f64 * 0.1)[0] - b).abs() < 1e-12);
        }
    }

    #[test]
    fn limits_catch_the_interior_velocity_peak() {
        // Rest to rest over 1 rad in 1 s: peak velocity 1.5 at the middle, acceleration 6.
        let (a, b) = (knot(0.0, 0.0, 0.0), knot(1.0, 1.0, 0.0));
        assert!(span_within_limits(&a, &b, &[1.5], &[6.0]));
        assert!(!span_within_limits(&a, &b, &[1.49], &[6.0]));
        assert!(!span_within_limits(&a, &b, &[1.5], &[5.9]));
    }

    #[test]
    fn resample_counts_and_ends() {
        let c = Curve::through_at_rest(&[vec![0.0], vec![1.0]], &[0.0, 0.1]);
        let held = c.resample(0.055, false);
        assert_eq!(held.len(), 3); // ceil(1 + 0.1/0.055) = 3
        assert_eq!(held[2], vec![1.0]);
        let extrapolated = c.resample(0.055, true);
        assert!(extrapolated[2][0] != 1.0);
    }
}
