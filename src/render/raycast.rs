//! Ray–primitive intersections for the picture renderer: the first hit of a
//! ray with a cuboid, cylinder or sphere, with its outward normal.

use glam::{DMat3, DVec3};

use crate::scene::{Cuboid, Cylinder};

#[derive(Clone, Copy, Debug)]
pub struct Ray {
    pub origin: DVec3,
    /// Unit length.
    pub dir: DVec3,
}

#[derive(Clone, Copy, Debug)]
pub struct Hit {
    pub t: f64,
    pub normal: DVec3,
}

/// Slab test in the box's frame.
pub fn cuboid(ray: &Ray, c: &Cuboid) -> Option<Hit> {
    let r: DMat3 = c.rotation();
    let rt = r.transpose();
    let o = rt * (ray.origin - DVec3::from(c.centre));
    let d = rt * ray.dir;
    let half = DVec3::from(c.dims) / 2.0;
    let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
    let mut axis0 = 0;
    for i in 0..3 {
        if d[i].abs() < 1e-15 {
            if o[i].abs() > half[i] {
                return None;
            }
            continue;
        }
        let (mut a, mut b) = ((-half[i] - o[i]) / d[i], (half[i] - o[i]) / d[i]);
        if a > b {
            std::mem::swap(&mut a, &mut b);
        }
        if a > t0 {
            t0 = a;
            axis0 = i;
        }
        t1 = t1.min(b);
        if t0 > t1 {
            return None;
        }
    }
    if t1 < 0.0 {
        return None;
    }
    let (t, inside) = if t0 >= 0.0 { (t0, false) } else { (t1, true) };
    let mut n = DVec3::ZERO;
    if inside {
        // Exit face: the axis where the local point reaches the boundary.
        let p = o + d * t;
        let i = (0..3)
            .max_by(|&a, &b| (p[a].abs() / half[a]).total_cmp(&(p[b].abs() / half[b])))
            .unwrap_or(0);
        n[i] = p[i].signum();
    } else {
        n[axis0] = -d[axis0].signum();
    }
    Some(Hit { t, normal: r * n })
}

/// Side (quadratic in the local xy plane) and the two caps.
pub fn cylinder(ray: &Ray, c: &Cylinder) -> Option<Hit> {
    let r = c.rotation();
    let rt = r.transpose();
    let o = rt * (ray.origin - DVec3::from(c.centre));
    let d = rt * ray.dir;
    let h = c.height / 2.0;
    let mut best: Option<(f64, DVec3)> = None;
    let mut consider = |t: f64, n: DVec3| {
        if t >= 0.0 && best.is_none_or(|(bt, _)| t < bt) {
            best = Some((t, n));
        }
    };
    let a = d.x * d.x + d.y * d.y;
    if a > 1e-15 {
        let b = 2.0 * (o.x * d.x + o.y * d.y);
        let cc = o.x * o.x + o.y * o.y - c.radius * c.radius;
        let disc = b * b - 4.0 * a * cc;
        if disc >= 0.0 {
            for t in [
                (-b - disc.sqrt()) / (2.0 * a),
                (-b + disc.sqrt()) / (2.0 * a),
            ] {
                let p = o + d * t;
                if p.z.abs() <= h {
                    consider(t, DVec3::new(p.x, p.y, 0.0).normalize_or_zero());
                }
            }
        }
    }
    if d.z.abs() > 1e-15 {
        for z in [-h, h] {
            let t = (z - o.z) / d.z;
            let p = o + d * t;
            if p.x * p.x + p.y * p.y <= c.radius * c.radius {
                consider(t, DVec3::new(0.0, 0.0, z.signum()));
            }
        }
    }
    best.map(|(t, n)| Hit { t, normal: r * n })
}

pub fn sphere(ray: &Ray, centre: DVec3, radius: f64) -> Option<Hit> {
    let oc = ray.origin - centre;
    let b = oc.dot(ray.dir);
    let c = oc.length_squared() - radius * radius;
    let disc = b * b - c;
    if disc < 0.0 {
        return None;
    }
    let s = disc.sqrt();
    let t = if -b - s >= 0.0 { -b - s } else { -b + s };
    (t >= 0.0).then(|| Hit {
        t,
        normal: (ray.origin + ray.dir * t - centre) / radius,
    })
}
