//! Joint limits and the model's joint normalisation (spec-models §1.1.4):
//! q̃ = 2·(q − lo)/(hi − lo) − 1, inverse q = (q̃ + 1)/2·(hi − lo) + lo.

use crate::error::{Error, Result};

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct JointLimits {
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
}

impl JointLimits {
    pub fn new(lower: Vec<f64>, upper: Vec<f64>) -> Result<Self> {
        if lower.len() != upper.len() {
            return Err(Error::shape(
                "joint limits",
                format!("{} upper bounds", lower.len()),
                upper.len(),
            ));
        }
        // Written negated so that NaN bounds are refused too.
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        if let Some(j) = (0..lower.len()).find(|&j| !(lower[j] < upper[j])) {
            return Err(Error::invalid(
                "joint limits",
                format!(
                    "joint {} has lower {} ≥ upper {}",
                    j + 1,
                    lower[j],
                    upper[j]
                ),
            ));
        }
        Ok(JointLimits { lower, upper })
    }

    pub fn dof(&self) -> usize {
        self.lower.len()
    }

    /// Both bounds multiplied by `s` (AE plans and solves IK inside 0.95 × Real;
    /// note this widens joint 4's upper bound, spec-world Trap 1).
    pub fn scaled(&self, s: f64) -> JointLimits {
        JointLimits {
            lower: self.lower.iter().map(|v| v * s).collect(),
            upper: self.upper.iter().map(|v| v * s).collect(),
        }
    }

    /// Errors unless `q` has one finite value per joint.
    pub fn check(&self, q: &[f64]) -> Result<()> {
        if q.len() != self.dof() {
            return Err(Error::shape(
                "joint configuration",
                format!("{} joints", self.dof()),
                q.len(),
            ));
        }
        if let Some(j) = q.iter().position(|v| !v.is_finite()) {
            return Err(Error::invalid(
                "joint configuration",
                format!("joint {} is {}", j + 1, q[j]),
            ));
        }
        Ok(())
    }

    /// Radians → [−1, 1] (values outside the limits map outside [−1, 1]).
    pub fn normalize(&self, q: &[f64]) -> Result<Vec<f64>> {
        self.check(q)?;
        Ok((0..q.len())
            .map(|j| 2.0 * (q[j] - self.lower[j]) / (self.upper[j] - self.lower[j]) - 1.0)
            .collect())
    }

    /// Clamp into the limits, then normalise (what the official loader does).
    pub fn clamp_and_normalize(&self, q: &[f64]) -> Result<Vec<f64>> {
        self.normalize(&self.clamp(q)?)
    }

    /// [−1, 1] → radians. Inputs outside [−1, 1] are refused, as the official
    /// unnormaliser asserts.
    pub fn unnormalize(&self, qn: &[f64]) -> Result<Vec<f64>> {
        self.check(qn)?;
        if let Some(j) = qn.iter().position(|v| v.abs() > 1.0) {
            return Err(Error::invalid(
                "normalised configuration",
                format!("joint {} is {} (outside [-1, 1])", j + 1, qn[j]),
            ));
        }
        Ok((0..qn.len())
            .map(|j| (qn[j] + 1.0) / 2.0 * (self.upper[j] - self.lower[j]) + self.lower[j])
            .collect())
    }

    pub fn clamp(&self, q: &[f64]) -> Result<Vec<f64>> {
        self.check(q)?;
        Ok((0..q.len())
            .map(|j| q[j].clamp(self.lower[j], self.upper[j]))
            .collect())
    }

    /// Inside the limits, with the official ±1e-5 tolerance.
    pub fn contains(&self, q: &[f64]) -> bool {
        q.len() == self.dof()
            && (0..q.len()).all(|j| q[j] >= self.lower[j] - 1e-5 && q[j] <= self.upper[j] + 1e-5)
    }
}
