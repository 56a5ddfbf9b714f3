//! Problems in the official HDF5 layout (spec-world §5.3), so the paper's
//! published validation and test files evaluate directly.
//!
//! Obstacles: `cuboid_dims` / `cuboid_centers` / `cuboid_quaternions` [N, Mc, ·]
//! and `cylinder_radii` / `cylinder_heights` / `cylinder_centers` /
//! `cylinder_quaternions` [N, Mk, ·] (the cylinder keys may be absent), padded
//! with zero rows: zero-volume primitives are dropped, an all-zero quaternion
//! is the identity. Start and target: `satisfiable_problems` [N, 2, 7] (the
//! for-inference files) or an expert trajectory key — `global_solutions`
//! [N, L, 7] with `global_solutions_lengths` [N], or `hybrid_solutions` (MπNets,
//! fixed length) — row 0 the start, the last valid row the target
//! configuration, whose `right_gripper` pose is the target. `env_type` [N]
//! (1 tabletop, 2 cubby) is read when present.

use hdf5_reader::Hdf5File;

use crate::error::{Error, Result};
use crate::robot::Robot;
use crate::scene::env::EnvKind;
use crate::scene::{Cuboid, Cylinder, Obstacles, Problem};

fn bad(message: String) -> Error {
    Error::Format {
        what: "official HDF5 problems".into(),
        message,
    }
}

/// A dataset by name as f64 with its shape (f32, f64 and integer files alike).
fn read(file: &Hdf5File, key: &str) -> Result<(Vec<usize>, Vec<f64>)> {
    use hdf5_reader::Datatype as D;
    let ds = file
        .dataset(key)
        .map_err(|e| bad(format!("missing dataset {key:?} ({e})")))?;
    let shape: Vec<usize> = ds.shape().iter().map(|&d| d as usize).collect();
    let fail = |e: hdf5_reader::error::Error| bad(format!("reading {key:?}: {e}"));
    let values: Vec<f64> = match ds.dtype() {
        D::FloatingPoint { size: 4, .. } => ds
            .read_array::<f32>()
            .map_err(fail)?
            .iter()
            .map(|&v| v as f64)
            .collect(),
        D::FloatingPoint { size: 8, .. } => ds
            .read_array::<f64>()
            .map_err(fail)?
            .iter()
            .copied()
            .collect(),
        D::FixedPoint {
            size: 8,
            signed: true,
            ..
        } => ds
            .read_array::<i64>()
            .map_err(fail)?
            .iter()
            .map(|&v| v as f64)
            .collect(),
        D::FixedPoint {
            size: 4,
            signed: true,
            ..
        } => ds
            .read_array::<i32>()
            .map_err(fail)?
            .iter()
            .map(|&v| v as f64)
            .collect(),
        D::FixedPoint {
            size: 8,
            signed: false,
            ..
        } => ds
            .read_array::<u64>()
            .map_err(fail)?
            .iter()
            .map(|&v| v as f64)
            .collect(),
        D::FixedPoint { size: 1, .. } => ds
            .read_array::<u8>()
            .map_err(fail)?
            .iter()
            .map(|&v| v as f64)
            .collect(),
        other => {
            return Err(bad(format!(
                "dataset {key:?} has type {other:?}; expected numbers"
            )))
        }
    };
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(bad(format!(
            "dataset {key:?} holds a non-finite value at element {i}"
        )));
    }
    Ok((shape, values))
}

fn has(file: &Hdf5File, key: &str) -> bool {
    file.dataset(key).is_ok()
}

/// Checks `shape` is [n, any, width] (or [n] for width 0) and returns the middle size.
fn expect(key: &str, shape: &[usize], n: usize, width: Option<usize>) -> Result<usize> {
    let ok = match width {
        Some(w) => shape.len() == 3 && shape[0] == n && shape[2] == w,
        None => shape.len() == 1 && shape[0] == n,
    };
    if !ok {
        let want = match width {
            Some(w) => format!("[{n}, M, {w}]"),
            None => format!("[{n}]"),
        };
        return Err(bad(format!(
            "dataset {key:?} has shape {shape:?}; expected {want}"
        )));
    }
    Ok(shape.get(1).copied().unwrap_or(0))
}

fn quaternion(q: &[f64]) -> [f64; 4] {
    if q.iter().all(|&v| v == 0.0) {
        [1.0, 0.0, 0.0, 0.0]
    } else {
        [q[0], q[1], q[2], q[3]]
    }
}

/// Every problem of an official file, in file order.
pub fn problems(bytes: &[u8], robot: &Robot) -> Result<Vec<Problem>> {
    Ok(read_file(bytes, robot)?.problems)
}

/// An official file's problems and, per problem, its valid rows of the
/// start/target key (an expert trajectory, or start and goal).
pub struct OfficialData {
    pub problems: Vec<Problem>,
    /// The key the rows came from.
    pub key: &'static str,
    pub rows: Vec<Vec<Vec<f64>>>,
}

/// Reads an official file.
pub fn read_file(bytes: &[u8], robot: &Robot) -> Result<OfficialData> {
    let file = Hdf5File::from_bytes(bytes).map_err(|e| bad(format!("not an HDF5 file ({e})")))?;
    let (cshape, centres) = read(&file, "cuboid_centers")?;
    let n = *cshape
        .first()
        .ok_or_else(|| bad("cuboid_centers is a scalar".into()))?;
    let mc = expect("cuboid_centers", &cshape, n, Some(3))?;
    let (s, dims) = read(&file, "cuboid_dims")?;
    expect("cuboid_dims", &s, n, Some(3)).and_then(|m| same("cuboid_dims", m, mc))?;
    let (s, cquat) = read(&file, "cuboid_quaternions")?;
    expect("cuboid_quaternions", &s, n, Some(4)).and_then(|m| same("cuboid_quaternions", m, mc))?;

    let cylinders = if has(&file, "cylinder_centers") {
        let (s, centres) = read(&file, "cylinder_centers")?;
        let mk = expect("cylinder_centers", &s, n, Some(3))?;
        let (s, radii) = read(&file, "cylinder_radii")?;
        expect("cylinder_radii", &s, n, Some(1)).and_then(|m| same("cylinder_radii", m, mk))?;
        let (s, heights) = read(&file, "cylinder_heights")?;
        expect("cylinder_heights", &s, n, Some(1)).and_then(|m| same("cylinder_heights", m, mk))?;
        let (s, quats) = read(&file, "cylinder_quaternions")?;
        expect("cylinder_quaternions", &s, n, Some(4))
            .and_then(|m| same("cylinder_quaternions", m, mk))?;
        Some((mk, centres, radii, heights, quats))
    } else {
        None
    };

    let (key, rows) = valid_rows(&file, n, robot.dof())?;
    let env = if has(&file, "env_type") {
        let (s, v) = read(&file, "env_type")?;
        expect("env_type", &s, n, None)?;
        Some(v)
    } else {
        None
    };

    let problems = (0..n)
        .map(|i| {
            let mut obstacles = Obstacles::default();
            for m in 0..mc {
                let at = |v: &[f64], w: usize| v[(i * mc + m) * w..(i * mc + m + 1) * w].to_vec();
                let d = at(&dims, 3);
                if d.iter().any(|&x| x.abs() < 1e-7) {
                    continue;
                }
                let c = at(&centres, 3);
                obstacles.cuboids.push(Cuboid {
                    centre: [c[0], c[1], c[2]],
                    dims: [d[0], d[1], d[2]],
                    quaternion: quaternion(&at(&cquat, 4)),
                });
            }
            if let Some((mk, centres, radii, heights, quats)) = &cylinders {
                for m in 0..*mk {
                    let k = i * mk + m;
                    let (r, h) = (radii[k], heights[k]);
                    if r.abs() < 1e-7 || h.abs() < 1e-7 {
                        continue;
                    }
                    let c = &centres[k * 3..k * 3 + 3];
                    obstacles.cylinders.push(Cylinder {
                        centre: [c[0], c[1], c[2]],
                        radius: r,
                        height: h,
                        quaternion: quaternion(&quats[k * 4..k * 4 + 4]),
                    });
                }
            }
            obstacles
                .validate()
                .map_err(|e| bad(format!("problem {i}: {e}")))?;
            let (start, goal) = (&rows[i][0], rows[i].last().expect("at least 2 rows"));
            let target = robot.target_pose(goal)?;
            let mut p = Problem::new(obstacles, start.clone(), target, Some(goal.clone()));
            p.index = Some(i as u64);
            p.env = match env.as_ref().map(|v| v[i] as i64) {
                Some(1) => Some(EnvKind::Tabletop),
                Some(2) => Some(EnvKind::Cubby),
                _ => None,
            };
            Ok(p)
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(OfficialData {
        problems,
        key,
        rows,
    })
}

fn same(key: &str, m: usize, expected: usize) -> Result<()> {
    if m == expected {
        Ok(())
    } else {
        Err(bad(format!(
            "dataset {key:?} holds {m} primitives per problem; the centres hold {expected}"
        )))
    }
}

/// Rows per problem, each a configuration.
type Rows = Vec<Vec<Vec<f64>>>;

/// The valid rows of every problem (row 0 the start, the last the target
/// configuration) and the key they came from.
fn valid_rows(file: &Hdf5File, n: usize, dof: usize) -> Result<(&'static str, Rows)> {
    let key = ["satisfiable_problems", "global_solutions", "hybrid_solutions"]
        .into_iter()
        .find(|k| has(file, k))
        .ok_or_else(|| {
            bad("missing dataset \"satisfiable_problems\" (or an expert trajectory: \"global_solutions\", \"hybrid_solutions\")".into())
        })?;
    let (s, rows) = read(file, key)?;
    let len = expect(key, &s, n, Some(dof))?;
    if len < 2 {
        return Err(bad(format!(
            "dataset {key:?} has {len} rows per problem; at least 2 are needed"
        )));
    }
    let lengths_key = format!("{key}_lengths");
    let lengths: Vec<usize> = if key != "satisfiable_problems" && has(file, &lengths_key) {
        let (s, v) = read(file, &lengths_key)?;
        expect(&lengths_key, &s, n, None)?;
        v.iter()
            .enumerate()
            .map(|(i, &l)| {
                if l >= 1.0 && l as usize <= len {
                    Ok(l as usize)
                } else {
                    Err(bad(format!(
                        "{lengths_key}[{i}] is {l}; rows are 1 to {len}"
                    )))
                }
            })
            .collect::<Result<_>>()?
    } else {
        vec![len; n]
    };
    let row = |i: usize, t: usize| rows[(i * len + t) * dof..(i * len + t + 1) * dof].to_vec();
    Ok((
        key,
        (0..n)
            .map(|i| (0..lengths[i].max(2)).map(|t| row(i, t)).collect())
            .collect(),
    ))
}
