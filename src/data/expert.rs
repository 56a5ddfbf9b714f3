//! Expert data in the official HDF5 layout (spec-world §5.3), written with
//! the pure-Rust `hdf5-writer` (no libhdf5) and read back through the same
//! reader as the official files (`data::official`):
//!
//! | key | shape | dtype |
//! |---|---|---|
//! | `global_solutions` | [N, 60, 7] | f32, rows past the length repeat the last ("edge"); attribute `well_indexed` = True |
//! | `global_solutions_lengths` | [N] | i64 |
//! | `global_solutions_index` | [S, 2] | i64, (problem, t) for every valid state |
//! | `env_type` | [N] | i64, 1 tabletop, 2 cubby |
//! | `cuboid_dims` / `_centers` / `_quaternions` | [N, Mc, 3 / 3 / 4] | f32, zero rows pad |
//! | `cylinder_radii` / `_heights` / `_centers` / `_quaternions` | [N, Mk, 1 / 1 / 3 / 4] | f32 |
//!
//! Mc / Mk are the largest counts in the file, at least 1 (a zero-width
//! dimension gains nothing and some readers reject it): a cubby file has one
//! all-zero cylinder row per problem, which every reader drops.

use std::path::Path;

use hdf5_writer::{AttributeBuilder, DatasetBuilder, Datatype, EnumMember, Hdf5Builder};

use crate::error::{Error, Result};
use crate::robot::Robot;
use crate::scene::env::EnvKind;
use crate::scene::Obstacles;

/// The stored trajectory width (samples); shorter ones are edge-padded.
pub const SEQUENCE_LENGTH: usize = 60;

/// Problems with their expert trajectories (row 0 the start, the last row the goal).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ExpertSet {
    pub trajectories: Vec<Vec<Vec<f64>>>,
    pub obstacles: Vec<Obstacles>,
    pub env: Vec<Option<EnvKind>>,
}

fn bad(what: &str, message: String) -> Error {
    Error::Format {
        what: what.into(),
        message,
    }
}

fn env_code(e: Option<EnvKind>) -> i64 {
    match e {
        Some(EnvKind::Tabletop) => 1,
        Some(EnvKind::Cubby) => 2,
        None => 0,
    }
}

/// h5py's boolean: an enum over int8 with FALSE = 0 and TRUE = 1.
fn bool_attribute(name: &str, value: bool) -> AttributeBuilder {
    let base = Datatype::FixedPoint {
        size: 1,
        signed: true,
        byte_order: hdf5_writer::ByteOrder::LittleEndian,
    };
    let members = [("FALSE", 0u8), ("TRUE", 1u8)]
        .map(|(n, v)| EnumMember {
            name: n.into(),
            value: vec![v],
        })
        .to_vec();
    AttributeBuilder::new(
        name,
        Datatype::Enum {
            base: Box::new(base),
            members,
        },
        Vec::<u64>::new(),
        vec![value as u8],
    )
}

impl ExpertSet {
    pub fn len(&self) -> usize {
        self.trajectories.len()
    }
    pub fn is_empty(&self) -> bool {
        self.trajectories.is_empty()
    }

    pub fn extend(&mut self, other: ExpertSet) {
        self.trajectories.extend(other.trajectories);
        self.obstacles.extend(other.obstacles);
        self.env.extend(other.env);
    }

    /// The problems at `indices`, in that order.
    pub fn select(&self, indices: &[usize]) -> ExpertSet {
        ExpertSet {
            trajectories: indices
                .iter()
                .map(|&i| self.trajectories[i].clone())
                .collect(),
            obstacles: indices.iter().map(|&i| self.obstacles[i].clone()).collect(),
            env: indices.iter().map(|&i| self.env[i]).collect(),
        }
    }

    fn check(&self) -> Result<usize> {
        let n = self.trajectories.len();
        if self.obstacles.len() != n || self.env.len() != n {
            return Err(Error::invalid(
                "expert set",
                format!(
                    "{n} trajectories but {} scenes and {} environment types",
                    self.obstacles.len(),
                    self.env.len()
                ),
            ));
        }
        let dof = self
            .trajectories
            .first()
            .and_then(|t| t.first())
            .map_or(7, Vec::len);
        for (i, t) in self.trajectories.iter().enumerate() {
            if t.is_empty() || t.len() > SEQUENCE_LENGTH || t.iter().any(|q| q.len() != dof) {
                return Err(Error::invalid(
                    "expert set",
                    format!(
                        "trajectory {i} has {} rows (1 to {SEQUENCE_LENGTH} of {dof} joints expected)",
                        t.len()
                    ),
                ));
            }
        }
        Ok(dof)
    }

    /// The file's bytes.
    pub fn encode(&self) -> Result<Vec<u8>> {
        let dof = self.check()?;
        let n = self.len();
        let (l, nu) = (SEQUENCE_LENGTH, n as u64);
        let mut solutions = Vec::with_capacity(n * l * dof);
        let (mut lengths, mut index) = (Vec::with_capacity(n), Vec::new());
        for (i, t) in self.trajectories.iter().enumerate() {
            for k in 0..l {
                solutions.extend(t[k.min(t.len() - 1)].iter().map(|&v| v as f32));
            }
            lengths.push(t.len() as i64);
            for k in 0..t.len() {
                index.extend([i as i64, k as i64]);
            }
        }
        let mc = self
            .obstacles
            .iter()
            .map(|o| o.cuboids.len())
            .max()
            .unwrap_or(0)
            .max(1);
        let mk = self
            .obstacles
            .iter()
            .map(|o| o.cylinders.len())
            .max()
            .unwrap_or(0)
            .max(1);
        let (mut cd, mut cc, mut cq) = (
            vec![0f32; n * mc * 3],
            vec![0f32; n * mc * 3],
            vec![0f32; n * mc * 4],
        );
        let (mut kr, mut kh) = (vec![0f32; n * mk], vec![0f32; n * mk]);
        let (mut kc, mut kq) = (vec![0f32; n * mk * 3], vec![0f32; n * mk * 4]);
        let put = |dst: &mut [f32], at: usize, src: &[f64]| {
            for (d, s) in dst[at..at + src.len()].iter_mut().zip(src) {
                *d = *s as f32;
            }
        };
        for (i, o) in self.obstacles.iter().enumerate() {
            for (m, c) in o.cuboids.iter().enumerate() {
                let k = i * mc + m;
                put(&mut cd, k * 3, &c.dims);
                put(&mut cc, k * 3, &c.centre);
                put(&mut cq, k * 4, &c.quaternion);
            }
            for (m, c) in o.cylinders.iter().enumerate() {
                let k = i * mk + m;
                kr[k] = c.radius as f32;
                kh[k] = c.height as f32;
                put(&mut kc, k * 3, &c.centre);
                put(&mut kq, k * 4, &c.quaternion);
            }
        }
        let env: Vec<i64> = self.env.iter().map(|&e| env_code(e)).collect();
        let fail = |e: hdf5_writer::Error| bad("HDF5 encoding", e.to_string());
        let (mcu, mku) = (mc as u64, mk as u64);
        let f = |name: &str, shape: Vec<u64>, v: &[f32]| DatasetBuilder::typed_data(name, shape, v);
        let builder = Hdf5Builder::new()
            .dataset(
                f(
                    "global_solutions",
                    vec![nu, l as u64, dof as u64],
                    &solutions,
                )
                .map_err(fail)?
                .attribute(bool_attribute("well_indexed", true)),
            )
            .dataset(
                DatasetBuilder::typed_data("global_solutions_lengths", vec![nu], &lengths)
                    .map_err(fail)?,
            )
            .dataset(
                DatasetBuilder::typed_data(
                    "global_solutions_index",
                    vec![index.len() as u64 / 2, 2],
                    &index,
                )
                .map_err(fail)?,
            )
            .dataset(DatasetBuilder::typed_data("env_type", vec![nu], &env).map_err(fail)?)
            .dataset(f("cuboid_dims", vec![nu, mcu, 3], &cd).map_err(fail)?)
            .dataset(f("cuboid_centers", vec![nu, mcu, 3], &cc).map_err(fail)?)
            .dataset(f("cuboid_quaternions", vec![nu, mcu, 4], &cq).map_err(fail)?)
            .dataset(f("cylinder_radii", vec![nu, mku, 1], &kr).map_err(fail)?)
            .dataset(f("cylinder_heights", vec![nu, mku, 1], &kh).map_err(fail)?)
            .dataset(f("cylinder_centers", vec![nu, mku, 3], &kc).map_err(fail)?)
            .dataset(f("cylinder_quaternions", vec![nu, mku, 4], &kq).map_err(fail)?);
        builder
            .into_plan()
            .and_then(|p| p.encode(hdf5_writer::WriteOptions::default()))
            .map_err(fail)
    }

    /// Writes the file whole or not at all.
    pub fn write(&self, path: &Path) -> Result<()> {
        crate::fsutil::write_atomic(path, &self.encode()?)
    }

    /// Reads a file in the official layout (ours or the released data).
    pub fn read(path: &Path, robot: &Robot) -> Result<ExpertSet> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let data = crate::data::official::read_file(&bytes, robot).map_err(|e| match e {
            Error::Format { message, .. } => bad(&path.display().to_string(), message),
            other => other,
        })?;
        if data.key != "global_solutions" {
            return Err(bad(
                &path.display().to_string(),
                format!(
                    "holds {:?}, not expert trajectories (\"global_solutions\")",
                    data.key
                ),
            ));
        }
        Ok(ExpertSet {
            env: data.problems.iter().map(|p| p.env).collect(),
            obstacles: data.problems.into_iter().map(|p| p.obstacles).collect(),
            trajectories: data.rows,
        })
    }
}
