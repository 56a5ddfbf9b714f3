//! Fuzz-style robustness of the file loaders: seeded random truncations, byte
//! flips and splices of valid weights, observations, point sets and problem
//! files. Every outcome must be a value (Ok or a typed Err) — never a panic.

use avoid_everything::model::any::ModelWeights;
use avoid_everything::model::fps::FpsStart;
use std::panic::{catch_unwind, AssertUnwindSafe};

use avoid_everything::model::weights::MpiFormerWeights;
use avoid_everything::robot::PointSets;
use avoid_everything::scene::ProblemSet;
use avoid_everything::testing;
use rand::Rng;

const FIXTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/assets/fixtures/mpiformer_small.safetensors"
);

/// `rounds` corrupted copies of `good`, each fed to `load`; panics are failures.
fn fuzz(name: &str, good: &[u8], rounds: usize, seed: u64, load: impl Fn(&[u8]) -> bool) {
    let mut rng = testing::rng(seed);
    let (mut ok, mut err) = (0, 0);
    for round in 0..rounds {
        let mut bytes = good.to_vec();
        match round % 4 {
            0 => bytes.truncate(rng.random_range(0..good.len())),
            1 => {
                for _ in 0..rng.random_range(1..8) {
                    let i = rng.random_range(0..bytes.len());
                    bytes[i] ^= 1 << rng.random_range(0..8);
                }
            }
            2 => {
                // Corrupt the header, where lengths and offsets live.
                let end = bytes.len().min(400);
                for _ in 0..rng.random_range(1..4) {
                    let i = rng.random_range(0..end);
                    bytes[i] = rng.random();
                }
            }
            _ => {
                let a = rng.random_range(0..bytes.len());
                let b = rng.random_range(a..bytes.len());
                bytes.drain(a..b);
            }
        }
        match catch_unwind(AssertUnwindSafe(|| load(&bytes))) {
            Ok(true) => ok += 1,
            Ok(false) => err += 1,
            Err(_) => panic!("{name}: round {round} panicked instead of returning an error"),
        }
    }
    assert!(
        err > rounds / 2,
        "{name}: most corruptions must be refused ({ok} loaded, {err} refused)"
    );
}

#[test]
fn corrupted_weight_files_never_panic() {
    let good = std::fs::read(FIXTURE).unwrap();
    // The fixture holds the weights under "w." names: load it as an observation
    // container first to get a valid weights file.
    let st = safetensors::SafeTensors::deserialize(&good).unwrap();
    let views: Vec<_> = st
        .names()
        .into_iter()
        .filter_map(|n| {
            n.strip_prefix("w.")
                .map(|s| (s.to_string(), st.tensor(n).unwrap()))
        })
        .collect();
    let weights = safetensors::serialize(views, None).unwrap();
    assert!(MpiFormerWeights::from_safetensors(&weights, None).is_ok());
    fuzz("weights", &weights, 300, 111, |b| {
        MpiFormerWeights::from_safetensors(b, None).is_ok()
    });
}

#[test]
fn corrupted_observations_never_panic() {
    let gpu = testing::gpu();
    let good = std::fs::read(FIXTURE).unwrap();
    let st = safetensors::SafeTensors::deserialize(&good).unwrap();
    let views: Vec<_> = st
        .names()
        .into_iter()
        .filter_map(|n| {
            n.strip_prefix("w.")
                .map(|s| (s.to_string(), st.tensor(n).unwrap()))
        })
        .collect();
    let w = MpiFormerWeights::from_safetensors(&safetensors::serialize(views, None).unwrap(), None)
        .unwrap();
    let obs: Vec<_> = ["point_cloud", "point_cloud_labels", "q", "bounds"]
        .iter()
        .map(|n| (n.to_string(), st.tensor(n).unwrap()))
        .collect();
    let obs = safetensors::serialize(obs, None).unwrap();
    // Each accepted observation runs a whole forward; keep the rounds modest.
    fuzz("observation", &obs, 40, 112, |b| {
        avoid_everything::model::infer::infer(
            gpu,
            &ModelWeights::MpiFormer(w.clone()),
            b,
            FpsStart::First,
        )
        .is_ok()
    });
}

#[test]
fn corrupted_point_sets_and_problem_files_never_panic() {
    let robot = avoid_everything::robot::Robot::panda().unwrap();
    let points = robot.points.to_safetensors().unwrap();
    fuzz("point sets", &points, 300, 113, |b| {
        PointSets::from_safetensors(b).is_ok()
    });
    let opts = avoid_everything::scene::env::EnvOptions {
        ik_retries: 50,
        ..Default::default()
    };
    let p = avoid_everything::scene::env::generate(
        &robot,
        avoid_everything::scene::env::EnvKind::Cubby,
        1,
        0,
        &opts,
    )
    .unwrap();
    let json = serde_json::to_vec(&ProblemSet::new(vec![p])).unwrap();
    fuzz("problem set", &json, 300, 114, |b| {
        std::str::from_utf8(b)
            .map(|t| ProblemSet::from_json(t, 7).is_ok())
            .unwrap_or(false)
    });
}
