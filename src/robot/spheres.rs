//! The sphere model (assets/panda/spheres.json): the scene-collision spheres
//! and the self-collision spheres with the link pairs that are tested.

use glam::DVec3;

use crate::error::{Error, Result};
use crate::robot::chain::Chain;

#[derive(Clone, Debug, PartialEq)]
pub struct Sphere {
    /// Frame index in the chain.
    pub frame: usize,
    /// Centre in that frame.
    pub centre: DVec3,
    pub radius: f64,
}

#[derive(serde::Deserialize)]
struct SphereEntry {
    link: String,
    radius: f64,
    centre: [f64; 3],
}

#[derive(serde::Deserialize)]
struct SphereFile {
    scene_exclude_links: Vec<String>,
    self_link_order: Vec<String>,
    self_min_link_gap: usize,
    scene: Vec<SphereEntry>,
    #[serde(rename = "self")]
    self_spheres: Vec<SphereEntry>,
}

#[derive(Clone, Debug)]
pub struct SphereModel {
    /// Every scene sphere (the Panda's 59), per link in chain order.
    pub scene_all: Vec<Sphere>,
    /// The ones collision checks use (the base-link sphere excluded: 58).
    pub scene: Vec<Sphere>,
    /// Self-collision spheres (56).
    pub self_spheres: Vec<Sphere>,
    /// Index pairs (i < j) into `self_spheres` that are tested.
    pub self_pairs: Vec<(u32, u32)>,
}

impl SphereModel {
    pub fn from_json(text: &str, chain: &Chain) -> Result<Self> {
        let file: SphereFile = serde_json::from_str(text).map_err(|e| Error::Format {
            what: "spheres.json".into(),
            message: e.to_string(),
        })?;
        let convert = |entries: &[SphereEntry]| -> Result<Vec<Sphere>> {
            entries
                .iter()
                .map(|e| {
                    // Negated so that a NaN radius is refused too.
                    #[allow(clippy::neg_cmp_op_on_partial_ord)]
                    if !(e.radius > 0.0) {
                        return Err(Error::Format {
                            what: "spheres.json".into(),
                            message: format!("sphere on {} has radius {}", e.link, e.radius),
                        });
                    }
                    Ok(Sphere {
                        frame: chain.frame(&e.link)?,
                        centre: DVec3::from(e.centre),
                        radius: e.radius,
                    })
                })
                .collect()
        };
        let scene_all = convert(&file.scene)?;
        let excluded: Vec<usize> = file
            .scene_exclude_links
            .iter()
            .map(|l| chain.frame(l))
            .collect::<Result<_>>()?;
        let scene = scene_all
            .iter()
            .filter(|s| !excluded.contains(&s.frame))
            .cloned()
            .collect();
        let self_spheres = convert(&file.self_spheres)?;
        let order: Vec<usize> = file
            .self_link_order
            .iter()
            .map(|l| chain.frame(l))
            .collect::<Result<_>>()?;
        let link_id = |s: &Sphere| -> Result<usize> {
            order
                .iter()
                .position(|&f| f == s.frame)
                .ok_or_else(|| Error::Format {
                    what: "spheres.json".into(),
                    message: format!(
                        "self sphere on {} is missing from self_link_order",
                        chain.frames[s.frame]
                    ),
                })
        };
        let ids: Vec<usize> = self_spheres.iter().map(link_id).collect::<Result<_>>()?;
        let mut self_pairs = Vec::new();
        for i in 0..self_spheres.len() {
            for j in i + 1..self_spheres.len() {
                if ids[i].abs_diff(ids[j]) >= file.self_min_link_gap {
                    self_pairs.push((i as u32, j as u32));
                }
            }
        }
        Ok(SphereModel {
            scene_all,
            scene,
            self_spheres,
            self_pairs,
        })
    }
}
