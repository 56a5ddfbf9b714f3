//! Fuzzing every loader a user's files reach: seeded corruptions of valid
//! inputs (truncations, bit flips, header bytes, cut spans, and for text a
//! number swapped for NaN, a negative, zero or 1e308). A case passes when
//! the loader returns a value or a typed error; it fails when it panics or
//! when it accepts the input and yields a non-finite number. `cargo test`
//! runs a short fixed round (tests/robustness.rs); `avoid bench fuzz
//! --minutes N` runs the same targets until the time is out.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};

use crate::error::{Error, Result};
use crate::gpu::Gpu;
use crate::model::any::ModelWeights;
use crate::model::fps::FpsStart;
use crate::model::weights::Tensor;
use crate::robot::{Robot, RobotFiles};

/// What a loader gives back for the finiteness check: the numbers it made.
pub type Load<'a> = Box<dyn Fn(&[u8]) -> Result<Vec<f64>> + 'a>;

/// One loader and a valid input for it.
pub struct Target<'a> {
    pub name: &'static str,
    pub good: Vec<u8>,
    /// Text formats also get token-level corruptions.
    pub text: bool,
    load: Load<'a>,
}

impl<'a> Target<'a> {
    pub fn new(name: &'static str, good: Vec<u8>, text: bool, load: Load<'a>) -> Self {
        Target {
            name,
            good,
            text,
            load,
        }
    }
}

/// One target's results.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct TargetReport {
    pub name: String,
    pub cases: usize,
    pub accepted: usize,
    pub refused: usize,
    /// Cases that panicked or yielded a non-finite number.
    pub failures: usize,
    /// The first few failures: what went wrong.
    pub examples: Vec<String>,
    /// The inputs of those failures (for reproducing them).
    #[serde(skip)]
    pub inputs: Vec<Vec<u8>>,
}

/// Every loader of a user-facing file format: weights of both models, an
/// observation through a whole forward, the robot's point sets, URDF,
/// robot.toml, spheres.yml, problems.json, official HDF5 (inference and
/// training layouts), depth PNG and safetensors, camera JSON, TOML settings.
pub fn targets(gpu: &Gpu) -> Result<Vec<Target<'_>>> {
    let mut t = Vec::new();
    t.push(Target::new(
        "weights (MπFormer)",
        crate::demo::DEFAULT_WEIGHTS.to_vec(),
        false,
        Box::new(|b| weights_values(&ModelWeights::from_safetensors(b, None)?)),
    ));
    let [(_, former), (_, nets)] = crate::testing::COMMITTED_FIXTURES;
    t.push(Target::new(
        "weights (MπNets)",
        prefixed(nets, "w.")?,
        false,
        Box::new(|b| weights_values(&ModelWeights::from_safetensors(b, None)?)),
    ));
    let weights = ModelWeights::from_safetensors(&prefixed(former, "w.")?, None)?;
    t.push(Target::new(
        "observation (avoid infer)",
        observation(former)?,
        false,
        Box::new(move |b| {
            let out = crate::model::infer::infer(gpu, &weights, b, FpsStart::First)?;
            let st = crate::tensor_file::deserialize(&out).map_err(|e| Error::Format {
                what: "infer output".into(),
                message: e,
            })?;
            let delta = st
                .tensor("delta_q")
                .map_err(|e| Error::invalid("delta_q", e.to_string()))?;
            let delta: Vec<f32> = bytemuck::pod_collect_to_vec(delta.data());
            Ok(delta.into_iter().map(f64::from).collect())
        }),
    ));
    let files = RobotFiles::panda();
    let points = files
        .points
        .clone()
        .expect("the Panda ships its point sets");
    t.push(Target::new(
        "point sets",
        points,
        false,
        Box::new(|b| {
            crate::robot::PointSets::from_safetensors(b)?;
            Ok(Vec::new())
        }),
    ));
    for (name, which) in [("URDF", 0), ("robot.toml", 1), ("spheres.yml", 2)] {
        let good = match which {
            0 => files.urdf.clone(),
            1 => files.robot_toml.clone(),
            _ => files.collision_spheres.clone(),
        };
        t.push(Target::new(
            name,
            good.into_bytes(),
            true,
            Box::new(move |b| {
                let text = utf8(b)?;
                let mut f = RobotFiles::panda();
                match which {
                    0 => f.urdf = text,
                    1 => f.robot_toml = text,
                    _ => f.collision_spheres = text,
                }
                // FK of the loaded robot at its neutral pose: a file that
                // loads must give finite frames.
                let robot = Robot::from_files(f)?;
                let frames = robot.fk(&robot.neutral)?;
                Ok(frames.iter().flat_map(|m| m.to_cols_array()).collect())
            }),
        ));
    }
    let robot = Robot::panda()?;
    t.push(Target::new(
        "problems.json",
        problems_json(&robot)?,
        true,
        Box::new(|b| {
            let set = crate::scene::ProblemSet::from_json(&utf8(b)?, 7)?;
            Ok(set
                .problems
                .iter()
                .flat_map(|p| p.start.iter().copied())
                .collect())
        }),
    ));
    for (name, bytes) in [
        (
            "official HDF5 (inference)",
            &include_bytes!("../../assets/fixtures/official_inference.hdf5")[..],
        ),
        (
            "official HDF5 (training)",
            &include_bytes!("../../assets/fixtures/official_train.hdf5")[..],
        ),
    ] {
        let robot = robot.clone();
        t.push(Target::new(
            name,
            bytes.to_vec(),
            false,
            Box::new(move |b| {
                let data = crate::data::official::read_file(b, &robot)?;
                Ok(data.rows.iter().flatten().flatten().copied().collect())
            }),
        ));
    }
    let k = small_camera();
    t.push(Target::new(
        "depth PNG",
        depth_png(&k)?,
        false,
        Box::new(move |b| via_file(b, "png", |p| crate::perception::image::load_depth(p, &k))),
    ));
    t.push(Target::new(
        "depth safetensors",
        depth_safetensors(&k)?,
        false,
        Box::new(move |b| {
            via_file(b, "safetensors", |p| {
                crate::perception::image::load_depth(p, &k)
            })
        }),
    ));
    t.push(Target::new(
        "camera JSON",
        camera_json(&k).into_bytes(),
        true,
        Box::new(|b| {
            let c = crate::perception::camera::Calibration::from_json(&utf8(b)?, "fuzz")?;
            let m = c.camera().pose;
            Ok(m.to_cols_array().to_vec())
        }),
    ));
    t.push(Target::new(
        "TOML settings",
        SETTINGS.as_bytes().to_vec(),
        true,
        Box::new(|b| {
            let text = utf8(b)?;
            let s: crate::train::config::TrainSettings =
                toml::from_str(&text).map_err(|e| Error::Format {
                    what: "settings".into(),
                    message: e.to_string(),
                })?;
            let o = s.resolve(false)?;
            let a = o.adamw;
            Ok((0..o.steps.min(50_000))
                .step_by(97)
                .map(|i| a.learning_rate(i))
                .collect())
        }),
    ));
    Ok(t)
}

/// Runs `rounds` cases per target, or round-robin until `deadline` passes.
pub fn run(
    targets: &[Target<'_>],
    rounds: usize,
    deadline: Option<Duration>,
    seed: u64,
) -> Vec<TargetReport> {
    let mut reports: Vec<TargetReport> = targets
        .iter()
        .map(|t| TargetReport {
            name: t.name.into(),
            ..Default::default()
        })
        .collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let start = Instant::now();
    // Panics are the cases under test: keep their messages off stderr.
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    'outer: for round in 0.. {
        if deadline.is_none() && round >= rounds {
            break;
        }
        for (t, r) in targets.iter().zip(&mut reports) {
            if deadline.is_some_and(|d| start.elapsed() >= d) {
                break 'outer;
            }
            let input = mutate(&t.good, t.text, &mut rng);
            r.cases += 1;
            let failure = match catch_unwind(AssertUnwindSafe(|| (t.load)(&input))) {
                Ok(Ok(values)) => match values.iter().position(|v| !v.is_finite()) {
                    None => {
                        r.accepted += 1;
                        None
                    }
                    Some(i) => Some(format!("accepted, but value {i} is {}", values[i])),
                },
                Ok(Err(_)) => {
                    r.refused += 1;
                    None
                }
                Err(payload) => Some(format!("panicked: {}", panic_message(&payload))),
            };
            if let Some(what) = failure {
                r.failures += 1;
                if r.examples.len() < 3 {
                    r.examples.push(format!("case {}: {what}", r.cases));
                    r.inputs.push(input);
                }
            }
        }
    }
    std::panic::set_hook(hook);
    reports
}

/// A run over all targets.
#[derive(Clone, Debug, serde::Serialize)]
pub struct FuzzReport {
    pub adapter: String,
    pub seed: u64,
    pub seconds: f64,
    pub targets: Vec<TargetReport>,
}

impl FuzzReport {
    pub fn failures(&self) -> usize {
        self.targets.iter().map(|r| r.failures).sum()
    }
}

impl std::fmt::Display for FuzzReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "Fuzz on {} (seed {}):\n", self.adapter, self.seed)?;
        writeln!(
            f,
            "| loader | cases | accepted | refused | failures |\n|---|---:|---:|---:|---:|"
        )?;
        for r in &self.targets {
            writeln!(
                f,
                "| {} | {} | {} | {} | {} |",
                r.name, r.cases, r.accepted, r.refused, r.failures
            )?;
        }
        let total: usize = self.targets.iter().map(|r| r.cases).sum();
        writeln!(
            f,
            "\n{total} cases in {:.0} s, {} failures.",
            self.seconds,
            self.failures()
        )?;
        for r in &self.targets {
            for e in &r.examples {
                writeln!(f, "- {}: {e}", r.name)?;
            }
        }
        Ok(())
    }
}

fn mutate(good: &[u8], text: bool, rng: &mut impl Rng) -> Vec<u8> {
    let mut b = good.to_vec();
    if b.is_empty() {
        return b;
    }
    let kinds = if text { 7 } else { 5 };
    match rng.random_range(0..kinds) {
        0 => b.truncate(rng.random_range(0..good.len())),
        1 => {
            for _ in 0..rng.random_range(1..8) {
                let i = rng.random_range(0..b.len());
                b[i] ^= 1 << rng.random_range(0..8);
            }
        }
        2 => {
            // The header, where lengths, offsets and shapes live.
            let end = b.len().min(400);
            for _ in 0..rng.random_range(1..4) {
                let i = rng.random_range(0..end);
                b[i] = rng.random();
            }
        }
        3 => {
            let a = rng.random_range(0..b.len());
            let e = rng.random_range(a..b.len().min(a + 64) + 1);
            b.drain(a..e);
        }
        4 => {
            let a = rng.random_range(0..b.len());
            let e = rng.random_range(a..b.len().min(a + 64) + 1);
            let chunk = b[a..e].to_vec();
            b.splice(a..a, chunk);
        }
        _ => {
            // A number in the text swapped for a hostile one.
            const HOSTILE: [&str; 9] = [
                "NaN", "nan", "-1", "0", "-0.0", "1e308", "-1e308", "inf", "\"x\"",
            ];
            let spans = numbers(&b);
            if let Some(&(a, e)) = spans.get(rng.random_range(0..spans.len().max(1))) {
                let with = HOSTILE[rng.random_range(0..HOSTILE.len())];
                b.splice(a..e, with.bytes());
            }
        }
    }
    b
}

/// Byte spans of the numbers in a text.
fn numbers(b: &[u8]) -> Vec<(usize, usize)> {
    let is_num =
        |c: u8| c.is_ascii_digit() || c == b'.' || c == b'-' || c == b'e' || c == b'E' || c == b'+';
    let mut spans = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts =
            b[i].is_ascii_digit() || (b[i] == b'-' && b.get(i + 1).is_some_and(u8::is_ascii_digit));
        let inside_word = i > 0 && (b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_');
        if starts && !inside_word {
            let a = i;
            i += 1;
            while i < b.len() && is_num(b[i]) {
                i += 1;
            }
            spans.push((a, i));
        } else {
            i += 1;
        }
    }
    spans
}

fn panic_message(payload: &Box<dyn std::any::Any + Send>) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(no message)".into())
}

fn utf8(b: &[u8]) -> Result<String> {
    String::from_utf8(b.to_vec()).map_err(|e| Error::Format {
        what: "text".into(),
        message: e.to_string(),
    })
}

fn weights_values(w: &ModelWeights) -> Result<Vec<f64>> {
    let tensors: Vec<&Tensor> = match w {
        ModelWeights::MpiFormer(w) => w.tensors.values().collect(),
        ModelWeights::MpiNets(w) => w.tensors.values().collect(),
    };
    Ok(tensors
        .iter()
        .flat_map(|t| t.data.iter().map(|&v| f64::from(v)))
        .collect())
}

/// The tensors of a fixture named with `prefix`, under their short names.
fn prefixed(fixture: &[u8], prefix: &str) -> Result<Vec<u8>> {
    let st = crate::tensor_file::deserialize(fixture).map_err(|e| Error::invalid("fixture", e))?;
    let views: Vec<_> = st
        .names()
        .into_iter()
        .filter_map(|n| {
            n.strip_prefix(prefix)
                .map(|s| (s.to_string(), st.tensor(n).expect("named")))
        })
        .collect();
    safetensors::serialize(views, None).map_err(|e| Error::invalid("fixture", e.to_string()))
}

/// The forward arguments of the MπFormer fixture, as `avoid infer` takes them.
fn observation(fixture: &[u8]) -> Result<Vec<u8>> {
    let st = crate::tensor_file::deserialize(fixture).map_err(|e| Error::invalid("fixture", e))?;
    let views: Vec<_> = ["point_cloud", "point_cloud_labels", "q", "bounds"]
        .iter()
        .map(|n| {
            Ok((
                n.to_string(),
                st.tensor(n)
                    .map_err(|e| Error::invalid("fixture", e.to_string()))?,
            ))
        })
        .collect::<Result<_>>()?;
    safetensors::serialize(views, None).map_err(|e| Error::invalid("fixture", e.to_string()))
}

fn problems_json(robot: &Robot) -> Result<Vec<u8>> {
    let opts = crate::scene::env::EnvOptions {
        ik_retries: 50,
        ..Default::default()
    };
    let p = crate::scene::env::generate(robot, crate::scene::env::EnvKind::Cubby, 1, 0, &opts)?;
    serde_json::to_vec(&crate::scene::ProblemSet::new(vec![p]))
        .map_err(|e| Error::invalid("problems", e.to_string()))
}

fn small_camera() -> crate::perception::camera::Intrinsics {
    crate::perception::camera::Intrinsics {
        width: 32,
        height: 24,
        fx: 30.0,
        fy: 30.0,
        cx: 16.0,
        cy: 12.0,
    }
}

fn depth_png(k: &crate::perception::camera::Intrinsics) -> Result<Vec<u8>> {
    let img =
        image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(k.width, k.height, |x, y| {
            image::Luma([1000 + (x * 7 + y * 13) as u16])
        });
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)
        .map_err(|e| Error::invalid("depth PNG", e.to_string()))?;
    Ok(out.into_inner())
}

fn depth_safetensors(k: &crate::perception::camera::Intrinsics) -> Result<Vec<u8>> {
    let depth: Vec<f32> = (0..k.width * k.height)
        .map(|i| 1.0 + (i % 17) as f32 * 0.01)
        .collect();
    let view = safetensors::tensor::TensorView::new(
        safetensors::Dtype::F32,
        vec![k.height as usize, k.width as usize],
        bytemuck::cast_slice(&depth),
    )
    .map_err(|e| Error::invalid("depth", e.to_string()))?;
    safetensors::serialize([("depth", view)], None)
        .map_err(|e| Error::invalid("depth", e.to_string()))
}

fn camera_json(k: &crate::perception::camera::Intrinsics) -> String {
    format!(
        r#"{{"intrinsics": {{"width": {}, "height": {}, "fx": {}, "fy": {}, "cx": {}, "cy": {}}},
 "pose": {{"position": [1.2, 0.1, 0.8], "quaternion": [0.2706, 0.6533, 0.6533, 0.2706]}}}}"#,
        k.width, k.height, k.fx, k.fy, k.cx, k.cy
    )
}

/// A training recipe (no `prepare`, so no file needs to exist).
const SETTINGS: &str = r#"model = "mpiformer"
d_model = 64
layers = 2
heads = 8
ff_width = 256
robot_points = 512
obstacle_points = 512
data = "train.hdf5"
seed = 1
batch = 32
steps = 3600
lr_min = 1e-4
lr_max = 1e-3
warmup = 200
decay_start = 2000
decay_steps = 1000
lr_final = 5e-5
dropout = 0.1
checkpoint_every = 100
"#;

/// Loaders that take a path: the bytes go through a temporary file.
fn via_file(
    b: &[u8],
    ext: &str,
    load: impl Fn(&std::path::Path) -> Result<Vec<f32>>,
) -> Result<Vec<f64>> {
    let path = std::env::temp_dir().join(format!(
        "avoid-fuzz-{}-{:?}.{ext}",
        std::process::id(),
        std::thread::current().id()
    ));
    std::fs::write(&path, b).map_err(|e| Error::io(&path, e))?;
    let out = load(&path);
    let _ = std::fs::remove_file(&path);
    Ok(out?.into_iter().map(f64::from).collect())
}
