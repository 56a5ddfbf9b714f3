//! MπNets behind the shared APIs: `avoid infer` picks it from the weights
//! file and reproduces the reference; strict loading names what is wrong; the
//! control-loop Policy and the batched rollouts drive it with its own joint
//! limits (joint 6 from 0.05).

mod common;

use std::process::Command;

use avoid_everything::model::any::ModelWeights;
use avoid_everything::model::mpinets::forward::mpinets_limits;
use avoid_everything::model::mpinets::{MpiNetsConfig, MpiNetsWeights};
use avoid_everything::policy::{Observation, Policy};
use avoid_everything::robot::Robot;
use avoid_everything::rollout::{Rollout, RolloutMode, RolloutProblem};
use avoid_everything::scene::env::cubby::CubbyParams;
use avoid_everything::testing::{self, Tolerance};
use safetensors::SafeTensors;

const FIXTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/assets/fixtures/mpinets_small.safetensors"
);

fn fixture_weights(bytes: &[u8]) -> Vec<u8> {
    let st = SafeTensors::deserialize(bytes).unwrap();
    let (_, header) = SafeTensors::read_metadata(bytes).unwrap();
    let config = header.metadata().as_ref().unwrap()["config"].clone();
    let views: Vec<(String, safetensors::tensor::TensorView)> = st
        .names()
        .into_iter()
        .filter_map(|n| {
            n.strip_prefix("w.")
                .map(|s| (s.to_string(), st.tensor(n).unwrap()))
        })
        .collect();
    safetensors::serialize(
        views,
        Some(std::collections::HashMap::from([(
            "config".to_string(),
            config,
        )])),
    )
    .unwrap()
}

#[test]
fn avoid_infer_runs_mpinets_from_its_weights_file() {
    let dir_tmp = common::TempDir::new("mpinets-infer");
    let dir = dir_tmp.path().to_path_buf();
    let fixture = std::fs::read(FIXTURE).unwrap();
    let st = SafeTensors::deserialize(&fixture).unwrap();
    let weights = dir.join("w.safetensors");
    std::fs::write(&weights, fixture_weights(&fixture)).unwrap();
    let input = dir.join("obs.safetensors");
    let obs =
        safetensors::serialize(["xyz", "q"].map(|n| (n, st.tensor(n).unwrap())), None).unwrap();
    std::fs::write(&input, obs).unwrap();
    let out = dir.join("out.safetensors");
    let run = Command::new(env!("CARGO_BIN_EXE_avoid"))
        .args(["infer", "-q", "--weights"])
        .arg(&weights)
        .arg("--input")
        .arg(&input)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let bytes = std::fs::read(&out).unwrap();
    let got = SafeTensors::deserialize(&bytes).unwrap();
    let delta: Vec<f32> = bytemuck::pod_collect_to_vec(got.tensor("delta_q").unwrap().data());
    let want: Vec<f32> = bytemuck::pod_collect_to_vec(st.tensor("stage.delta_q").unwrap().data());
    testing::assert_close(
        "MπNets delta_q",
        &delta,
        &want,
        Tolerance {
            abs: 1e-5,
            rel: 1e-5,
        },
    );
    // An MπFormer observation given to MπNets names the key it lacks.
    let wrong = safetensors::serialize([("q", st.tensor("q").unwrap())], None).unwrap();
    std::fs::write(&input, wrong).unwrap();
    let run = Command::new(env!("CARGO_BIN_EXE_avoid"))
        .args(["infer", "-q", "--weights"])
        .arg(&weights)
        .arg("--input")
        .arg(&input)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("\"xyz\""));
}

#[test]
fn strict_loading_names_the_tensor_and_official_shapes_give_the_config() {
    let mut rng = testing::rng(191);
    let w = MpiNetsWeights::random(MpiNetsConfig::small_on_robot(), &mut rng).unwrap();
    // Without metadata (an official state dict), every width from the shapes.
    let views: Vec<(String, safetensors::tensor::TensorView)> = w
        .tensors
        .iter()
        .map(|(n, t)| {
            (
                n.clone(),
                safetensors::tensor::TensorView::new(
                    safetensors::Dtype::F32,
                    t.shape.clone(),
                    bytemuck::cast_slice(&t.data),
                )
                .unwrap(),
            )
        })
        .collect();
    let official = safetensors::serialize(views.clone(), None).unwrap();
    match ModelWeights::from_safetensors(&official, None).unwrap() {
        ModelWeights::MpiNets(got) => {
            assert_eq!(got.config.sa_channels, w.config.sa_channels);
            assert_eq!(
                (got.config.fc, got.config.decoder.clone()),
                (w.config.fc, w.config.decoder.clone())
            );
        }
        other => panic!("{other:?} is not MπNets"),
    }
    let missing: Vec<_> = views
        .iter()
        .filter(|(n, _)| n != "decoder.2.bias")
        .cloned()
        .collect();
    let err = MpiNetsWeights::from_safetensors(&safetensors::serialize(missing, None).unwrap())
        .unwrap_err();
    assert!(err.to_string().contains("decoder.2.bias"), "{err}");
}

#[test]
fn the_policy_and_the_rollouts_drive_mpinets_with_its_own_limits() {
    let gpu = testing::gpu();
    let robot = Robot::panda().unwrap();
    let mut rng = testing::rng(192);
    let w = MpiNetsWeights::random(MpiNetsConfig::small_on_robot(), &mut rng).unwrap();
    let scene = CubbyParams::sample(&mut rng).obstacles();
    let points = scene.surface_points(512, &mut rng).unwrap();
    // Joint 6 at 0.3 rad: inside MπNets' limits, outside MπFormer's Real ones.
    let mut q = robot.neutral.clone();
    q[5] = 0.3;
    assert!(!robot.real_limits.contains(&q) && mpinets_limits(&robot).contains(&q));
    let target = robot.target_pose(&robot.neutral).unwrap();
    let mut policy = Policy::new(gpu, &w, &robot, 1).unwrap();
    let obs = [Observation {
        q: &q,
        target,
        obstacle_points: &points,
    }];
    let step = policy.step(gpu, &obs).unwrap().remove(0);
    let limits = mpinets_limits(&robot);
    let want = limits
        .unnormalize(
            &limits
                .normalize(&q)
                .unwrap()
                .iter()
                .zip(&step.delta_normalized)
                .map(|(a, b)| (a + b).clamp(-1.0, 1.0))
                .collect::<Vec<_>>(),
        )
        .unwrap();
    for (a, b) in step.next_q.iter().zip(&want) {
        assert!(
            (a - b).abs() < 1e-5,
            "radians round trip with MπNets' limits"
        );
    }

    let net = ModelWeights::MpiNets(w.clone());
    let net = avoid_everything::model::any::NetWeights::build(&net, gpu, 2).unwrap();
    let mut rollout = Rollout::new(
        gpu,
        net,
        &robot,
        RolloutMode::Evaluation { steps: 3 },
        scene.len(),
    )
    .unwrap();
    let p = RolloutProblem {
        start: &q,
        target,
        obstacles: &scene,
        obstacle_points: &points,
        skip: false,
    };
    let run = rollout.run(gpu, &[p, p], &mut |_| {}).unwrap();
    assert_eq!(run.steps, 3);
    // The first step of the rollout is the policy's step from the same state.
    let first = &run.outcomes[0].trajectory[1];
    for (a, b) in first.iter().zip(&step.next_q) {
        assert!((a - b).abs() < 1e-4, "rollout {a} vs policy {b}");
    }
}
