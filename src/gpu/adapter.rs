//! Which device to run on: `auto | gpu | software | cpu`, and how we pick it.
//!
//! `auto` takes the best hardware GPU (discrete, then integrated, then virtual)
//! and falls back to the host device (`cpu`: every kernel as native Rust, the
//! fastest thing on a machine without a GPU). `software` takes only a CPU
//! adapter on the Vulkan backend: wgpu's GL path compiles some compute shaders
//! pathologically slowly (wgpu-notes §4), and a missing lavapipe must fail
//! loudly rather than fall back to GL. `WGPU_BACKEND` still overrides the set
//! of backends searched, for people who know what they want.

use std::fmt;
use std::str::FromStr;

use crate::error::{Error, Result};

/// The environment variable that picks the adapter when no flag is given.
pub const ADAPTER_ENV: &str = "AVOID_ADAPTER";

/// What the install hint says when nothing usable is present.
pub const INSTALL_HINT: &str = "To run on the CPU without a Vulkan driver, use --adapter cpu \
(the host device). For the WGSL on the CPU, install Mesa's software Vulkan driver \
(lavapipe): `bash .ci/install-vulkan.sh` in this repository, or \
`apt-get install mesa-vulkan-drivers libvulkan1` on Debian/Ubuntu.";

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum AdapterChoice {
    /// A hardware GPU if there is one, else the host device.
    #[default]
    Auto,
    /// A hardware GPU only (discrete, integrated or virtual).
    Gpu,
    /// The CPU adapter only (Mesa lavapipe on Vulkan): the WGSL on the CPU.
    Software,
    /// The host device: every kernel's native Rust implementation.
    Cpu,
}

impl AdapterChoice {
    /// The choice named by `AVOID_ADAPTER`, or `Auto` when it is unset or empty.
    pub fn from_env() -> Result<Self> {
        match std::env::var(ADAPTER_ENV) {
            Ok(v) if !v.trim().is_empty() => v.parse(),
            _ => Ok(AdapterChoice::Auto),
        }
    }

    fn wanted(self) -> &'static str {
        match self {
            AdapterChoice::Auto => "usable",
            AdapterChoice::Gpu => "hardware GPU",
            AdapterChoice::Software => "software (CPU)",
            AdapterChoice::Cpu => "host",
        }
    }
}

impl FromStr for AdapterChoice {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "auto" => Ok(AdapterChoice::Auto),
            "gpu" => Ok(AdapterChoice::Gpu),
            "software" | "lavapipe" => Ok(AdapterChoice::Software),
            "cpu" | "host" => Ok(AdapterChoice::Cpu),
            _ => Err(Error::BadAdapterChoice(s.to_string())),
        }
    }
}

impl fmt::Display for AdapterChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            AdapterChoice::Auto => "auto",
            AdapterChoice::Gpu => "gpu",
            AdapterChoice::Software => "software",
            AdapterChoice::Cpu => "cpu",
        })
    }
}

/// Backends searched for a choice: `WGPU_BACKEND` if set, else the native
/// primary backends (Vulkan, Metal, DX12) for GPUs and Vulkan for software.
pub(crate) fn backends_for(choice: AdapterChoice) -> wgpu::Backends {
    if let Some(from_env) = wgpu::Backends::from_env() {
        return from_env;
    }
    match choice {
        AdapterChoice::Software => wgpu::Backends::VULKAN,
        AdapterChoice::Auto | AdapterChoice::Gpu | AdapterChoice::Cpu => wgpu::Backends::PRIMARY,
    }
}

/// Ranks an adapter for a choice; `None` means it is not eligible. Lower is better.
fn rank(choice: AdapterChoice, info: &wgpu::AdapterInfo) -> Option<u8> {
    use wgpu::DeviceType::*;
    let hardware = match info.device_type {
        DiscreteGpu => Some(0),
        IntegratedGpu => Some(1),
        VirtualGpu => Some(2),
        Other => Some(3),
        Cpu => None,
    };
    // Only an explicit WGPU_BACKEND may bring a non-Vulkan CPU adapter in.
    let software_ok = info.device_type == Cpu
        && (info.backend == wgpu::Backend::Vulkan || wgpu::Backends::from_env().is_some());
    match choice {
        AdapterChoice::Gpu => hardware,
        AdapterChoice::Software => software_ok.then_some(10),
        AdapterChoice::Cpu => None,
        AdapterChoice::Auto => hardware.or(software_ok.then_some(10)),
    }
}

/// Picks the adapter for `choice` among those the instance can see.
pub(crate) fn select(instance: &wgpu::Instance, choice: AdapterChoice) -> Result<wgpu::Adapter> {
    let backends = backends_for(choice);
    let adapters = pollster::block_on(instance.enumerate_adapters(backends));
    let present: Vec<String> = adapters.iter().map(|a| describe(&a.get_info())).collect();
    adapters
        .into_iter()
        .filter_map(|a| rank(choice, &a.get_info()).map(|r| (r, a)))
        .min_by_key(|(r, _)| *r)
        .map(|(_, a)| a)
        .ok_or_else(|| Error::NoAdapter {
            wanted: choice.wanted().to_string(),
            looked_for: looked_for(choice, backends),
            present: if present.is_empty() {
                "none".to_string()
            } else {
                present.join("; ")
            },
            hint: match choice {
                AdapterChoice::Gpu => {
                    format!("Check the GPU driver, or run with --adapter cpu. {INSTALL_HINT}")
                }
                _ => INSTALL_HINT.to_string(),
            },
        })
}

fn looked_for(choice: AdapterChoice, backends: wgpu::Backends) -> String {
    let kinds = match choice {
        AdapterChoice::Auto => "a discrete, integrated or virtual GPU, then a CPU adapter",
        AdapterChoice::Gpu => "a discrete, integrated or virtual GPU",
        AdapterChoice::Software => "a CPU adapter such as Mesa lavapipe",
        AdapterChoice::Cpu => "nothing (the host needs no adapter)",
    };
    format!("{kinds} on backends {backends:?}")
}

/// One line naming an adapter: `name (device type, backend, driver)`.
pub fn describe(info: &wgpu::AdapterInfo) -> String {
    format!(
        "{} ({:?}, {:?}, {} {})",
        info.name, info.device_type, info.backend, info.driver, info.driver_info
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_choices_and_rejects_others() {
        assert_eq!(
            "auto".parse::<AdapterChoice>().unwrap(),
            AdapterChoice::Auto
        );
        assert_eq!(
            " GPU ".parse::<AdapterChoice>().unwrap(),
            AdapterChoice::Gpu
        );
        assert_eq!(
            "software".parse::<AdapterChoice>().unwrap(),
            AdapterChoice::Software
        );
        assert_eq!("cpu".parse::<AdapterChoice>().unwrap(), AdapterChoice::Cpu);
        assert_eq!("host".parse::<AdapterChoice>().unwrap(), AdapterChoice::Cpu);
        let err = "metal".parse::<AdapterChoice>().unwrap_err();
        assert!(err.to_string().contains("\"metal\""), "{err}");
    }

    fn info(device_type: wgpu::DeviceType, backend: wgpu::Backend) -> wgpu::AdapterInfo {
        wgpu::AdapterInfo::new(device_type, backend)
    }

    #[test]
    fn ranking_prefers_hardware_and_keeps_software_on_vulkan() {
        use wgpu::{Backend::*, DeviceType::*};
        if wgpu::Backends::from_env().is_some() {
            return; // WGPU_BACKEND widens what software may use; the rule below assumes it unset.
        }
        assert_eq!(
            rank(AdapterChoice::Auto, &info(DiscreteGpu, Vulkan)),
            Some(0)
        );
        assert!(rank(AdapterChoice::Auto, &info(IntegratedGpu, Metal)).unwrap() < 10);
        assert_eq!(rank(AdapterChoice::Auto, &info(Cpu, Vulkan)), Some(10));
        assert_eq!(rank(AdapterChoice::Auto, &info(Cpu, Gl)), None);
        assert_eq!(rank(AdapterChoice::Gpu, &info(Cpu, Vulkan)), None);
        assert_eq!(
            rank(AdapterChoice::Software, &info(DiscreteGpu, Vulkan)),
            None
        );
        assert_eq!(rank(AdapterChoice::Software, &info(Cpu, Vulkan)), Some(10));
    }
}
