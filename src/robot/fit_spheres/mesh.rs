//! Triangle meshes: STL reading (binary or ASCII), mesh file paths, and the
//! mesh geometry (signed distance, inside test, surface samples).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use glam::DVec3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::error::{Error, Result};

/// Where a URDF mesh file name points.
pub(super) fn mesh_path(filename: &str, urdf_dir: &Path) -> PathBuf {
    if let Some(rest) = filename.strip_prefix("file://") {
        return PathBuf::from(rest);
    }
    if let Some(rest) = filename.strip_prefix("package://") {
        let rest = rest.split_once('/').map_or(rest, |(_, r)| r);
        return urdf_dir.join(rest);
    }
    urdf_dir.join(filename)
}

/// An STL file's triangles (binary or ASCII).
pub fn read_stl(path: &Path) -> Result<Vec<[DVec3; 3]>> {
    let what = || path.display().to_string();
    let is_stl = path
        .extension()
        .is_some_and(|x| x.eq_ignore_ascii_case("stl"));
    if !is_stl {
        return Err(Error::Format {
            what: what(),
            message: "mesh format not supported: expected an STL file (.stl, binary or ASCII)"
                .into(),
        });
    }
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let bad = |message: String| Error::Format {
        what: what(),
        message,
    };
    let binary_count = (bytes.len() >= 84)
        .then(|| u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize)
        .filter(|&n| bytes.len() == 84 + 50 * n);
    let tris: Vec<[DVec3; 3]> = if let Some(n) = binary_count {
        let f = |o: usize| {
            f32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]) as f64
        };
        (0..n)
            .map(|t| {
                let o = 84 + 50 * t + 12;
                [0, 1, 2].map(|v| {
                    let o = o + 12 * v;
                    DVec3::new(f(o), f(o + 4), f(o + 8))
                })
            })
            .collect()
    } else {
        let text = std::str::from_utf8(&bytes)
            .ok()
            .filter(|t| t.trim_start().starts_with("solid"))
            .ok_or_else(|| {
                bad("not an STL file: neither binary (84-byte header and 50 bytes a triangle) nor ASCII (\"solid ...\")".into())
            })?;
        let mut words = text.split_whitespace();
        let mut vertices = Vec::new();
        while let Some(w) = words.next() {
            if w.eq_ignore_ascii_case("vertex") {
                let mut v = [0.0; 3];
                for x in &mut v {
                    *x = words
                        .next()
                        .and_then(|s| s.parse::<f64>().ok())
                        .ok_or_else(|| {
                            bad(format!("vertex {} is not three numbers", vertices.len()))
                        })?;
                }
                vertices.push(DVec3::from(v));
            }
        }
        if vertices.len() % 3 != 0 {
            return Err(bad(format!(
                "{} vertices is not a whole number of triangles",
                vertices.len()
            )));
        }
        vertices.chunks(3).map(|c| [c[0], c[1], c[2]]).collect()
    };
    if tris.is_empty() {
        return Err(bad("no triangles".into()));
    }
    if let Some(t) = tris.iter().position(|t| t.iter().any(|v| !v.is_finite())) {
        return Err(bad(format!(
            "triangle {t} has a coordinate that is not finite"
        )));
    }
    Ok(tris)
}

/// A triangle mesh; `closed` when every edge joins exactly two triangles,
/// which gives it an inside.
#[derive(Clone, Debug)]
pub(super) struct Mesh {
    tris: Vec<[DVec3; 3]>,
    closed: bool,
    pub(super) lo: DVec3,
    pub(super) hi: DVec3,
}

impl Mesh {
    pub(super) fn new(tris: Vec<[DVec3; 3]>) -> Mesh {
        let bits = |v: DVec3| [v.x.to_bits(), v.y.to_bits(), v.z.to_bits()];
        let mut edges: HashMap<([u64; 3], [u64; 3]), u32> = HashMap::new();
        for t in &tris {
            for k in 0..3 {
                let (a, b) = (bits(t[k]), bits(t[(k + 1) % 3]));
                *edges
                    .entry(if a < b { (a, b) } else { (b, a) })
                    .or_default() += 1;
            }
        }
        let closed = edges.values().all(|&n| n == 2);
        let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
        for v in tris.iter().flatten() {
            lo = lo.min(*v);
            hi = hi.max(*v);
        }
        Mesh {
            tris,
            closed,
            lo,
            hi,
        }
    }

    pub(super) fn area(&self) -> f64 {
        self.tris
            .iter()
            .map(|t| 0.5 * (t[1] - t[0]).cross(t[2] - t[0]).length())
            .sum()
    }

    pub(super) fn sdf(&self, p: DVec3) -> f64 {
        let d = self
            .tris
            .iter()
            .map(|t| (closest_on_triangle(p, t) - p).length_squared())
            .fold(f64::INFINITY, f64::min)
            .sqrt();
        if self.closed && self.inside(p) {
            -d
        } else {
            d
        }
    }

    /// Majority of three ray parities (a ray through an edge miscounts).
    fn inside(&self, p: DVec3) -> bool {
        let dirs = [
            DVec3::new(0.5773, 0.5774, 0.5775),
            DVec3::new(-0.6234, 0.2345, 0.7458),
            DVec3::new(0.1357, -0.8642, -0.4848),
        ];
        dirs.iter()
            .filter(|d| self.tris.iter().filter(|t| ray_hits(p, **d, t)).count() % 2 == 1)
            .count()
            >= 2
    }

    /// Each triangle split into m² with edges ≤ `delta`; their corners (any
    /// point of a triangle is within its longest edge of each corner).
    pub(super) fn surface_grid(&self, delta: f64, out: &mut Vec<DVec3>) {
        for [a, b, c] in &self.tris {
            let longest = (*b - *a)
                .length()
                .max((*c - *b).length())
                .max((*a - *c).length());
            let m = ((longest / delta).ceil() as usize).max(1);
            for i in 0..=m {
                for j in 0..=m - i {
                    let (u, v) = (i as f64 / m as f64, j as f64 / m as f64);
                    out.push(*a + u * (*b - *a) + v * (*c - *a));
                }
            }
        }
    }

    pub(super) fn random_point(&self, rng: &mut ChaCha8Rng, edge: bool) -> DVec3 {
        // Triangles by area (a linear scan: the meshes here are small).
        let areas: Vec<f64> = self
            .tris
            .iter()
            .map(|t| (t[1] - t[0]).cross(t[2] - t[0]).length())
            .collect();
        let mut x = rng.random_range(0.0..areas.iter().sum::<f64>().max(f64::MIN_POSITIVE));
        let t = areas
            .iter()
            .position(|&a| {
                x -= a;
                x < 0.0
            })
            .unwrap_or(self.tris.len() - 1);
        let [a, b, c] = self.tris[t];
        let (mut u, mut v): (f64, f64) = (rng.random(), rng.random());
        if edge {
            v = 0.0;
        } else if u + v > 1.0 {
            (u, v) = (1.0 - u, 1.0 - v);
        }
        a + u * (b - a) + v * (c - a)
    }
}

/// Möller–Trumbore: does the ray from `o` along `d` cross triangle `t`?
fn ray_hits(o: DVec3, d: DVec3, t: &[DVec3; 3]) -> bool {
    let (e1, e2) = (t[1] - t[0], t[2] - t[0]);
    let h = d.cross(e2);
    let det = e1.dot(h);
    if det.abs() < 1e-14 {
        return false;
    }
    let s = o - t[0];
    let u = s.dot(h) / det;
    if !(0.0..=1.0).contains(&u) {
        return false;
    }
    let q = s.cross(e1);
    let v = d.dot(q) / det;
    if v < 0.0 || u + v > 1.0 {
        return false;
    }
    e2.dot(q) / det > 0.0
}

/// The point of triangle `t` nearest `p` (Ericson, Real-Time Collision Detection §5.1.5).
fn closest_on_triangle(p: DVec3, t: &[DVec3; 3]) -> DVec3 {
    let [a, b, c] = *t;
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}
