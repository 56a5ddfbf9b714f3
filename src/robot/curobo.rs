//! cuRobo robot configs (`robot_cfg: kinematics: …`) as users already have
//! them, read into our `robot.toml` form. Paths in them are relative to
//! cuRobo's content folders (`configs/robot/` for sphere files, `assets/` for
//! URDFs); both that layout and paths relative to the YAML file are tried.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde_yaml::Value;

use crate::error::{Error, Result};
use crate::robot::config::RobotConfig;
use crate::robot::files::{read_text, RobotFiles};
use crate::robot::spheres::{link_spheres, parse_sphere_file, to_curobo_yaml, LinkSpheres};

pub fn files_from_curobo(path: &Path) -> Result<RobotFiles> {
    let what = path.display().to_string();
    let format = |message: String| Error::Format {
        what: what.clone(),
        message,
    };
    let doc: Value = serde_yaml::from_str(&read_text(path)?).map_err(|e| format(e.to_string()))?;
    let k = doc
        .get("robot_cfg")
        .and_then(|r| r.get("kinematics"))
        .or_else(|| doc.get("kinematics"))
        .ok_or_else(|| format("has no robot_cfg.kinematics section".into()))?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let string = |key: &str| -> Result<String> {
        k.get(key)
            .and_then(Value::as_str)
            .map(str::to_string)
            .ok_or_else(|| format(format!("kinematics.{key} is missing or not a string")))
    };

    let urdf_path = resolve(dir, &string("urdf_path")?, &["../../assets", "../assets"])?;
    let mut spheres: LinkSpheres = match k.get("collision_spheres") {
        Some(Value::String(file)) => {
            let file = resolve(dir, file, &[])?;
            parse_sphere_file(&read_text(&file)?, &file.display().to_string())?
        }
        Some(map @ Value::Mapping(_)) => link_spheres(map, &what)?,
        _ => return Err(format("kinematics.collision_spheres is missing".into())),
    };
    if let Some(names) = k.get("collision_link_names") {
        let names: Vec<String> = typed(&what, "collision_link_names", names)?;
        spheres.retain(|(link, _)| names.contains(link));
    }
    // cuRobo's collision_sphere_buffer inflates the scene spheres: one number, or per link.
    match k.get("collision_sphere_buffer") {
        None | Some(Value::Null) => {}
        Some(Value::Number(n)) => {
            let b = n.as_f64().unwrap_or(0.0);
            inflate(&mut spheres, |_| b);
        }
        Some(v) => {
            let per_link: BTreeMap<String, f64> = typed(&what, "collision_sphere_buffer", v)?;
            inflate(&mut spheres, |l| per_link.get(l).copied().unwrap_or(0.0));
        }
    }
    let map_of =
        |key: &str| -> Result<Option<Value>> { Ok(k.get(key).filter(|v| !v.is_null()).cloned()) };
    let lock_joints: BTreeMap<String, f64> = match map_of("lock_joints")? {
        Some(v) => typed(&what, "lock_joints", &v)?,
        None => BTreeMap::new(),
    };
    let cspace = k.get("cspace");
    let joint_names: Option<Vec<String>> = match cspace.and_then(|c| c.get("joint_names")) {
        Some(v) => Some(typed(&what, "cspace.joint_names", v)?),
        None => None,
    };
    let retract: Option<Vec<f64>> = match cspace.and_then(|c| c.get("retract_config")) {
        Some(v) => Some(typed(&what, "cspace.retract_config", v)?),
        None => None,
    };
    // cuRobo lists the locked joints in cspace too; ours are the actuated ones only.
    let (joints, neutral) = match joint_names {
        None => (None, None),
        Some(names) => {
            if let Some(r) = &retract {
                if r.len() != names.len() {
                    return Err(Error::shape(
                        format!("{what}: cspace.retract_config"),
                        format!("{} values (one per cspace.joint_names)", names.len()),
                        r.len(),
                    ));
                }
            }
            let keep: Vec<usize> = (0..names.len())
                .filter(|&i| !lock_joints.contains_key(&names[i]))
                .collect();
            (
                Some(keep.iter().map(|&i| names[i].clone()).collect::<Vec<_>>()),
                retract.map(|r| keep.iter().map(|&i| r[i]).collect::<Vec<_>>()),
            )
        }
    };
    let acceleration_limits = match cspace.and_then(|c| c.get("max_acceleration")) {
        Some(Value::Number(n)) => joints
            .as_ref()
            .map(|j| vec![n.as_f64().unwrap_or(0.0); j.len()]),
        Some(v) => Some(typed(&what, "cspace.max_acceleration", v)?),
        None => None,
    };

    let config = RobotConfig {
        urdf: urdf_path.display().to_string(),
        base_link: Some(string("base_link")?),
        ee_link: string("ee_link")?,
        joints,
        lock_joints,
        neutral,
        collision_spheres: "collision_spheres".into(),
        self_collision_spheres: None,
        self_collision_ignore: Some(match map_of("self_collision_ignore")? {
            Some(v) => typed(&what, "self_collision_ignore", &v)?,
            None => BTreeMap::new(),
        }),
        self_collision_buffer: match map_of("self_collision_buffer")? {
            Some(v) => typed(&what, "self_collision_buffer", &v)?,
            None => BTreeMap::new(),
        },
        scene_exclude_links: None,
        gripper_root: None,
        real_limits: None,
        planning_limit_scale: 0.95,
        acceleration_limits,
        frames: None,
        points: Default::default(),
    };
    Ok(RobotFiles {
        robot_toml: config.to_toml()?,
        urdf: read_text(&urdf_path)?,
        collision_spheres: to_curobo_yaml(&spheres),
        self_spheres: None,
        points: None,
    })
}

fn typed<T: serde::de::DeserializeOwned>(what: &str, key: &str, v: &Value) -> Result<T> {
    serde_yaml::from_value(v.clone()).map_err(|e| Error::Format {
        what: what.into(),
        message: format!("kinematics.{key}: {e}"),
    })
}

fn inflate(spheres: &mut LinkSpheres, by: impl Fn(&str) -> f64) {
    for (link, list) in spheres.iter_mut() {
        let b = by(link);
        for s in list.iter_mut() {
            s.1 += b;
        }
    }
}

/// `rel` beside the YAML file, or under one of `layouts` (relative to it).
fn resolve(dir: &Path, rel: &str, layouts: &[&str]) -> Result<PathBuf> {
    let mut tried = vec![dir.join(rel)];
    tried.extend(layouts.iter().map(|l| dir.join(l).join(rel)));
    tried.iter().find(|p| p.exists()).cloned().ok_or_else(|| {
        Error::io(
            dir.join(rel),
            std::io::Error::new(
                std::io::ErrorKind::NotFound,
                format!(
                    "not found; tried {}",
                    tried
                        .iter()
                        .map(|p| p.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ),
        )
    })
}
