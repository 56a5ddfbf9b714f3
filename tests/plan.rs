//! The planner's validity checker against the collision reference, and the
//! planners with the post-processing on generated problems: valid motions,
//! the right endpoints, determinism, RRT* never longer than its seed, and
//! smoothed trajectories that are valid, within the Panda's limits and
//! exact at both ends.

use avoid_everything::plan::bspline::smooth_bspline;
use avoid_everything::plan::expert::{expert_pair, ExpertOptions};
use avoid_everything::plan::shortcut::{length, shortcut};
use avoid_everything::plan::smooth::TIMESTEP_S;
use avoid_everything::plan::validity::{Validity, MOTION_RESOLUTION_RAD, PLANNING_BUFFER_M};
use avoid_everything::plan::{rrt_connect, rrt_star, RrtOptions, RrtStarOptions};
use avoid_everything::robot::Robot;
use avoid_everything::scene::collision::{cpu, CollisionRule};
use avoid_everything::scene::env::cubby::CubbyParams;
use avoid_everything::scene::env::{generate_set, tabletop, EnvKind, EnvOptions};
use avoid_everything::scene::Obstacles;
use avoid_everything::testing;
use rand::Rng;

fn agrees_with_the_reference(scene: &Obstacles, rng: &mut impl Rng) {
    let robot = Robot::panda().unwrap();
    let v = Validity::new(&robot, scene, PLANNING_BUFFER_M);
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
        let c = cpu::check(&robot, scene, &q, CollisionRule::PLANNING).unwrap();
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
fn validity_agrees_with_the_collision_reference() {
    let mut rng = testing::rng(211);
    agrees_with_the_reference(&CubbyParams::sample(&mut rng).obstacles(), &mut rng);
    // A tabletop: cylinders and rotated boxes.
    let (scene, _) = (0..50)
        .find_map(|_| tabletop::sample_scene(&mut rng).filter(|(s, _)| !s.cylinders.is_empty()))
        .expect("a tabletop with a cylinder");
    agrees_with_the_reference(&scene, &mut rng);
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
        let cut = smooth_bspline(&v, &plan.path);
        assert_eq!((&cut[0], cut.last().unwrap()), (&p.start, goal));
        for path in [&short, &cut] {
            for w in path.windows(2) {
                let valid = Validity::interpolate(&w[0], &w[1], MOTION_RESOLUTION_RAD)
                    .iter()
                    .all(|q| v.is_valid(q));
                assert!(
                    valid,
                    "problem {i}: post-processing through an invalid state"
                );
            }
        }
    }
    assert!(
        solved >= 5,
        "RRT-Connect solved {solved} of 6 generated problems"
    );
}

#[test]
fn rrt_star_is_valid_deterministic_and_never_longer_than_its_seed() {
    let robot = Robot::panda().unwrap();
    let opts = EnvOptions::default();
    let mut problems = generate_set(&robot, EnvKind::Cubby, 41, 2, &opts, &|| {}).unwrap();
    problems.extend(generate_set(&robot, EnvKind::Tabletop, 42, 2, &opts, &|| {}).unwrap());
    let (mut shorter, mut solved) = (0, 0);
    for (i, p) in problems.iter().enumerate() {
        let v = Validity::new(&robot, &p.obstacles, PLANNING_BUFFER_M);
        let goal = p.goal.as_ref().unwrap();
        let so = RrtStarOptions {
            seed: i as u64,
            max_iterations: 1500,
            ..RrtStarOptions::default()
        };
        let Some(plan) = rrt_star(&v, &p.start, goal, &so) else {
            continue;
        };
        solved += 1;
        assert_eq!((&plan.path[0], plan.path.last().unwrap()), (&p.start, goal));
        for w in plan.path.windows(2) {
            assert!(v.motion_valid(&w[0], &w[1]), "problem {i}: an invalid edge");
        }
        assert_eq!(rrt_star(&v, &p.start, goal, &so).unwrap().path, plan.path);
        // Seeded with RRT-Connect's path (same seed and range): never longer.
        let ro = RrtOptions {
            seed: i as u64,
            range: so.range,
            ..RrtOptions::default()
        };
        let first = rrt_connect(&v, &p.start, goal, &ro).unwrap();
        let (a, b) = (length(&plan.path), length(&first.path));
        assert!(
            a <= b + 1e-9,
            "problem {i}: RRT* {a} longer than RRT-Connect {b}"
        );
        if a < b - 1e-6 {
            shorter += 1;
        }
    }
    assert!(solved >= 3, "RRT* solved {solved} of 4");
    assert!(shorter >= 1, "RRT* improved none of {solved} paths");
}

/// The checks every stored trajectory must pass.
fn assert_good_trajectory(v: &Validity, t: &[Vec<f64>], start: &[f64], goal: &[f64], what: &str) {
    assert!(t.len() >= 2 && t.len() <= 60, "{what}: {} samples", t.len());
    assert_eq!(&t[0], start, "{what}: starts elsewhere");
    let end_error = t
        .last()
        .unwrap()
        .iter()
        .zip(goal)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(
        end_error < 1e-9,
        "{what}: ends {end_error} rad from the goal"
    );
    for (k, q) in t.iter().enumerate() {
        assert!(v.is_valid(q), "{what}: sample {k} invalid");
    }
    let h = TIMESTEP_S;
    for w in t.windows(2) {
        for (j, limit) in v.velocity_limits.iter().enumerate() {
            let vel = (w[1][j] - w[0][j]).abs() / h;
            assert!(
                vel <= limit * (1.0 + 1e-6),
                "{what}: joint {j} at {vel} rad/s"
            );
        }
    }
    for w in t.windows(3) {
        for (j, &limit) in v.acceleration_limits.iter().enumerate() {
            let acc = (w[2][j] - 2.0 * w[1][j] + w[0][j]).abs() / (h * h);
            assert!(
                acc <= limit * (1.0 + 1e-6),
                "{what}: joint {j} at {acc} rad/s² (limit {limit})"
            );
        }
    }
}

#[test]
fn expert_pairs_are_valid_within_limits_and_exact_at_both_ends() {
    let robot = Robot::panda().unwrap();
    let opts = EnvOptions::default();
    let mut problems = generate_set(&robot, EnvKind::Cubby, 51, 3, &opts, &|| {}).unwrap();
    problems.extend(generate_set(&robot, EnvKind::Tabletop, 52, 3, &opts, &|| {}).unwrap());
    let mut expert = ExpertOptions::default();
    expert.rrt_star.max_iterations = 1500;
    let mut accepted = 0;
    for (i, p) in problems.iter().enumerate() {
        let v = Validity::new(&robot, &p.obstacles, PLANNING_BUFFER_M);
        let goal = p.goal.as_ref().unwrap();
        match expert_pair(&v, &p.start, goal, &expert, i as u64) {
            Ok([forward, backward]) => {
                accepted += 1;
                assert_good_trajectory(
                    &v,
                    &forward,
                    &p.start,
                    goal,
                    &format!("problem {i} forward"),
                );
                assert_good_trajectory(
                    &v,
                    &backward,
                    goal,
                    &p.start,
                    &format!("problem {i} reversed"),
                );
                assert_eq!(
                    expert_pair(&v, &p.start, goal, &expert, i as u64),
                    Ok([forward, backward]),
                    "problem {i}: not reproducible"
                );
            }
            Err(r) => eprintln!("problem {i}: rejected ({r:?})"),
        }
    }
    assert!(accepted >= 4, "{accepted} of 6 pairs accepted");
}
