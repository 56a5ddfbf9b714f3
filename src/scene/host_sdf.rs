//! The primitives of `shaders/sdf_common.wgsl` on the host device: the
//! `Primitive` struct as the kernels bind it and `primitive_sdf_grad` in f32
//! with the WGSL's formulas, shared by the host kernels that need an SDF
//! gradient (ROPE's hinge, the training loss) or the primitives (depth).

use bytemuck::{Pod, Zeroable};

/// `Primitive` of sdf_common.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub(crate) struct HostPrimitive {
    pub centre: [f32; 4],
    pub size: [f32; 4],
    /// Rows of the world → local rotation.
    pub inv: [[f32; 4]; 3],
    /// x: kind (0 empty slot, 1 cuboid, 2 cylinder).
    pub info: [u32; 4],
}

/// "No primitive": the WGSL's far distance.
pub(crate) const FAR: f32 = 3.4e38;

#[inline]
pub(crate) fn dot3(a: &[f32; 4], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
pub(crate) fn sign_of(v: f32) -> f32 {
    if v >= 0.0 {
        1.0
    } else {
        -1.0
    }
}

/// `to_world`: g.x·inv0 + g.y·inv1 + g.z·inv2.
#[inline]
pub(crate) fn to_world(q: &HostPrimitive, g: [f32; 3]) -> [f32; 3] {
    let [a, b, c] = &q.inv;
    [
        g[0] * a[0] + g[1] * b[0] + g[2] * c[0],
        g[0] * a[1] + g[1] * b[1] + g[2] * c[1],
        g[0] * a[2] + g[1] * b[2] + g[2] * c[2],
    ]
}

/// `primitive_sdf_grad`: (∇sdf in world axes, sdf); a cuboid when info.x is 1,
/// else a cylinder (callers skip kind 0, the empty slot).
pub(crate) fn sdf_grad(q: &HostPrimitive, x: [f32; 3]) -> ([f32; 3], f32) {
    let d = [x[0] - q.centre[0], x[1] - q.centre[1], x[2] - q.centre[2]];
    let u = [dot3(&q.inv[0], d), dot3(&q.inv[1], d), dot3(&q.inv[2], d)];
    if q.info[0] == 1 {
        let e = [
            u[0].abs() - q.size[0],
            u[1].abs() - q.size[1],
            u[2].abs() - q.size[2],
        ];
        let s = [sign_of(u[0]), sign_of(u[1]), sign_of(u[2])];
        let o = [e[0].max(0.0), e[1].max(0.0), e[2].max(0.0)];
        let len = (o[0] * o[0] + o[1] * o[1] + o[2] * o[2]).sqrt();
        if len > 0.0 {
            let g = [s[0] * o[0] / len, s[1] * o[1] / len, s[2] * o[2] / len];
            return (to_world(q, g), len);
        }
        // Inside: the face nearest (largest e), first axis on ties.
        let mut g = [s[0], 0.0, 0.0];
        let mut m = e[0];
        if e[1] > m {
            g = [0.0, s[1], 0.0];
            m = e[1];
        }
        if e[2] > m {
            g = [0.0, 0.0, s[2]];
            m = e[2];
        }
        return (to_world(q, g), m);
    }
    let rho = (u[0] * u[0] + u[1] * u[1]).sqrt();
    let radial = if rho > 0.0 {
        [u[0] / rho, u[1] / rho, 0.0]
    } else {
        [1.0, 0.0, 0.0]
    };
    let axial = [0.0, 0.0, sign_of(u[2])];
    let e = [rho - q.size[0], u[2].abs() - q.size[1]];
    let o = [e[0].max(0.0), e[1].max(0.0)];
    let len = (o[0] * o[0] + o[1] * o[1]).sqrt();
    if len > 0.0 {
        let g = [
            (o[0] * radial[0] + o[1] * axial[0]) / len,
            (o[0] * radial[1] + o[1] * axial[1]) / len,
            (o[0] * radial[2] + o[1] * axial[2]) / len,
        ];
        return (to_world(q, g), len);
    }
    if e[0] > e[1] {
        return (to_world(q, radial), e[0]);
    }
    (to_world(q, axial), e[1])
}

/// Each `#[repr(C)]` struct here against the WGSL struct it mirrors.
#[cfg(test)]
mod wgsl_layout {
    use super::*;
    use crate::gpu::layout::assert_mirrors_wgsl;

    #[test]
    fn structs_mirror_the_wgsl() {
        assert_mirrors_wgsl!(HostPrimitive, "Primitive", &[include_str!("../../shaders/sdf_common.wgsl"), include_str!("../../shaders/sdf.wgsl")], [centre, size, inv => ["inv0", "inv1", "inv2"], info]);
    }
}
