//! Inverse kinematics for the target frame. A redundant arm (more than six
//! joints) keeps its last joint as the free parameter (as IKFast's Panda
//! solver in the official pipeline): for a given q7, Levenberg–Marquardt damped
//! least squares on joints 1–6 from a random seed; an arm of six joints or
//! fewer has no free joint and solves for all of them. Each step is projected
//! onto the joint limits. Converges to 1e-6 m / 1e-5 rad or reports failure
//! (`None`).
//!
//! Collision-free IK (spec-world §1.7) retries with fresh q7 and seeds.

use glam::{DMat3, DMat4, DVec3};
use rand::Rng;

use crate::error::Result;
use crate::robot::chain::JointKind;
use crate::robot::{JointLimits, Robot};

/// Convergence and effort settings.
#[derive(Clone, Copy, Debug)]
pub struct IkOptions {
    pub max_iterations: usize,
    pub position_tolerance: f64,
    pub rotation_tolerance: f64,
    /// Initial damping λ of (JᵀJ + λ²I) Δ = Jᵀe (adapted as it goes).
    pub damping: f64,
}

impl Default for IkOptions {
    fn default() -> Self {
        IkOptions {
            max_iterations: 200,
            position_tolerance: 1e-6,
            rotation_tolerance: 1e-5,
            damping: 1e-2,
        }
    }
}

/// Weight of squared rotation error (rad²) against position error (m²).
const ROTATION_WEIGHT: f64 = 0.1;

/// Axis-angle vector of rotation `r` (log map).
fn log_rotation(r: DMat3) -> DVec3 {
    let (axis, angle) = glam::DQuat::from_mat3(&r).normalize().to_axis_angle();
    let angle = if angle > std::f64::consts::PI {
        angle - std::f64::consts::TAU
    } else {
        angle
    };
    axis * angle
}

/// Position and rotation error of `pose` against `target` (world frame).
pub fn pose_error(pose: DMat4, target: DMat4) -> (DVec3, DVec3) {
    let dp = target.w_axis.truncate() - pose.w_axis.truncate();
    let dr = log_rotation(DMat3::from_mat4(target) * DMat3::from_mat4(pose).transpose());
    (dp, dr)
}

/// Solves A x = b (n ≤ 8) by Gaussian elimination with partial pivoting.
fn solve(mut a: [[f64; 8]; 8], mut b: [f64; 8], n: usize) -> Option<[f64; 8]> {
    for c in 0..n {
        let p = (c..n).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[p][c].abs() < 1e-14 {
            return None;
        }
        a.swap(c, p);
        b.swap(c, p);
        for r in c + 1..n {
            let f = a[r][c] / a[c][c];
            let pivot_row = a[c];
            for (k, v) in a[r].iter_mut().enumerate().take(n).skip(c) {
                *v -= f * pivot_row[k];
            }
            b[r] -= f * b[c];
        }
    }
    let mut x = [0.0; 8];
    for r in (0..n).rev() {
        let s: f64 = (r + 1..n).map(|k| a[r][k] * x[k]).sum();
        x[r] = (b[r] - s) / a[r][r];
    }
    Some(x)
}

impl Robot {
    /// IK for a target-frame pose with the last joint fixed at `q_free` (arms
    /// of more than six joints; ignored otherwise), from `seed` (its last
    /// entry is replaced by `q_free`). `None` if it does not converge inside
    /// `limits`.
    pub fn ik_from(
        &self,
        target: DMat4,
        q_free: f64,
        seed: &[f64],
        limits: &JointLimits,
        opts: &IkOptions,
    ) -> Option<Vec<f64>> {
        let dof = self.dof();
        let redundant = dof > 6;
        let solve_n = if redundant { dof - 1 } else { dof };
        if solve_n > 8 {
            return None;
        }
        let mut q = seed.to_vec();
        if redundant {
            q[dof - 1] = q_free;
        }
        // The arm joints' indices in the chain, to read their world axes.
        let arm: Vec<usize> = (0..dof)
            .map(|v| {
                self.chain.joints.iter().position(|j| {
                    j.drive.is_some_and(|d| d.variable == v) && j.kind != JointKind::Fixed
                })
            })
            .collect::<Option<_>>()?;
        // Levenberg–Marquardt: a step that does not lower the error is undone and
        // the damping raised; one that does is kept and the damping lowered.
        let error_of = |q: &[f64]| -> Option<(DMat4, Vec<DMat4>, DVec3, DVec3, f64)> {
            let vars = self.variables(q).ok()?;
            let poses = self.chain.forward_from(&vars, self.base, DMat4::IDENTITY);
            let end = poses[self.target_frame];
            let (dp, dr) = pose_error(end, target);
            let cost = dp.length_squared() + ROTATION_WEIGHT * dr.length_squared();
            Some((end, poses, dp, dr, cost))
        };
        let mut lambda = opts.damping;
        let mut current = error_of(&q)?;
        for _ in 0..opts.max_iterations {
            let (end, poses, dp, dr, cost) = &current;
            if dp.length() < opts.position_tolerance && dr.length() < opts.rotation_tolerance {
                return limits.contains(&q).then_some(q);
            }
            // Geometric Jacobian of the solved joints: revolute [z × (p_end − p_i); z],
            // prismatic [z; 0].
            let mut jac = [[0.0f64; 8]; 6];
            for (c, &ji) in arm.iter().take(solve_n).enumerate() {
                let joint = &self.chain.joints[ji];
                let frame = poses[joint.parent] * joint.origin;
                let z = DMat3::from_mat4(frame) * joint.axis;
                let (lin, ang) = match joint.kind {
                    JointKind::Prismatic => (z, DVec3::ZERO),
                    _ => (z.cross(end.w_axis.truncate() - frame.w_axis.truncate()), z),
                };
                for r in 0..3 {
                    jac[r][c] = lin[r];
                    jac[r + 3][c] = ang[r] * ROTATION_WEIGHT.sqrt();
                }
            }
            let w = ROTATION_WEIGHT.sqrt();
            let e = [dp.x, dp.y, dp.z, w * dr.x, w * dr.y, w * dr.z];
            let mut a = [[0.0f64; 8]; 8];
            let mut b = [0.0f64; 8];
            for i in 0..solve_n {
                for k in 0..solve_n {
                    a[i][k] = (0..6).map(|r| jac[r][i] * jac[r][k]).sum::<f64>();
                }
                a[i][i] += lambda * lambda;
                b[i] = (0..6).map(|r| jac[r][i] * e[r]).sum();
            }
            let step = solve(a, b, solve_n)?;
            let mut trial = q.clone();
            for i in 0..solve_n {
                trial[i] = (q[i] + step[i]).clamp(limits.lower[i], limits.upper[i]);
            }
            let next = error_of(&trial)?;
            if next.4 < *cost {
                q = trial;
                current = next;
                lambda = (lambda / 3.0).max(1e-6);
            } else {
                lambda *= 4.0;
                if lambda > 1e3 {
                    return None;
                }
            }
        }
        None
    }

    /// IK with random seeds until one converges (`tries` at most).
    pub fn ik(
        &self,
        target: DMat4,
        q_free: f64,
        limits: &JointLimits,
        tries: usize,
        rng: &mut impl Rng,
    ) -> Option<Vec<f64>> {
        let opts = IkOptions::default();
        (0..tries).find_map(|_| {
            let seed = random_configuration(limits, rng);
            self.ik_from(target, q_free, &seed, limits, &opts)
        })
    }

    /// spec-world §1.7: up to `retries + 1` times, a random q7 (inside `limits`;
    /// unused by arms of six joints or fewer) and seed; keep solutions `accept` calls valid (the collision check). With
    /// `close_to`, all valid solutions are collected and the nearest returned;
    /// otherwise the first.
    pub fn collision_free_ik(
        &self,
        target: DMat4,
        limits: &JointLimits,
        retries: usize,
        close_to: Option<&[f64]>,
        rng: &mut impl Rng,
        mut accept: impl FnMut(&[f64]) -> Result<bool>,
    ) -> Result<Option<Vec<f64>>> {
        let opts = IkOptions::default();
        let dof = self.dof();
        let mut best: Option<(f64, Vec<f64>)> = None;
        for _ in 0..=retries {
            let q_free = rng.random_range(limits.lower[dof - 1]..limits.upper[dof - 1]);
            let seed = random_configuration(limits, rng);
            let Some(q) = self.ik_from(target, q_free, &seed, limits, &opts) else {
                continue;
            };
            if !accept(&q)? {
                continue;
            }
            match close_to {
                None => return Ok(Some(q)),
                Some(c) => {
                    let d: f64 = q
                        .iter()
                        .zip(c)
                        .map(|(a, b)| (a - b).powi(2))
                        .sum::<f64>()
                        .sqrt();
                    if best.as_ref().is_none_or(|(bd, _)| d < *bd) {
                        best = Some((d, q));
                    }
                }
            }
        }
        Ok(best.map(|(_, q)| q))
    }
}

/// Uniform inside `limits`.
pub fn random_configuration(limits: &JointLimits, rng: &mut impl Rng) -> Vec<f64> {
    (0..limits.dof())
        .map(|j| rng.random_range(limits.lower[j]..limits.upper[j]))
        .collect()
}
