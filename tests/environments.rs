//! Generated scenes: reproducible from the seed, and every start and target
//! satisfies the official margins (5 mm scene buffer strict, no self
//! collision, 0.95 × Real limits; the gripper alone at the target clear by 5 mm).

use avoid_everything::robot::ik::pose_error;
use avoid_everything::robot::Robot;
use avoid_everything::scene::collision::{cpu, CollisionRule};
use avoid_everything::scene::env::candidates::gripper_clear;
use avoid_everything::scene::env::{generate, EnvKind, EnvOptions};
use avoid_everything::scene::ProblemSet;

/// Fewer IK retries than the official 1000 keep the test quick; the checks are the same.
const OPTS: EnvOptions = EnvOptions {
    ik_retries: 150,
    pose_samples: 100,
    max_environments: 50,
};

fn check_problems(kind: EnvKind, seed: u64, n: u64) {
    let robot = Robot::panda().unwrap();
    let limits = robot.planning_limits();
    let started = std::time::Instant::now();
    let problems: Vec<_> = (0..n)
        .map(|i| generate(&robot, kind, seed, i, &OPTS).unwrap())
        .collect();
    println!(
        "{n} {kind} problems in {:.2} s",
        started.elapsed().as_secs_f64()
    );
    for p in &problems {
        let rule = CollisionRule::PLANNING;
        let r = cpu::check(&robot, &p.obstacles, &p.start, rule).unwrap();
        assert!(
            !r.scene_collision && !r.self_collision && r.scene_clearance >= 0.005,
            "start: {r:?}"
        );
        assert!(limits.contains(&p.start));
        let goal = p.goal.as_ref().unwrap();
        let g = cpu::check(&robot, &p.obstacles, goal, rule).unwrap();
        assert!(!g.scene_collision && !g.self_collision, "goal: {g:?}");
        let target = p.target.matrix();
        let (dp, dr) = pose_error(robot.target_pose(goal).unwrap(), target);
        assert!(
            dp.length() < 1e-5 && dr.length() < 1e-4,
            "goal does not reach the target: {dp:?} {dr:?}"
        );
        assert!(gripper_clear(&robot, &p.obstacles, target, 0.005));
        match kind {
            EnvKind::Cubby => {
                assert!(p.obstacles.cuboids.len() == 8 && p.obstacles.cylinders.is_empty())
            }
            EnvKind::Tabletop => assert!(
                (5..=16).contains(&p.obstacles.len()),
                "{} obstacles",
                p.obstacles.len()
            ),
        }
    }
    // Reproducible: the same seed and index give the same problem.
    assert_eq!(generate(&robot, kind, seed, 1, &OPTS).unwrap(), problems[1]);
    assert_ne!(problems[0], problems[1]);
    // And they survive the file format.
    let set = ProblemSet::new(problems);
    let back = ProblemSet::from_json(&serde_json::to_string(&set).unwrap(), 7).unwrap();
    assert_eq!(back, set);
}

#[test]
fn cubby_problems_are_valid_and_reproducible() {
    check_problems(EnvKind::Cubby, 7, 3);
}

#[test]
fn tabletop_problems_are_valid_and_reproducible() {
    check_problems(EnvKind::Tabletop, 8, 3);
}

#[test]
fn malformed_problem_files_are_refused_with_the_reason() {
    let bad_format = r#"{"format": "other", "problems": []}"#;
    assert!(ProblemSet::from_json(bad_format, 7)
        .unwrap_err()
        .to_string()
        .contains("format"));
    let short_start = r#"{"format": "avoid-everything/problems/1", "problems": [
        {"obstacles": {"cuboids": [], "cylinders": []}, "start": [0, 0], "target": {"position": [0.5, 0, 0.5], "quaternion": [1, 0, 0, 0]}}]}"#;
    let err = ProblemSet::from_json(short_start, 7).unwrap_err();
    assert!(
        err.to_string().contains("problem 0") && err.to_string().contains("start"),
        "{err}"
    );
    let bad_quat = r#"{"format": "avoid-everything/problems/1", "problems": [
        {"obstacles": {"cuboids": [], "cylinders": []}, "start": [0,0,0,-1,0,1,0], "target": {"position": [0.5, 0, 0.5], "quaternion": [2, 0, 0, 0]}}]}"#;
    assert!(ProblemSet::from_json(bad_quat, 7)
        .unwrap_err()
        .to_string()
        .contains("norm"));
    let neg = r#"{"format": "avoid-everything/problems/1", "problems": [
        {"obstacles": {"cuboids": [{"centre": [0,0,0], "dims": [1,-1,1], "quaternion": [1,0,0,0]}], "cylinders": []}, "start": [0,0,0,-1,0,1,0], "target": {"position": [0.5, 0, 0.5], "quaternion": [1, 0, 0, 0]}}]}"#;
    assert!(ProblemSet::from_json(neg, 7)
        .unwrap_err()
        .to_string()
        .contains("negative"));
    let missing = std::path::Path::new("/nonexistent/problems.json");
    assert!(ProblemSet::load(missing, 7)
        .unwrap_err()
        .to_string()
        .contains("/nonexistent/problems.json"));
}
