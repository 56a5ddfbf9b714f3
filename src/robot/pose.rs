//! Checks of poses handed in from outside (targets, camera poses).

use glam::{DMat3, DMat4};

use crate::error::{Error, Result};

/// Errors unless `m` is a rigid transform (orthonormal rotation, det 1, last row 0 0 0 1).
pub fn check_rigid(m: DMat4, what: &str) -> Result<()> {
    let r = DMat3::from_mat4(m);
    let err = (r * r.transpose() - DMat3::IDENTITY)
        .to_cols_array()
        .iter()
        .fold(0.0f64, |a, v| a.max(v.abs()));
    let row = m.row(3);
    if !m.to_cols_array().iter().all(|v| v.is_finite())
        || err > 1e-4
        || (r.determinant() - 1.0).abs() > 1e-4
        || (row - glam::DVec4::new(0.0, 0.0, 0.0, 1.0))
            .abs()
            .max_element()
            > 1e-9
    {
        return Err(Error::invalid(
            what,
            format!(
                "not a rigid transform (‖RRᵀ − I‖ = {err:.1e}, det {:.6}, last row {row:?})",
                r.determinant()
            ),
        ));
    }
    Ok(())
}
