//! The sphere model: the scene-collision spheres and the self-collision
//! spheres with the sphere pairs that are tested. Sphere files are cuRobo's
//! format (`collision_spheres: {link: [{center: [x, y, z], radius: r}, …]}`,
//! link frames, metres), so users' existing files load as they are.

use std::collections::BTreeMap;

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

/// Spheres per link, in file order.
pub type LinkSpheres = Vec<(String, Vec<([f64; 3], f64)>)>;

#[derive(serde::Deserialize)]
struct SphereYaml {
    center: [f64; 3],
    radius: f64,
}

/// Reads a cuRobo sphere file's text (`what` names it in errors).
pub fn parse_sphere_file(text: &str, what: &str) -> Result<LinkSpheres> {
    let format = |message: String| Error::Format {
        what: what.into(),
        message,
    };
    let doc: serde_yaml::Value = serde_yaml::from_str(text).map_err(|e| format(e.to_string()))?;
    let map = doc
        .get("collision_spheres")
        .ok_or_else(|| format("has no `collision_spheres` mapping".into()))?;
    link_spheres(map, what)
}

/// The `{link: [{center, radius}, …]}` mapping itself (inline in cuRobo configs).
/// Negative radii are cuRobo's placeholders for unused slots: dropped.
pub fn link_spheres(map: &serde_yaml::Value, what: &str) -> Result<LinkSpheres> {
    let format = |message: String| Error::Format {
        what: what.into(),
        message,
    };
    let map = map
        .as_mapping()
        .ok_or_else(|| format("`collision_spheres` is not a mapping of links".into()))?;
    let mut out = Vec::with_capacity(map.len());
    for (link, list) in map {
        let link = link
            .as_str()
            .ok_or_else(|| format(format!("link name {link:?} is not a string")))?;
        let list: Vec<SphereYaml> = serde_yaml::from_value(list.clone())
            .map_err(|e| format(format!("spheres of {link}: {e}")))?;
        let mut kept = Vec::with_capacity(list.len());
        for s in list {
            if s.radius < 0.0 {
                continue;
            }
            #[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN is refused too
            if !(s.radius > 0.0) || !s.center.iter().all(|c| c.is_finite()) {
                return Err(format(format!(
                    "sphere on {link} at {:?} has radius {}",
                    s.center, s.radius
                )));
            }
            kept.push((s.center, s.radius));
        }
        out.push((link.to_string(), kept));
    }
    Ok(out)
}

/// Writes spheres in cuRobo's format (what `parse_sphere_file` reads back).
pub fn to_curobo_yaml(spheres: &LinkSpheres) -> String {
    let mut out = String::from("collision_spheres:\n");
    for (link, list) in spheres {
        out.push_str(&format!("  {}:\n", yaml_key(link)));
        for (c, r) in list {
            let [x, y, z] = c.map(plain);
            out.push_str(&format!(
                "    - center: [{x}, {y}, {z}]\n      radius: {}\n",
                plain(*r)
            ));
        }
    }
    out
}

/// A number as YAML writes it back: shortest round-trip form, no `-0`.
fn plain(v: f64) -> f64 {
    if v == 0.0 {
        0.0
    } else {
        v
    }
}

/// A link name as a YAML key, quoted when it is not a plain scalar.
fn yaml_key(name: &str) -> String {
    let plain = !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.' | '/'))
        && !name.starts_with(['-', '.']);
    if plain {
        name.to_string()
    } else {
        // A JSON string is a YAML double-quoted scalar.
        serde_json::to_string(name).unwrap_or_else(|_| format!("{name:?}"))
    }
}

/// How the self-collision pairs are chosen (robot.toml's fields).
pub struct SelfCollisionRules<'a> {
    /// `None`: each link with its nearest ancestor that has self spheres.
    pub ignore: Option<&'a BTreeMap<String, Vec<String>>>,
    pub buffer: &'a BTreeMap<String, f64>,
}

#[derive(Clone, Debug)]
pub struct SphereModel {
    /// Every scene sphere (the Panda's 59), per link in file order.
    pub scene_all: Vec<Sphere>,
    /// The ones collision checks use (the base-link sphere excluded: 58).
    pub scene: Vec<Sphere>,
    /// Self-collision spheres (56), radii with their link's buffer.
    pub self_spheres: Vec<Sphere>,
    /// Index pairs (i < j) into `self_spheres` that are tested.
    pub self_pairs: Vec<(u32, u32)>,
}

impl SphereModel {
    pub fn new(
        scene: &LinkSpheres,
        self_spheres: &LinkSpheres,
        scene_exclude_links: &[String],
        rules: SelfCollisionRules,
        chain: &Chain,
    ) -> Result<Self> {
        let scene_all = place(scene, chain, &BTreeMap::new())?;
        let excluded: Vec<usize> = scene_exclude_links
            .iter()
            .map(|l| chain.frame(l))
            .collect::<Result<_>>()?;
        let scene = scene_all
            .iter()
            .filter(|s| !excluded.contains(&s.frame))
            .cloned()
            .collect();
        for link in rules.buffer.keys() {
            chain.frame(link)?;
        }
        let self_spheres = place(self_spheres, chain, rules.buffer)?;
        let ignored = ignored_links(&self_spheres, rules.ignore, chain)?;
        let mut self_pairs = Vec::new();
        for i in 0..self_spheres.len() {
            for j in i + 1..self_spheres.len() {
                let (a, b) = (self_spheres[i].frame, self_spheres[j].frame);
                if a != b && !ignored.contains(&(a.min(b), a.max(b))) {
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

fn place(
    spheres: &LinkSpheres,
    chain: &Chain,
    buffer: &BTreeMap<String, f64>,
) -> Result<Vec<Sphere>> {
    let mut out = Vec::new();
    for (link, list) in spheres {
        let frame = chain.frame(link)?;
        let extra = buffer.get(link).copied().unwrap_or(0.0);
        for &(c, r) in list {
            if r + extra <= 0.0 {
                return Err(Error::invalid(
                    "self_collision_buffer",
                    format!(
                        "{extra} m leaves a sphere of {link} with radius {}",
                        r + extra
                    ),
                ));
            }
            out.push(Sphere {
                frame,
                centre: DVec3::from(c),
                radius: r + extra,
            });
        }
    }
    Ok(out)
}

/// Frame pairs (low, high) that are never tested.
fn ignored_links(
    spheres: &[Sphere],
    ignore: Option<&BTreeMap<String, Vec<String>>>,
    chain: &Chain,
) -> Result<Vec<(usize, usize)>> {
    let mut pairs = Vec::new();
    match ignore {
        Some(map) => {
            for (a, list) in map {
                let a = chain.frame(a)?;
                for b in list {
                    let b = chain.frame(b)?;
                    pairs.push((a.min(b), a.max(b)));
                }
            }
        }
        None => {
            let has = |f: usize| spheres.iter().any(|s| s.frame == f);
            let parent_of = |f: usize| chain.joints.iter().find(|j| j.child == f).map(|j| j.parent);
            for f in (0..chain.frames.len()).filter(|&f| has(f)) {
                let mut up = parent_of(f);
                while let Some(p) = up {
                    if has(p) {
                        pairs.push((f.min(p), f.max(p)));
                        break;
                    }
                    up = parent_of(p);
                }
            }
        }
    }
    Ok(pairs)
}
