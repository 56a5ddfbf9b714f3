//! The environment kinds a problem is tagged with (the official `env_type`):
//! below both the problems and the generators that make them.

use std::fmt;
use std::str::FromStr;

use crate::error::{Error, Result};

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EnvKind {
    Cubby,
    Tabletop,
}

impl FromStr for EnvKind {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "cubby" => Ok(EnvKind::Cubby),
            "tabletop" => Ok(EnvKind::Tabletop),
            _ => Err(Error::invalid(
                "environment",
                format!("{s:?}: expected cubby or tabletop"),
            )),
        }
    }
}

impl fmt::Display for EnvKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            EnvKind::Cubby => "cubby",
            EnvKind::Tabletop => "tabletop",
        })
    }
}
