//! The depth camera: pinhole intrinsics, its pose, and the randomised poses of
//! the paper's partially observed evaluation (spec-world §6).
//!
//! Camera frame: x right, y down, z forward (OpenCV). A pixel (u, v) with depth
//! z (along the optical axis) is the point z · ((u − cx)/fx, (v − cy)/fy, 1),
//! as the official back-projection (integer pixel indices, no half-pixel shift).

use glam::{DMat4, DQuat, DVec3};
use rand::Rng;

use crate::scene::env::EnvKind;

/// Pinhole intrinsics and image size.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Default for Intrinsics {
    /// The MπNets / robofin camera (spec-world §6.2): 640 × 480, and cy equal
    /// to cx as the official code has it.
    fn default() -> Self {
        Intrinsics {
            width: 640,
            height: 480,
            fx: 616.365_295_41,
            fy: 616.202_941_89,
            cx: 310.258_819_58,
            cy: 310.258_819_58,
        }
    }
}

impl Intrinsics {
    /// The camera-frame direction (z = 1) through pixel (u, v).
    pub fn ray(&self, u: f64, v: f64) -> DVec3 {
        DVec3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }
}

/// Depths beyond this are no return (the official renderer drops > 10 m).
pub const MAX_DEPTH_M: f32 = 10.0;

/// A camera: intrinsics and world ← camera (x right, y down, z forward).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthCamera {
    pub intrinsics: Intrinsics,
    pub pose: DMat4,
}

/// OpenGL camera (looking along −z, y up) → ours: a half turn about x.
fn from_opengl(position: [f64; 3], wxyz: [f64; 4]) -> DMat4 {
    let q = DQuat::from_xyzw(wxyz[1], wxyz[2], wxyz[3], wxyz[0]).normalize();
    DMat4::from_rotation_translation(q, DVec3::from(position))
        * DMat4::from_rotation_x(std::f64::consts::PI)
}

/// MπNets' fixed camera per environment (spec-world §6.2; the "predefined
/// pose" the paper randomises), and the distance along its optical axis to
/// the point nearest the robot base, the pivot of the randomisation.
pub fn predefined(env: EnvKind) -> (DMat4, f64) {
    match env {
        EnvKind::Cubby => (
            from_opengl(
                [0.0831, 1.9870, 0.9996],
                [-0.10162, -0.06726, 0.54782, 0.82767],
            ),
            2.15,
        ),
        EnvKind::Tabletop => (
            from_opengl(
                [1.5032, -1.8173, 1.2781],
                [0.86872, 0.41809, 0.11516, 0.23929],
            ),
            2.62,
        ),
    }
}

/// The randomisation of App. C: yaw about the global z axis up to `yaw_deg`,
/// then tilt about the camera's own x axis up to `tilt_deg`, both about a
/// pivot on the optical axis; then a shift along the global y and z axes up
/// to `shift_m` each. All uniform (the paper gives the ranges only).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraJitter {
    pub yaw_deg: f64,
    pub tilt_deg: f64,
    pub shift_m: f64,
}

impl Default for CameraJitter {
    fn default() -> Self {
        CameraJitter {
            yaw_deg: 30.0,
            tilt_deg: 10.0,
            shift_m: 0.25,
        }
    }
}

/// `pose` jittered about the pivot `pivot_distance` ahead of it.
pub fn jitter(pose: DMat4, pivot_distance: f64, j: CameraJitter, rng: &mut impl Rng) -> DMat4 {
    let mut u = |m: f64| {
        if m > 0.0 {
            rng.random_range(-m..=m)
        } else {
            0.0
        }
    };
    let (yaw, tilt) = (u(j.yaw_deg).to_radians(), u(j.tilt_deg).to_radians());
    let (dy, dz) = (u(j.shift_m), u(j.shift_m));
    let pivot = pose.transform_point3(DVec3::new(0.0, 0.0, pivot_distance));
    let about = |rot: DMat4| DMat4::from_translation(pivot) * rot * DMat4::from_translation(-pivot);
    let yawed = about(DMat4::from_rotation_z(yaw)) * pose;
    let x_axis = yawed.x_axis.truncate().normalize();
    let tilted = about(DMat4::from_axis_angle(x_axis, tilt)) * yawed;
    DMat4::from_translation(DVec3::new(0.0, dy, dz)) * tilted
}

impl DepthCamera {
    /// The camera of `env`, randomised with `rng` (or fixed with `CameraJitter` zeros).
    pub fn for_env(env: EnvKind, j: CameraJitter, rng: &mut impl Rng) -> Self {
        let (pose, pivot) = predefined(env);
        DepthCamera {
            intrinsics: Intrinsics::default(),
            pose: jitter(pose, pivot, j, rng),
        }
    }
}

/// A calibration file: intrinsics and the camera pose in the robot's base
/// frame (eye-on-base), x right, y down, z forward.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Calibration {
    pub intrinsics: Intrinsics,
    /// Base ← camera.
    pub pose: crate::scene::problem::Pose,
}

impl Calibration {
    pub fn load(path: &std::path::Path) -> crate::error::Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| crate::error::Error::io(path, e))?;
        Self::from_json(&text, &path.display().to_string())
    }

    /// A calibration from its JSON text (`source` names it in errors).
    pub fn from_json(text: &str, source: &str) -> crate::error::Result<Self> {
        let c: Calibration = serde_json::from_str(text).map_err(|e| crate::error::Error::Format {
            what: format!("camera calibration {source}"),
            message: format!("{e} (expected {{\"intrinsics\": {{width, height, fx, fy, cx, cy}}, \"pose\": {{position, quaternion (w, x, y, z)}}}})"),
        })?;
        let k = c.intrinsics;
        if k.width == 0 || k.height == 0 || !(k.fx > 0.0 && k.fy > 0.0) {
            return Err(crate::error::Error::invalid(
                format!("camera calibration {source}"),
                format!("intrinsics {k:?} are not a camera"),
            ));
        }
        let p = &c.pose;
        let norm = p.quaternion.iter().map(|v| v * v).sum::<f64>().sqrt();
        let finite = p
            .position
            .iter()
            .chain(&p.quaternion)
            .all(|v| v.is_finite());
        if !finite || (norm - 1.0).abs() > 1e-3 {
            return Err(crate::error::Error::invalid(
                format!("camera calibration {source}"),
                format!(
                    "the pose's quaternion {:?} (w, x, y, z) has norm {norm}, expected 1 (and a finite position {:?})",
                    p.quaternion, p.position
                ),
            ));
        }
        Ok(c)
    }

    pub fn camera(&self) -> DepthCamera {
        DepthCamera {
            intrinsics: self.intrinsics,
            pose: self.pose.matrix(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Calibration;

    fn calibration(quaternion: &str) -> String {
        format!(
            r#"{{"intrinsics": {{"width": 64, "height": 48, "fx": 60, "fy": 60, "cx": 32, "cy": 24}},
               "pose": {{"position": [1, 0, 1], "quaternion": {quaternion}}}}}"#
        )
    }

    #[test]
    fn a_camera_pose_without_a_rotation_is_refused_by_name() {
        assert!(Calibration::from_json(&calibration("[1, 0, 0, 0]"), "c.json").is_ok());
        let err = Calibration::from_json(&calibration("[0, 0, 0, 0]"), "c.json").unwrap_err();
        assert!(
            err.to_string().contains("quaternion") && err.to_string().contains("c.json"),
            "{err}"
        );
        assert!(Calibration::from_json(&calibration("[2, 0, 0, 0]"), "c.json").is_err());
    }
}
