//! `RobotFiles`: a robot's files as text, from wherever `--robot` points —
//! the compiled-in Panda, a folder, a robot.toml, or a cuRobo robot config —
//! before anything is parsed (`Robot::from_files` resolves them).

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::robot::config::RobotConfig;

/// A robot's files as text: its `robot.toml`, the URDF, the sphere files and
/// (optionally) cached point sets. Embedded in the binary, read from a
/// folder, or converted from a cuRobo robot config.
#[derive(Clone, Debug)]
pub struct RobotFiles {
    pub robot_toml: String,
    pub urdf: String,
    /// Scene-collision spheres (cuRobo sphere-file YAML).
    pub collision_spheres: String,
    /// Self-collision spheres, when robot.toml names a separate file.
    pub self_spheres: Option<String>,
    /// `None`: sample the point sets from the sphere model.
    pub points: Option<Vec<u8>>,
}

impl RobotFiles {
    /// The Panda of `assets/panda/`, compiled into the binary.
    pub fn panda() -> Self {
        RobotFiles {
            robot_toml: include_str!("../../assets/panda/robot.toml").into(),
            urdf: include_str!("../../assets/panda/panda.urdf").into(),
            collision_spheres: include_str!("../../assets/panda/spheres.yml").into(),
            self_spheres: Some(include_str!("../../assets/panda/self_spheres.yml").into()),
            points: Some(include_bytes!("../../assets/panda/points.safetensors").to_vec()),
        }
    }

    /// A robot folder laid out like `assets/panda/` (robot.toml names the rest).
    pub fn from_dir(dir: &Path) -> Result<Self> {
        let path = dir.join("robot.toml");
        if !path.exists() {
            return Err(Error::invalid(
                "--robot",
                format!(
                    "{} has no robot.toml (a robot is a folder with robot.toml, or a cuRobo .yml)",
                    dir.display()
                ),
            ));
        }
        let text = read_text(&path)?;
        let config = RobotConfig::parse(&text, &path.display().to_string())?;
        Self::from_config(dir, text, &config)
    }

    /// The files `config` names, relative to `dir`.
    pub(crate) fn from_config(
        dir: &Path,
        robot_toml: String,
        config: &RobotConfig,
    ) -> Result<Self> {
        let points_path = dir.join(&config.points.file);
        let points = if points_path.exists() {
            Some(std::fs::read(&points_path).map_err(|e| Error::io(&points_path, e))?)
        } else {
            None
        };
        Ok(RobotFiles {
            urdf: read_text(&dir.join(&config.urdf))?,
            collision_spheres: read_text(&dir.join(&config.collision_spheres))?,
            self_spheres: match &config.self_collision_spheres {
                Some(f) => Some(read_text(&dir.join(f))?),
                None => None,
            },
            robot_toml,
            points,
        })
    }

    /// `--robot PATH`: a folder with robot.toml, or a cuRobo robot config (.yml / .yaml).
    pub fn load(path: &Path) -> Result<Self> {
        if path.is_dir() {
            return Self::from_dir(path);
        }
        match path.extension().and_then(|e| e.to_str()) {
            Some("yml" | "yaml") => crate::robot::curobo::files_from_curobo(path),
            Some("toml") => {
                let text = read_text(path)?;
                let config = RobotConfig::parse(&text, &path.display().to_string())?;
                Self::from_config(path.parent().unwrap_or(Path::new(".")), text, &config)
            }
            _ if !path.exists() => Err(Error::io(
                path,
                std::io::Error::new(std::io::ErrorKind::NotFound, "no such robot folder or file"),
            )),
            _ => Err(Error::invalid(
                "--robot",
                format!(
                    "{}: expected a folder with robot.toml, a robot.toml or a cuRobo .yml",
                    path.display()
                ),
            )),
        }
    }
}

pub(crate) fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| Error::io(PathBuf::from(path), e))
}
