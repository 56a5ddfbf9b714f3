//! IK: FK(IK(pose)) = pose on random reachable poses (FK of random
//! configurations inside 0.95 × Real, some pressed against the limits), with
//! the success rate printed and bounded below.

use avoid_everything::robot::ik::{pose_error, random_configuration};
use avoid_everything::robot::Robot;
use avoid_everything::testing;
use rand::Rng;

#[test]
fn ik_reproduces_reachable_poses_including_near_the_limits() {
    let robot = Robot::panda().unwrap();
    let limits = robot.planning_limits();
    let mut rng = testing::rng(51);
    let (mut solved, n) = (0, 120);
    for i in 0..n {
        let mut q = random_configuration(&limits, &mut rng);
        if i % 3 == 0 {
            // Press two joints to within 1 % of a bound.
            for _ in 0..2 {
                let j = rng.random_range(0..6);
                let span = limits.upper[j] - limits.lower[j];
                q[j] = if rng.random::<bool>() {
                    limits.upper[j] - 0.01 * span
                } else {
                    limits.lower[j] + 0.01 * span
                };
            }
        }
        let target = robot.target_pose(&q).unwrap();
        // The true q7 guarantees that a solution exists.
        if let Some(sol) = robot.ik(target, q[6], &limits, 20, &mut rng) {
            solved += 1;
            assert!(limits.contains(&sol), "{sol:?}");
            let (dp, dr) = pose_error(robot.target_pose(&sol).unwrap(), target);
            assert!(
                dp.length() < 1e-5 && dr.length() < 1e-4,
                "pose {i}: {dp:?} {dr:?}"
            );
        }
    }
    let rate = solved as f64 / n as f64;
    println!(
        "IK success rate with the true q7, 20 seeds: {:.1} % ({solved}/{n})",
        100.0 * rate
    );
    assert!(rate >= 0.95, "IK success rate {rate}");
}

#[test]
fn unreachable_poses_fail_cleanly() {
    let robot = Robot::panda().unwrap();
    let limits = robot.planning_limits();
    let mut rng = testing::rng(52);
    let far = glam::DMat4::from_translation(glam::DVec3::new(2.0, 0.0, 0.5));
    assert!(robot.ik(far, 0.0, &limits, 5, &mut rng).is_none());
    let none = robot
        .collision_free_ik(far, &limits, 3, None, &mut rng, |_| Ok(true))
        .unwrap();
    assert!(none.is_none());
}

#[test]
fn collision_free_ik_respects_the_acceptance_test_and_picks_the_nearest() {
    let robot = Robot::panda().unwrap();
    let limits = robot.planning_limits();
    let mut rng = testing::rng(53);
    let target = robot.target_pose(&robot.neutral).unwrap();
    let mut calls = 0;
    // Refuse every solution with joint 1 > 0: the answer must have joint 1 ≤ 0.
    let q = robot
        .collision_free_ik(target, &limits, 200, None, &mut rng, |q| {
            calls += 1;
            Ok(q[0] <= 0.0)
        })
        .unwrap()
        .expect("a solution with joint 1 ≤ 0");
    assert!(q[0] <= 0.0 && calls >= 1);
    let near = robot
        .collision_free_ik(target, &limits, 100, Some(&robot.neutral), &mut rng, |_| {
            Ok(true)
        })
        .unwrap()
        .unwrap();
    let d: f64 = near
        .iter()
        .zip(&robot.neutral)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(
        d < 0.3,
        "nearest solution is {d} rad from neutral: {near:?}"
    );
}
