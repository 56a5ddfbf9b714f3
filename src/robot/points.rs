//! Point sets on the robot's surface, each point with the link it belongs to:
//! the 2048-point model input set, the 1024-point loss source set (the losses
//! drop its base-link points) and the 128-point gripper set.
//!
//! We ship no meshes, so our own sets are sampled uniformly on the outer
//! surface of each link's sphere union (the scene-collision spheres), with the
//! official per-link counts. `tools/import_robofin_points.py` writes the
//! official robofin points in the same file layout, for official checkpoints.
//! Points are stored in *link* frames (robofin's right-finger points are in its
//! visual frame, rotated by Rz(π); the importer undoes that).

use std::collections::HashMap;

use glam::DVec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::{Error, Result};
use crate::robot::chain::Chain;
use crate::robot::spheres::Sphere;

/// One point set: local positions and, per point, an index into `links`.
#[derive(Clone, Debug, PartialEq)]
pub struct PointSet {
    pub points: Vec<[f32; 3]>,
    /// Index into `links` for each point (robofin's per-point label).
    pub link_of: Vec<u32>,
    /// Link names in label order.
    pub links: Vec<String>,
}

impl PointSet {
    pub fn len(&self) -> usize {
        self.points.len()
    }
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
    /// Chain frame index of every point.
    pub fn frames(&self, chain: &Chain) -> Result<Vec<u32>> {
        let by_label: Vec<u32> = self
            .links
            .iter()
            .map(|l| chain.frame(l).map(|f| f as u32))
            .collect::<Result<_>>()?;
        Ok(self.link_of.iter().map(|&l| by_label[l as usize]).collect())
    }
    /// Every `step`-th point (0, step, 2·step, …): a smaller set with the same
    /// per-link proportions when the points are grouped by link.
    pub fn every(&self, step: usize) -> PointSet {
        let keep: Vec<usize> = (0..self.len()).step_by(step.max(1)).collect();
        PointSet {
            points: keep.iter().map(|&i| self.points[i]).collect(),
            link_of: keep.iter().map(|&i| self.link_of[i]).collect(),
            links: self.links.clone(),
        }
    }
    /// The set without the points of `link` (labels keep their meaning).
    pub fn without_link(&self, link: &str) -> PointSet {
        let drop = self.links.iter().position(|l| l == link).map(|i| i as u32);
        let keep: Vec<usize> = (0..self.len())
            .filter(|&i| Some(self.link_of[i]) != drop)
            .collect();
        PointSet {
            points: keep.iter().map(|&i| self.points[i]).collect(),
            link_of: keep.iter().map(|&i| self.link_of[i]).collect(),
            links: self.links.clone(),
        }
    }
}

/// The three sets a robot carries.
#[derive(Clone, Debug, PartialEq)]
pub struct PointSets {
    pub robot: PointSet,
    pub loss_source: PointSet,
    pub gripper: PointSet,
    /// Where the points came from (our sampler and its seed, or robofin).
    pub source: String,
}

const SET_NAMES: [&str; 3] = ["robot", "loss_source", "gripper"];

/// `count` points uniform on the outer surface of the union of `spheres`.
fn sample_union(spheres: &[&Sphere], count: usize, rng: &mut ChaCha8Rng) -> Vec<[f32; 3]> {
    let area: Vec<f64> = spheres.iter().map(|s| s.radius * s.radius).collect();
    let total: f64 = area.iter().sum();
    let mut out = Vec::with_capacity(count);
    let mut tries = 0usize;
    while out.len() < count {
        tries += 1;
        let mut pick = rng.random::<f64>() * total;
        let mut k = 0;
        while k + 1 < spheres.len() && pick >= area[k] {
            pick -= area[k];
            k += 1;
        }
        // Uniform direction: normalised Gaussian triple.
        let d = loop {
            let v = DVec3::new(gauss(rng), gauss(rng), gauss(rng));
            if v.length_squared() > 1e-12 {
                break v.normalize();
            }
        };
        let p = spheres[k].centre + d * spheres[k].radius;
        // Keep only points on the outer surface (inside no other sphere), unless
        // the union hides everything (then any surface point will do).
        let hidden = spheres
            .iter()
            .enumerate()
            .any(|(j, s)| j != k && (p - s.centre).length() < s.radius - 1e-9);
        if hidden && tries < 1000 * count {
            continue;
        }
        out.push([p.x as f32, p.y as f32, p.z as f32]);
    }
    out
}

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    // Box–Muller; rand's distributions crate is not a dependency.
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Samples a set with `counts` points per link (in that order) on the sphere model.
pub fn sample_set(
    spheres: &[Sphere],
    chain: &Chain,
    counts: &[(String, usize)],
    seed: u64,
) -> Result<PointSet> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut set = PointSet {
        points: vec![],
        link_of: vec![],
        links: vec![],
    };
    for (label, (link, count)) in counts.iter().enumerate() {
        let frame = chain.frame(link)?;
        let own: Vec<&Sphere> = spheres.iter().filter(|s| s.frame == frame).collect();
        if own.is_empty() {
            return Err(Error::invalid(
                "point counts",
                format!("link {link} has no spheres to sample"),
            ));
        }
        set.points.extend(sample_union(&own, *count, &mut rng));
        set.link_of
            .extend(std::iter::repeat_n(label as u32, *count));
        set.links.push(link.clone());
    }
    Ok(set)
}

impl PointSets {
    /// Serialises to safetensors: `<set>.points` f32 [n, 3], `<set>.link` u32 [n],
    /// metadata `<set>.links` (JSON list) and `source`.
    pub fn to_safetensors(&self) -> Result<Vec<u8>> {
        use safetensors::tensor::{Dtype, TensorView};
        let sets = [&self.robot, &self.loss_source, &self.gripper];
        let bytes: Vec<(Vec<u8>, Vec<u8>)> = sets
            .iter()
            .map(|s| {
                (
                    bytemuck::cast_slice(&s.points).to_vec(),
                    bytemuck::cast_slice(&s.link_of).to_vec(),
                )
            })
            .collect();
        let mut views = Vec::new();
        let mut meta = HashMap::new();
        for (i, s) in sets.iter().enumerate() {
            let fail = |e: safetensors::SafeTensorError| Error::Format {
                what: "point sets".into(),
                message: e.to_string(),
            };
            views.push((
                format!("{}.points", SET_NAMES[i]),
                TensorView::new(Dtype::F32, vec![s.len(), 3], &bytes[i].0).map_err(fail)?,
            ));
            views.push((
                format!("{}.link", SET_NAMES[i]),
                TensorView::new(Dtype::U32, vec![s.len()], &bytes[i].1).map_err(fail)?,
            ));
            meta.insert(
                format!("{}.links", SET_NAMES[i]),
                serde_json::to_string(&s.links).expect("names serialise"),
            );
        }
        meta.insert("source".into(), self.source.clone());
        safetensors::serialize(views, Some(meta)).map_err(|e| Error::Format {
            what: "point sets".into(),
            message: e.to_string(),
        })
    }

    pub fn from_safetensors(bytes: &[u8]) -> Result<Self> {
        let fail = |m: String| Error::Format {
            what: "point sets (safetensors)".into(),
            message: m,
        };
        let (_, header) = crate::tensor_file::read_metadata(bytes).map_err(fail)?;
        let meta = header.metadata().clone().unwrap_or_default();
        let st = crate::tensor_file::deserialize(bytes).map_err(fail)?;
        let mut sets = Vec::new();
        for name in SET_NAMES {
            let points = st
                .tensor(&format!("{name}.points"))
                .map_err(|e| fail(format!("{name}.points: {e}")))?;
            let link = st
                .tensor(&format!("{name}.link"))
                .map_err(|e| fail(format!("{name}.link: {e}")))?;
            if points.dtype() != safetensors::Dtype::F32
                || points.shape().len() != 2
                || points.shape()[1] != 3
            {
                return Err(fail(format!(
                    "{name}.points must be f32 [n, 3], is {:?} {:?}",
                    points.dtype(),
                    points.shape()
                )));
            }
            let n = points.shape()[0];
            if link.dtype() != safetensors::Dtype::U32 || link.shape() != [n] {
                return Err(fail(format!(
                    "{name}.link must be u32 [{n}], is {:?} {:?}",
                    link.dtype(),
                    link.shape()
                )));
            }
            let links: Vec<String> = meta
                .get(&format!("{name}.links"))
                .ok_or_else(|| fail(format!("metadata {name}.links missing")))
                .and_then(|t| {
                    serde_json::from_str(t).map_err(|e| fail(format!("metadata {name}.links: {e}")))
                })?;
            let link_of: Vec<u32> = bytemuck::pod_collect_to_vec(link.data());
            if let Some(bad) = link_of.iter().find(|&&l| l as usize >= links.len()) {
                return Err(fail(format!(
                    "{name}.link holds {bad}, but only {} links are named",
                    links.len()
                )));
            }
            let flat: Vec<f32> = bytemuck::pod_collect_to_vec(points.data());
            sets.push(PointSet {
                points: flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
                link_of,
                links,
            });
        }
        let gripper = sets.pop().expect("three sets");
        let loss_source = sets.pop().expect("three sets");
        let robot = sets.pop().expect("three sets");
        Ok(PointSets {
            robot,
            loss_source,
            gripper,
            source: meta.get("source").cloned().unwrap_or_default(),
        })
    }
}
