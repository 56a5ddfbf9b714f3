//! Scene primitives (spec-world §3): cuboids and cylinders with exact signed
//! distances, surface areas and surface sampling. Quaternions are w, x, y, z.

use glam::{DMat3, DQuat, DVec3};
use rand::Rng;

/// Below this a dimension counts as zero (padding rows of the official files).
pub const ZERO_VOLUME: f64 = 1e-7;

/// Rotation matrix of a w, x, y, z quaternion (normalised first; an all-zero
/// quaternion, as padding rows hold, is the identity).
pub fn rotation(wxyz: [f64; 4]) -> DMat3 {
    let q = DQuat::from_xyzw(wxyz[1], wxyz[2], wxyz[3], wxyz[0]);
    if q.length_squared() < 1e-24 {
        return DMat3::IDENTITY;
    }
    DMat3::from_quat(q.normalize())
}

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Cuboid {
    pub centre: [f64; 3],
    /// Full side lengths (not half extents).
    pub dims: [f64; 3],
    /// w, x, y, z.
    pub quaternion: [f64; 4],
}

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Cylinder {
    pub centre: [f64; 3],
    pub radius: f64,
    /// Along the local z axis, centred.
    pub height: f64,
    pub quaternion: [f64; 4],
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Primitive {
    Cuboid(Cuboid),
    Cylinder(Cylinder),
}

impl Cuboid {
    pub fn axis_aligned(centre: [f64; 3], dims: [f64; 3]) -> Self {
        Cuboid {
            centre,
            dims,
            quaternion: [1.0, 0.0, 0.0, 0.0],
        }
    }
    pub fn is_zero_volume(&self) -> bool {
        self.dims.iter().any(|d| d.abs() < ZERO_VOLUME)
    }
    pub fn rotation(&self) -> DMat3 {
        rotation(self.quaternion)
    }
    fn local(&self, p: DVec3) -> DVec3 {
        self.rotation().transpose() * (p - DVec3::from(self.centre))
    }
    /// ‖max(δ, 0)‖ + min(max δ, 0) with δ = |u| − d/2: negative inside, exact outside.
    pub fn sdf(&self, p: DVec3) -> f64 {
        let d = self.local(p).abs() - DVec3::from(self.dims) / 2.0;
        d.max(DVec3::ZERO).length() + d.max_element().min(0.0)
    }
    pub fn surface_area(&self) -> f64 {
        let [x, y, z] = self.dims;
        2.0 * (x * y + x * z + y * z)
    }
    /// Uniform on the surface: a face is chosen in proportion to its area.
    pub fn sample_surface(&self, rng: &mut impl Rng) -> DVec3 {
        let [dx, dy, dz] = self.dims;
        let half = DVec3::from(self.dims) / 2.0;
        let mut u = DVec3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        ) * half;
        let weights = [dy * dz, dx * dz, dx * dy];
        let mut pick = rng.random::<f64>() * (weights[0] + weights[1] + weights[2]);
        let mut axis = 0;
        while axis < 2 && pick >= weights[axis] {
            pick -= weights[axis];
            axis += 1;
        }
        let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
        u[axis] = sign * half[axis];
        self.rotation() * u + DVec3::from(self.centre)
    }
    /// Uniform inside the box.
    pub fn sample_volume(&self, rng: &mut impl Rng) -> DVec3 {
        let half = DVec3::from(self.dims) / 2.0;
        let u = DVec3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        ) * half;
        self.rotation() * u + DVec3::from(self.centre)
    }
    pub fn corners(&self) -> [DVec3; 8] {
        let half = DVec3::from(self.dims) / 2.0;
        let r = self.rotation();
        let c = DVec3::from(self.centre);
        std::array::from_fn(|i| {
            let s = DVec3::new(
                if i & 1 == 0 { -1.0 } else { 1.0 },
                if i & 2 == 0 { -1.0 } else { 1.0 },
                if i & 4 == 0 { -1.0 } else { 1.0 },
            );
            r * (s * half) + c
        })
    }
}

impl Cylinder {
    pub fn upright(centre: [f64; 3], radius: f64, height: f64) -> Self {
        Cylinder {
            centre,
            radius,
            height,
            quaternion: [1.0, 0.0, 0.0, 0.0],
        }
    }
    pub fn is_zero_volume(&self) -> bool {
        self.radius.abs() < ZERO_VOLUME || self.height.abs() < ZERO_VOLUME
    }
    pub fn rotation(&self) -> DMat3 {
        rotation(self.quaternion)
    }
    /// A 2-D box distance in (ρ, z) with half extents (r, h/2).
    pub fn sdf(&self, p: DVec3) -> f64 {
        let u = self.rotation().transpose() * (p - DVec3::from(self.centre));
        let rho = (u.x * u.x + u.y * u.y).sqrt();
        let dx = rho - self.radius;
        let dz = u.z.abs() - self.height / 2.0;
        (dx.max(0.0).powi(2) + dz.max(0.0).powi(2)).sqrt() + dx.max(dz).min(0.0)
    }
    /// 2πr·h + 2πr² (geometrout's, not AE's torch volume; spec-world Trap 10).
    pub fn surface_area(&self) -> f64 {
        let r = self.radius;
        std::f64::consts::TAU * r * self.height + std::f64::consts::TAU * r * r
    }
    /// Caps with probability πr²/A each, radius U(0, r) on a cap (centre-heavy,
    /// as the official sampler), the side otherwise.
    pub fn sample_surface(&self, rng: &mut impl Rng) -> DVec3 {
        let r = self.radius;
        let cap = std::f64::consts::PI * r * r;
        let total = self.surface_area();
        let pick = rng.random::<f64>() * total;
        let angle = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        let u = if pick < cap || pick >= total - cap {
            let z = if pick < cap {
                -self.height / 2.0
            } else {
                self.height / 2.0
            };
            let rho = rng.random_range(0.0..r);
            DVec3::new(rho * angle.cos(), rho * angle.sin(), z)
        } else {
            DVec3::new(
                r * angle.cos(),
                r * angle.sin(),
                rng.random_range(-self.height / 2.0..self.height / 2.0),
            )
        };
        self.rotation() * u + DVec3::from(self.centre)
    }
}

fn sign_of(v: f64) -> f64 {
    if v >= 0.0 {
        1.0
    } else {
        -1.0
    }
}

impl Primitive {
    pub fn sdf(&self, p: DVec3) -> f64 {
        match self {
            Primitive::Cuboid(c) => c.sdf(p),
            Primitive::Cylinder(c) => c.sdf(p),
        }
    }

    /// (sdf, ∇sdf in world axes), the twin of `primitive_sdf_grad` in
    /// `shaders/sdf_common.wgsl`: outside, the direction from the nearest
    /// surface point; inside, the normal of the nearest face (cuboid) or of
    /// the side or cap (cylinder).
    pub fn sdf_grad(&self, p: DVec3) -> (f64, DVec3) {
        let (r, centre) = match self {
            Primitive::Cuboid(c) => (c.rotation(), DVec3::from(c.centre)),
            Primitive::Cylinder(c) => (c.rotation(), DVec3::from(c.centre)),
        };
        let u = r.transpose() * (p - centre);
        let (d, g) = match self {
            Primitive::Cuboid(c) => {
                let e = u.abs() - DVec3::from(c.dims) / 2.0;
                let s = DVec3::new(sign_of(u.x), sign_of(u.y), sign_of(u.z));
                let outside = e.max(DVec3::ZERO);
                let len = outside.length();
                if len > 0.0 {
                    (len, s * outside / len)
                } else {
                    // Inside: the nearest face (largest e), x before y before z.
                    let (mut g, mut m) = (DVec3::new(s.x, 0.0, 0.0), e.x);
                    if e.y > m {
                        (g, m) = (DVec3::new(0.0, s.y, 0.0), e.y);
                    }
                    if e.z > m {
                        (g, m) = (DVec3::new(0.0, 0.0, s.z), e.z);
                    }
                    (m, g)
                }
            }
            Primitive::Cylinder(c) => {
                let rho = (u.x * u.x + u.y * u.y).sqrt();
                let radial = if rho > 0.0 {
                    DVec3::new(u.x / rho, u.y / rho, 0.0)
                } else {
                    DVec3::X
                };
                let axial = DVec3::new(0.0, 0.0, sign_of(u.z));
                let (ex, ez) = (rho - c.radius, u.z.abs() - c.height / 2.0);
                let (ox, oz) = (ex.max(0.0), ez.max(0.0));
                let len = (ox * ox + oz * oz).sqrt();
                if len > 0.0 {
                    (len, (ox * radial + oz * axial) / len)
                } else if ex > ez {
                    (ex, radial)
                } else {
                    (ez, axial)
                }
            }
        };
        (d, r * g)
    }
    pub fn surface_area(&self) -> f64 {
        match self {
            Primitive::Cuboid(c) => c.surface_area(),
            Primitive::Cylinder(c) => c.surface_area(),
        }
    }
    pub fn sample_surface(&self, rng: &mut impl Rng) -> DVec3 {
        match self {
            Primitive::Cuboid(c) => c.sample_surface(rng),
            Primitive::Cylinder(c) => c.sample_surface(rng),
        }
    }
    pub fn is_zero_volume(&self) -> bool {
        match self {
            Primitive::Cuboid(c) => c.is_zero_volume(),
            Primitive::Cylinder(c) => c.is_zero_volume(),
        }
    }
    pub fn centre(&self) -> [f64; 3] {
        match self {
            Primitive::Cuboid(c) => c.centre,
            Primitive::Cylinder(c) => c.centre,
        }
    }
}
