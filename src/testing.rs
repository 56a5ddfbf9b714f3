//! The kernel test harness: shared devices, seeded inputs, poisoned outputs
//! and tolerance checks, so a kernel-vs-CPU test is a few lines:
//!
//! ```text
//! testing::each_device(|| {            // the WGSL (lavapipe or a GPU), then the host
//! let gpu = testing::gpu();
//! let mut rng = testing::rng(7);
//! let x = testing::uniform(&mut rng, n, -1.0, 1.0);
//! let out = testing::poisoned(gpu, "out", &[n]);
//! /* record the kernel, run it */
//! testing::assert_close("my kernel", &gpu.read(&out)?, &cpu_twin(&x), Tolerance::rel(1e-5));
//! });
//! ```
//!
//! Kernel tests run on both devices: the WGSL on the wgpu device and the host
//! implementation on the host device, each against the same CPU twin. Tests of
//! whole pipelines run once, on the device `AVOID_ADAPTER` names (default
//! `auto`: a hardware GPU, else the host).

use std::cell::Cell;
use std::sync::OnceLock;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::gpu::{Gpu, GpuTensor};

thread_local! {
    /// The device `each_device` is running its body on, on this thread.
    static CURRENT: Cell<Option<&'static Gpu>> = const { Cell::new(None) };
}

/// The device of this test: inside [`each_device`] the one it is running on;
/// otherwise one per test binary, opened from `AVOID_ADAPTER` (default
/// `auto`). Panics with the adapter error if none can be opened.
pub fn gpu() -> &'static Gpu {
    if let Some(g) = CURRENT.with(|c| c.get()) {
        return g;
    }
    static GPU: OnceLock<Gpu> = OnceLock::new();
    GPU.get_or_init(|| match Gpu::from_env() {
        Ok(g) => g,
        Err(e) => panic!("tests need a device: {e}"),
    })
}

/// The host device (every kernel's native implementation), one per test binary.
pub fn host() -> &'static Gpu {
    static HOST: OnceLock<Gpu> = OnceLock::new();
    HOST.get_or_init(Gpu::host)
}

/// The wgpu device the WGSL runs on: `AVOID_ADAPTER=gpu|software` when set,
/// else a hardware GPU, else lavapipe. Panics (with the install hint) when
/// there is none: the kernel tests need one (the test command installs it).
pub fn wgsl() -> &'static Gpu {
    use crate::gpu::AdapterChoice;
    static WGSL: OnceLock<Gpu> = OnceLock::new();
    WGSL.get_or_init(|| {
        let opened = match AdapterChoice::from_env() {
            Ok(c @ (AdapterChoice::Gpu | AdapterChoice::Software)) => Gpu::new(c),
            _ => Gpu::new(AdapterChoice::Gpu).or_else(|_| Gpu::new(AdapterChoice::Software)),
        };
        opened.unwrap_or_else(|e| panic!("the WGSL kernel tests need a wgpu adapter: {e}"))
    })
}

/// Runs `body` on the wgpu device, then on the host device: inside it
/// [`gpu`] returns the device of the run. A failure names the device.
pub fn each_device(body: impl Fn()) {
    for device in [wgsl(), host()] {
        CURRENT.with(|c| c.set(Some(device)));
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(&body));
        CURRENT.with(|c| c.set(None));
        if let Err(panic) = outcome {
            eprintln!("failed on {}", device.adapter_info().name);
            std::panic::resume_unwind(panic);
        }
    }
}

pub type TestRng = ChaCha8Rng;

pub fn rng(seed: u64) -> TestRng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// `n` floats uniform in [lo, hi).
pub fn uniform(rng: &mut TestRng, n: usize, lo: f32, hi: f32) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(lo..hi)).collect()
}

/// The value outputs are poisoned with before a kernel runs: NaN, so any
/// element the kernel fails to write fails every comparison.
pub const POISON: f32 = f32::NAN;

/// An f32 tensor of `shape` filled with [`POISON`].
pub fn poisoned(gpu: &Gpu, label: &str, shape: &[usize]) -> GpuTensor<f32> {
    gpu.filled(label, shape, POISON).expect("poisoned tensor")
}

/// `|got − want| ≤ abs + rel·|want|` for every element.
#[derive(Clone, Copy, Debug)]
pub struct Tolerance {
    pub abs: f32,
    pub rel: f32,
}

impl Tolerance {
    pub const EXACT: Tolerance = Tolerance { abs: 0.0, rel: 0.0 };
    pub fn rel(rel: f32) -> Self {
        Tolerance { abs: 0.0, rel }
    }
    pub fn abs(abs: f32) -> Self {
        Tolerance { abs, rel: 0.0 }
    }
}

/// How far `got` is from `want`.
#[derive(Clone, Debug)]
pub struct Comparison {
    pub len: usize,
    pub failures: usize,
    pub max_abs: f32,
    pub max_rel: f32,
    /// The first few failing elements: (index, got, want).
    pub first: Vec<(usize, f32, f32)>,
}

pub fn compare(got: &[f32], want: &[f32], tol: Tolerance) -> Comparison {
    compare_with(got, want, |_, w| tol.abs + tol.rel * w.abs())
}

/// Like [`compare`], with a per-element bound `bound(index, want)`.
pub fn compare_with(got: &[f32], want: &[f32], bound: impl Fn(usize, f32) -> f32) -> Comparison {
    assert_eq!(got.len(), want.len(), "compared slices differ in length");
    let mut c = Comparison {
        len: got.len(),
        failures: 0,
        max_abs: 0.0,
        max_rel: 0.0,
        first: vec![],
    };
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let err = (g - w).abs();
        // NaN (a poisoned, unwritten element) compares false: count it as a failure.
        let ok = err <= bound(i, w);
        if err.is_finite() {
            c.max_abs = c.max_abs.max(err);
            if w != 0.0 {
                c.max_rel = c.max_rel.max(err / w.abs());
            }
        }
        if !ok {
            c.failures += 1;
            if c.first.len() < 8 {
                c.first.push((i, g, w));
            }
        }
    }
    c
}

#[track_caller]
pub fn assert_comparison(what: &str, c: &Comparison) {
    assert!(
        c.failures == 0,
        "{what}: {} of {} elements out of tolerance (max abs err {:e}, max rel err {:e}); first (index, got, want): {:?}",
        c.failures,
        c.len,
        c.max_abs,
        c.max_rel,
        c.first
    );
}

#[track_caller]
pub fn assert_close(what: &str, got: &[f32], want: &[f32], tol: Tolerance) {
    assert_comparison(what, &compare(got, want, tol));
}

/// Writes seeded weights of a tiny untrained MπFormer (d 32, 1 layer, 512
/// robot points — every 4th of the robot's — and 256 obstacle points) to
/// `dir/w.safetensors`, for end-to-end tests of the commands.
pub fn tiny_weights_file(dir: &std::path::Path, seed: u64) -> std::path::PathBuf {
    let w = crate::model::weights::MpiFormerWeights::random(tiny_config(), &mut rng(seed))
        .expect("a valid config");
    let path = dir.join("w.safetensors");
    std::fs::write(&path, w.to_safetensors().expect("serialisable"))
        .expect("a writable test folder");
    path
}

/// A 6-joint arm made from the Panda: `panda_joint7` fixed (at 0) in the
/// URDF, robot.toml's arm joints, limits, accelerations and neutral cut to
/// six — for tests of what must work for any arm, not just seven joints.
fn panda_config(files: &crate::robot::RobotFiles) -> crate::robot::config::RobotConfig {
    crate::robot::config::RobotConfig::parse(&files.robot_toml, "robot.toml")
        .expect("the Panda's robot.toml")
}

pub fn six_joint_panda() -> crate::robot::Robot {
    let mut files = crate::robot::RobotFiles::panda();
    let revolute = r#"<joint name="panda_joint7" type="revolute">"#;
    assert!(
        files.urdf.contains(revolute),
        "the Panda's URDF names panda_joint7"
    );
    files.urdf = files
        .urdf
        .replace(revolute, r#"<joint name="panda_joint7" type="fixed">"#);
    let mut config = panda_config(&files);
    fn six<T>(v: &mut Option<Vec<T>>) {
        v.as_mut().expect("the Panda lists it").truncate(6);
    }
    six(&mut config.joints);
    six(&mut config.real_limits);
    six(&mut config.acceleration_limits);
    six(&mut config.neutral);
    files.robot_toml = config.to_toml().expect("robot.toml");
    crate::robot::Robot::from_files(files).expect("the 6-joint Panda loads")
}

/// An 8-joint arm (MAX_DOF) made from the Panda: its fixed `panda_joint8`
/// (link 7 → link 8) made revolute about z, robot.toml's lists extended by one
/// joint — for the kernels' twin tests at the most joints they hold.
pub fn eight_joint_panda() -> crate::robot::Robot {
    let mut files = crate::robot::RobotFiles::panda();
    let fixed = r#"<joint name="panda_joint8" type="fixed">
    <parent link="panda_link7"/>
    <child link="panda_link8"/>
    <origin xyz="0 0 0.107" rpy="0 0 0"/>"#;
    assert!(
        files.urdf.contains(fixed),
        "the Panda's URDF names panda_joint8"
    );
    files.urdf = files.urdf.replace(
        fixed,
        r#"<joint name="panda_joint8" type="revolute">
    <parent link="panda_link7"/>
    <child link="panda_link8"/>
    <origin xyz="0 0 0.107" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="12" lower="-2.9" upper="2.9" velocity="2.6"/>"#,
    );
    let mut config = panda_config(&files);
    let listed = "the Panda lists it";
    config
        .joints
        .as_mut()
        .expect(listed)
        .push("panda_joint8".into());
    config.real_limits.as_mut().expect(listed).push([-2.8, 2.8]);
    config
        .acceleration_limits
        .as_mut()
        .expect(listed)
        .push(20.0);
    config.neutral.as_mut().expect(listed).push(0.3);
    files.robot_toml = config.to_toml().expect("robot.toml");
    crate::robot::Robot::from_files(files).expect("the 8-joint Panda loads")
}

/// The tiny MπFormer: d 32, one layer (8 heads of 4), FF 64, 512 robot and
/// 256 obstacle points — for tests of what runs around a model (files,
/// loops, rollouts), not of the model itself.
pub fn tiny_config() -> crate::model::config::MpiFormerConfig {
    crate::model::config::MpiFormerConfig {
        d_model: 32,
        n_layers: 1,
        ff_width: 64,
        robot_points: 512,
        obstacle_points: 256,
        ..Default::default()
    }
}

/// A safetensors fixture written by the PyTorch references in `tools/reference/`.
pub struct Fixture {
    pub bytes: Vec<u8>,
}

impl Fixture {
    pub fn read(path: &std::path::Path) -> Self {
        Fixture {
            bytes: std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())),
        }
    }

    pub fn st(&self) -> safetensors::SafeTensors<'_> {
        safetensors::SafeTensors::deserialize(&self.bytes).unwrap()
    }
    pub fn f32(&self, name: &str) -> (Vec<usize>, Vec<f32>) {
        let st = self.st();
        let t = st.tensor(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        (t.shape().to_vec(), bytemuck::pod_collect_to_vec(t.data()))
    }
    pub fn i64(&self, name: &str) -> Vec<i64> {
        bytemuck::pod_collect_to_vec(self.st().tensor(name).unwrap().data())
    }
    /// The fixture's `w.*` tensors under `prefix` + their names, re-serialised
    /// with the fixture's config as a weights file.
    fn weights_file(&self, prefix: &str) -> Vec<u8> {
        let (_, header) = safetensors::SafeTensors::read_metadata(&self.bytes).unwrap();
        let config = header.metadata().as_ref().unwrap()["config"].clone();
        let st = self.st();
        let mut tensors = std::collections::BTreeMap::new();
        for name in st.names() {
            if let Some(short) = name.strip_prefix("w.") {
                tensors.insert(format!("{prefix}{short}"), self.f32(name));
            }
        }
        let views: Vec<(String, safetensors::tensor::TensorView)> = tensors
            .iter()
            .map(|(n, (shape, data))| {
                (
                    n.clone(),
                    safetensors::tensor::TensorView::new(
                        safetensors::Dtype::F32,
                        shape.clone(),
                        bytemuck::cast_slice(data),
                    )
                    .unwrap(),
                )
            })
            .collect();
        let meta = std::collections::HashMap::from([("config".to_string(), config)]);
        safetensors::serialize(views, Some(meta)).unwrap()
    }

    /// MπFormer weights (a reference fixture's), loaded strictly.
    pub fn weights(&self) -> crate::model::weights::MpiFormerWeights {
        crate::model::weights::MpiFormerWeights::from_safetensors(
            &self.weights_file("mpiformer."),
            None,
        )
        .expect("the reference's weights load strictly")
    }

    /// MπNets weights (a reference fixture's), loaded strictly.
    pub fn mpinets_weights(&self) -> crate::model::mpinets::MpiNetsWeights {
        crate::model::mpinets::MpiNetsWeights::from_safetensors(&self.weights_file(""))
            .expect("the reference's weights load strictly")
    }
}

/// Demo-sized random MπFormer weights whose steps are small (the decoder
/// scaled by 0.05), written to `path`: its collisions are shallow enough to
/// correct or to plan around, as a trained policy's are (ROPE and DAgger tests).
pub fn slow_random_policy(path: &std::path::Path) -> crate::model::weights::MpiFormerWeights {
    use rand::SeedableRng;
    let robot = crate::robot::Robot::panda().unwrap();
    let w = crate::model::weights::MpiFormerWeights::random(
        crate::demo::small_model(&robot).0,
        &mut rand_chacha::ChaCha8Rng::seed_from_u64(11),
    )
    .unwrap();
    slowed(w, path)
}

/// `slow_random_policy` at the tiny size (`tiny_config`), seeded by `seed`.
pub fn tiny_slow_random_policy(
    path: &std::path::Path,
    seed: u64,
) -> crate::model::weights::MpiFormerWeights {
    let w = crate::model::weights::MpiFormerWeights::random(tiny_config(), &mut rng(seed))
        .expect("a valid config");
    slowed(w, path)
}

/// `w` with its decoder scaled by 0.05, written to `path`.
fn slowed(
    mut w: crate::model::weights::MpiFormerWeights,
    path: &std::path::Path,
) -> crate::model::weights::MpiFormerWeights {
    for name in ["action_decoder.weight", "action_decoder.bias"] {
        let t = w.tensors.get_mut(name).expect("the decoder");
        t.data.iter_mut().for_each(|v| *v *= 0.05);
    }
    std::fs::write(path, w.to_safetensors().unwrap()).unwrap();
    w
}

/// The committed small fixtures of both models (compiled in: a user's
/// `avoid selftest` and the fuzzer need no files).
pub const COMMITTED_FIXTURES: [(&str, &[u8]); 2] = [
    (
        "assets/fixtures/mpiformer_small.safetensors",
        include_bytes!("../assets/fixtures/mpiformer_small.safetensors"),
    ),
    (
        "assets/fixtures/mpinets_small.safetensors",
        include_bytes!("../assets/fixtures/mpinets_small.safetensors"),
    ),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn comparison_catches_poison_and_excess_error() {
        let want = [1.0, 2.0, 3.0];
        assert_eq!(
            compare(&[1.0, 2.0, 3.0], &want, Tolerance::EXACT).failures,
            0
        );
        assert_eq!(
            compare(&[1.0, POISON, 3.0], &want, Tolerance::rel(1.0)).failures,
            1
        );
        let c = compare(&[1.0, 2.1, 3.0], &want, Tolerance::rel(1e-3));
        assert_eq!((c.failures, c.first[0].0), (1, 1));
        assert_eq!(
            compare(&[1.0, 2.1, 3.0], &want, Tolerance::abs(0.2)).failures,
            0
        );
    }

    #[test]
    fn seeded_inputs_repeat() {
        assert_eq!(
            uniform(&mut rng(3), 5, -1.0, 1.0),
            uniform(&mut rng(3), 5, -1.0, 1.0)
        );
        assert_ne!(
            uniform(&mut rng(3), 5, -1.0, 1.0),
            uniform(&mut rng(4), 5, -1.0, 1.0)
        );
    }
}
