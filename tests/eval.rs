//! Evaluation: the official HDF5 layout (fixtures written by h5py with
//! tools/make_official_fixture.py from assets/fixtures/official_source.json),
//! the metric definitions on hand-made results, and `avoid eval` end to end.

mod common;

use std::process::Command;

use avoid_everything::data::official;
use avoid_everything::eval::load_problems;
use avoid_everything::eval::metrics::{pose_errors, ProblemResult, Summary};
use avoid_everything::robot::Robot;
use avoid_everything::scene::env::EnvKind;
use avoid_everything::scene::ProblemSet;
use avoid_everything::testing;
use glam::{DMat4, DVec3};

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/fixtures");

fn f32s(v: &[f64]) -> Vec<f64> {
    v.iter().map(|&x| x as f32 as f64).collect()
}

#[test]
fn the_official_training_layout_loads_as_the_problems_it_was_written_from() {
    let robot = Robot::panda().unwrap();
    let source = ProblemSet::load(format!("{FIXTURES}/official_source.json").as_ref(), 7).unwrap();
    let got = load_problems(format!("{FIXTURES}/official_train.hdf5").as_ref(), &robot).unwrap();
    assert_eq!(got.len(), source.problems.len());
    for (i, (g, s)) in got.iter().zip(&source.problems).enumerate() {
        // Stored as float32: compare against the source rounded the same way.
        assert_eq!(g.start, f32s(&s.start), "start {i}");
        let goal = f32s(s.goal.as_ref().unwrap());
        assert_eq!(
            g.goal.as_ref().unwrap(),
            &goal,
            "goal {i} (the last valid row)"
        );
        let want = robot.target_pose(&goal).unwrap();
        assert!(
            g.target.matrix().abs_diff_eq(want, 1e-9),
            "target {i} = FK(goal)"
        );
        assert_eq!(g.env, s.env, "env {i}");
        // Padding rows dropped, primitives in file order.
        assert_eq!(
            g.obstacles.cuboids.len(),
            s.obstacles.cuboids.len(),
            "cuboids {i}"
        );
        assert_eq!(
            g.obstacles.cylinders.len(),
            s.obstacles.cylinders.len(),
            "cylinders {i}"
        );
        for (a, b) in g.obstacles.cuboids.iter().zip(&s.obstacles.cuboids) {
            assert_eq!(a.centre.to_vec(), f32s(&b.centre));
            assert_eq!(a.dims.to_vec(), f32s(&b.dims));
            assert_eq!(a.quaternion.to_vec(), f32s(&b.quaternion));
        }
        for (a, b) in g.obstacles.cylinders.iter().zip(&s.obstacles.cylinders) {
            assert_eq!(
                (a.radius, a.height),
                (b.radius as f32 as f64, b.height as f32 as f64)
            );
            assert_eq!(a.centre.to_vec(), f32s(&b.centre));
        }
    }
    assert!(got.iter().any(|p| !p.obstacles.cylinders.is_empty()));
    assert_eq!(got[0].env, Some(EnvKind::Cubby));
}

#[test]
fn the_inference_layout_loads_without_cylinder_keys() {
    let robot = Robot::panda().unwrap();
    let source = ProblemSet::load(format!("{FIXTURES}/official_source.json").as_ref(), 7).unwrap();
    let got = load_problems(
        format!("{FIXTURES}/official_inference.hdf5").as_ref(),
        &robot,
    )
    .unwrap();
    assert_eq!(got.len(), 2);
    for (g, s) in got.iter().zip(&source.problems) {
        assert_eq!(g.start, f32s(&s.start));
        assert_eq!(g.goal.as_ref().unwrap(), &f32s(s.goal.as_ref().unwrap()));
        assert!(g.obstacles.cylinders.is_empty());
        assert_eq!(g.env, None, "no env_type key");
    }
}

#[test]
fn a_missing_or_malformed_dataset_is_an_error_naming_it() {
    let robot = Robot::panda().unwrap();
    let err = load_problems(
        format!("{FIXTURES}/official_missing_key.hdf5").as_ref(),
        &robot,
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("cuboid_quaternions"), "{err}");
    // Not HDF5 at all, and a truncated file.
    let bytes = std::fs::read(format!("{FIXTURES}/official_train.hdf5")).unwrap();
    assert!(official::problems(b"not an hdf5 file", &robot).is_err());
    for cut in [16, 512, bytes.len() / 2, bytes.len() - 100] {
        let r = official::problems(&bytes[..cut], &robot);
        assert!(r.is_err(), "a file cut at {cut} bytes must fail, cleanly");
    }
}

fn result(reached: Option<usize>, scene: bool, selfc: bool, pos: f64) -> ProblemResult {
    ProblemResult {
        index: 0,
        reached_at: reached,
        scene_collision: scene,
        self_collision: selfc,
        joint_limit_violation: false,
        position_error_cm: pos,
        orientation_error_deg: 2.0 * pos,
        closest_position_cm: pos / 2.0,
        states: 1 + reached.unwrap_or(70),
    }
}

#[test]
fn the_metrics_follow_the_papers_definitions() {
    // Four problems: clean success; reaches but hits the scene; reaches but
    // hits itself; never reaches (and hits the scene).
    let rs = [
        result(Some(10), false, false, 0.5),
        result(Some(20), true, false, 0.7),
        result(Some(30), false, true, 0.9),
        result(None, true, false, 12.0),
    ];
    let s = Summary::of(&rs);
    assert_eq!(s.problems, 4);
    assert_eq!(s.success_rate, 25.0, "SR counts self-collision");
    assert_eq!(s.reaching_success_rate, 75.0);
    let scr = s.scene_collision_rate_of_reached.unwrap();
    assert!(
        (scr - 100.0 / 3.0).abs() < 1e-12,
        "SCR is over the reaching problems"
    );
    assert_eq!(
        s.collision_rate, 50.0,
        "the released code's rate is over all problems"
    );
    assert_eq!(
        s.released_success_rate, 50.0,
        "the released code ignores self-collision"
    );
    assert_eq!(s.self_collision_rate, 25.0);
    assert!((s.mean_position_error_cm - 14.1 / 4.0).abs() < 1e-12);
    assert!((s.mean_closest_position_cm - 14.1 / 8.0).abs() < 1e-12);
    assert_eq!(s.mean_steps_to_reach, Some(20.0));
    // Nobody reaches: no SCR, no steps to reach.
    let none = Summary::of(&[result(None, false, false, 3.0)]);
    assert_eq!(
        (
            none.scene_collision_rate_of_reached,
            none.mean_steps_to_reach
        ),
        (None, None)
    );
}

#[test]
fn pose_errors_measure_distance_and_rotation_angle() {
    let target = DMat4::from_rotation_translation(
        glam::DQuat::from_rotation_x(0.3),
        DVec3::new(0.4, -0.2, 0.5),
    );
    let pose = target * DMat4::from_rotation_z(10f64.to_radians());
    let moved = DMat4::from_translation(DVec3::new(0.0, 0.003, 0.004)) * pose;
    let (p, a) = pose_errors(moved, target);
    assert!(
        (p - 0.005).abs() < 1e-12 && (a - 10.0).abs() < 1e-9,
        "{p} {a}"
    );
}

#[test]
fn avoid_eval_writes_the_table_json_and_csv() {
    let dir_tmp = common::TempDir::new("eval");
    let dir = dir_tmp.path().to_path_buf();
    // A tiny untrained model on every 4th robot point (512), as the demo's.
    let weights = testing::tiny_weights_file(&dir, 151);
    let out = Command::new(env!("CARGO_BIN_EXE_avoid"))
        .args([
            "eval",
            "-q",
            "--batch",
            "2",
            "--observation",
            "depth",
            "--weights",
        ])
        .arg(&weights)
        .arg("--problems")
        .arg(format!("{FIXTURES}/official_inference.hdf5"))
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("| SR — success, self-collision included (paper) |"),
        "{stdout}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("eval.json")).unwrap()).unwrap();
    let problems = json["problems"].as_array().unwrap();
    assert_eq!(problems.len(), 2);
    // The summary agrees with the per-problem rows it came from.
    let reached = problems
        .iter()
        .filter(|p| !p["reached_at"].is_null())
        .count();
    assert_eq!(
        json["summary"]["reaching_success_rate"].as_f64().unwrap(),
        50.0 * reached as f64
    );
    let csv = std::fs::read_to_string(dir.join("problems.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "a header and a row per problem");
    // A missing problems file is a clear error.
    let out = Command::new(env!("CARGO_BIN_EXE_avoid"))
        .args(["eval", "-q", "--weights"])
        .arg(&weights)
        .args(["--problems", "/nonexistent/problems.json"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/problems.json"));
}
