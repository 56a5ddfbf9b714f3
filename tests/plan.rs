//! The planner's validity checker against the collision reference, and
//! RRT-Connect + the shortcut pass on generated problems: valid motions,
//! the right endpoints, determinism.

use avoid_everything::plan::shortcut::{length, shortcut, SHORTCUT_RESOLUTION_RAD};
use avoid_everything::plan::validity::{Validity, MOTION_RESOLUTION_RAD, PLANNING_BUFFER_M};
use avoid_everything::plan::{rrt_connect, RrtOptions};
use avoid_everything::robot::Robot;
use avoid_everything::scene::collision::{cpu, CollisionRule};
use avoid_everything::scene::env::cubby::CubbyParams;
use avoid_everything::scene::env::{generate_set, EnvKind, EnvOptions};
use avoid_everything::testing;
use rand::Rng;

#[test]
fn validity_agrees_with_the_collision_reference() {
    let robot = Robot::panda().unwrap();
    let mut rng = testing::rng(211);
    let scene = CubbyParams::sample(&mut rng).obstacles();
    let v = Validity::new(&robot, &scene, PLANNING_BUFFER_M);
    let limits = robot.planning_limits();
    let (mut valid, mut invalid) = (0, 0);
    for _ in 0..3000 {
        // Slightly beyond the planning limits too.
        let q: Vec<f64> = (0..7)
            .map(|j| {
                let (lo, hi) = (limits.lower[j], limits.upper[j]);
                let pad = 0.05 * (hi - lo);
                rng.random_range(lo - pad..hi + pad)
            })
            .collect();
        let c = cpu::check(&robot, &scene, &q, CollisionRule::PLANNING).unwrap();
        let inside = (0..7).all(|j| q[j] >= limits.lower[j] && q[j] <= limits.upper[j]);
        let want = inside && !c.scene_collision && !c.self_collision;
        assert_eq!(v.is_valid(&q), want, "{q:?}: {c:?}, inside {inside}");
        if want {
            valid += 1;
        } else {
            invalid += 1;
        }
    }
    assert!(
        valid > 100 && invalid > 100,
        "both kinds exercised: {valid} valid, {invalid} invalid"
    );
}

#[test]
fn rrt_connect_and_shortcuts_give_valid_paths_between_the_endpoints() {
    let robot = Robot::panda().unwrap();
    let opts = EnvOptions::default();
    let mut problems = generate_set(&robot, EnvKind::Cubby, 31, 3, &opts, &|| {}).unwrap();
    problems.extend(generate_set(&robot, EnvKind::Tabletop, 32, 3, &opts, &|| {}).unwrap());
    let mut solved = 0;
    for (i, p) in problems.iter().enumerate() {
        let v = Validity::new(&robot, &p.obstacles, PLANNING_BUFFER_M);
        let goal = p.goal.as_ref().unwrap();
        let ro = RrtOptions {
            seed: i as u64,
            ..RrtOptions::default()
        };
        let Some(plan) = rrt_connect(&v, &p.start, goal, &ro) else {
            continue;
        };
        solved += 1;
        assert_eq!(&plan.path[0], &p.start);
        assert_eq!(plan.path.last().unwrap(), goal);
        for w in plan.path.windows(2) {
            for q in Validity::interpolate(&w[0], &w[1], MOTION_RESOLUTION_RAD) {
                assert!(v.is_valid(&q), "problem {i}: an invalid state on the path");
            }
        }
        // Deterministic for a seed.
        assert_eq!(
            rrt_connect(&v, &p.start, goal, &ro).unwrap().path,
            plan.path
        );
        let short = shortcut(&v, &plan.path, 7);
        assert_eq!((&short[0], short.last().unwrap()), (&p.start, goal));
        assert!(length(&short) <= length(&plan.path) + 1e-12);
        // Shortcuts are checked at the released pass's 0.1 rad step.
        for w in short.windows(2) {
            let valid = Validity::interpolate(&w[0], &w[1], SHORTCUT_RESOLUTION_RAD)
                .iter()
                .all(|q| v.is_valid(q));
            assert!(valid, "problem {i}: a shortcut through an invalid state");
        }
    }
    assert!(
        solved >= 5,
        "RRT-Connect solved {solved} of 6 generated problems"
    );
}
