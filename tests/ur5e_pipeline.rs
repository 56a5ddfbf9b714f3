//! The second arm end to end (issue 22): `avoid gen` and `avoid eval` run on
//! the UR5e (6 joints, assets/ur5e), and its expert trajectories are valid
//! under an independent check — the scene spheres placed by the crate's FK
//! (itself checked against UR's DH table in tests/robot_ur5e_dh.rs) and
//! measured against the obstacles by parry3d, not by the crate's SDFs; the
//! self-collision pairs measured here from the sphere centres.
//!
//! What "valid" means mirrors src/plan/validity.rs: inside 0.95 × the real
//! limits, every scene sphere at least the run's buffer from every
//! primitive (zero-volume ones ignored), no tested self pair overlapping
//! (buffer 0). There is no floor term there (the tabletop's mount table is
//! an ordinary cuboid), so there is none here.

mod common;

use std::path::Path;
use std::sync::OnceLock;

use avoid_everything::data::expert::ExpertSet;
use avoid_everything::eval::run::{run as eval_run, EvalRun};
use avoid_everything::model::any::ModelWeights;
use avoid_everything::model::config::MpiFormerConfig;
use avoid_everything::model::weights::MpiFormerWeights;
use avoid_everything::plan::gen::{run as gen_run, GenOptions};
use avoid_everything::plan::validity::Validity;
use avoid_everything::robot::Robot;
use avoid_everything::scene::env::{generate_set, EnvKind, EnvOptions};
use avoid_everything::scene::{Obstacles, Primitive, ProblemSet};
use avoid_everything::testing;
use parry3d::math::Pose;
use parry3d::shape::SharedShape;
use rand::Rng;

/// parry works in f32: positions ~1 m round to ~1e-7 m, its GJK stops
/// within ~1e-6; the stored trajectories are f32 too. 0.1 mm covers both
/// and is far below any real violation (spheres are centimetres).
const SLACK_M: f64 = 1e-4;
/// f32 storage of joint positions (~1e-7 rad at |q| ≤ 2π).
const SLACK_RAD: f64 = 1e-6;

fn ur5e() -> &'static Robot {
    static R: OnceLock<Robot> = OnceLock::new();
    R.get_or_init(|| {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/ur5e");
        Robot::load(Some(&dir)).expect("assets/ur5e loads")
    })
}

fn quiet(_: usize, _: usize) {}

/// Our quaternion (w, x, y, z) as glam's.
fn quat(q: [f64; 4]) -> glam::Quat {
    glam::Quat::from_xyzw(q[1] as f32, q[2] as f32, q[3] as f32, q[0] as f32).normalize()
}

fn vec3(v: [f64; 3]) -> glam::Vec3 {
    glam::Vec3::new(v[0] as f32, v[1] as f32, v[2] as f32)
}

/// The scene as parry shapes and poses. Zero-volume primitives (padding
/// rows) are no obstacle, as `Obstacles::primitives` has it.
fn parry_scene(o: &Obstacles) -> Vec<(Pose, SharedShape)> {
    let mut out = Vec::new();
    for c in &o.cuboids {
        if Primitive::Cuboid(*c).is_zero_volume() {
            continue;
        }
        let h = c.dims.map(|d| d as f32 / 2.0);
        out.push((
            Pose::from_parts(vec3(c.centre), quat(c.quaternion)),
            SharedShape::cuboid(h[0], h[1], h[2]),
        ));
    }
    for c in &o.cylinders {
        if Primitive::Cylinder(*c).is_zero_volume() {
            continue;
        }
        // parry's cylinder axis is local y; ours is local z: rotate y onto z.
        let rot = quat(c.quaternion) * glam::Quat::from_rotation_x(std::f32::consts::FRAC_PI_2);
        out.push((
            Pose::from_parts(vec3(c.centre), rot),
            SharedShape::cylinder(c.height as f32 / 2.0, c.radius as f32),
        ));
    }
    out
}

/// The independent measure of one state: the smallest parry distance of a
/// scene sphere to a primitive (0 when they touch or overlap), and the
/// smallest gap |c_a − c_b| − r_a − r_b over the tested self pairs.
fn clearances(robot: &Robot, scene: &[(Pose, SharedShape)], q: &[f64]) -> (f64, f64) {
    let frames = robot.fk(q).expect("FK inside the real limits");
    let mut scene_min = f64::INFINITY;
    for s in &robot.spheres.scene {
        let c = frames[s.frame].transform_point3(s.centre);
        let ball = SharedShape::ball(s.radius as f32);
        let at = Pose::from_translation(glam::Vec3::new(c.x as f32, c.y as f32, c.z as f32));
        for (pose, shape) in scene {
            let d = parry3d::query::distance(&at, &*ball, pose, &**shape)
                .expect("ball against cuboid or cylinder is supported")
                .distance as f64;
            scene_min = scene_min.min(d);
        }
    }
    let world: Vec<_> = robot
        .spheres
        .self_spheres
        .iter()
        .map(|s| frames[s.frame].transform_point3(s.centre))
        .collect();
    let mut self_min = f64::INFINITY;
    for &(i, j) in &robot.spheres.self_pairs {
        let (a, b) = (i as usize, j as usize);
        let r = robot.spheres.self_spheres[a].radius + robot.spheres.self_spheres[b].radius;
        self_min = self_min.min(world[a].distance(world[b]) - r);
    }
    (scene_min, self_min)
}

/// Inside 0.95 × the real limits (both bounds scaled, as the crate defines
/// the planning limits), with `slack`.
fn in_planning_limits(robot: &Robot, q: &[f64], slack: f64) -> bool {
    let s = robot.planning_limit_scale;
    q.len() == robot.dof()
        && q.iter().enumerate().all(|(j, &v)| {
            v >= robot.real_limits.lower[j] * s - slack
                && v <= robot.real_limits.upper[j] * s + slack
        })
}

#[test]
fn the_independent_check_agrees_with_validity_away_from_the_boundary() {
    // The check below must be able to fail: on random states of a real
    // tabletop scene it agrees with the crate's Validity wherever the
    // clearance is not within the slack of the threshold, and it meets both
    // verdicts often enough to mean something.
    let robot = ur5e();
    let problems = generate_set(
        robot,
        EnvKind::Tabletop,
        3,
        1,
        &EnvOptions::default(),
        &|| {},
    )
    .unwrap();
    let obstacles = &problems[0].obstacles;
    let scene = parry_scene(obstacles);
    let buffer = 0.005;
    let v = Validity::new(robot, obstacles, buffer);
    let limits = robot.planning_limits();
    let mut rng = testing::rng(22);
    let (mut valid, mut invalid) = (0, 0);
    for _ in 0..400 {
        let q: Vec<f64> = (0..robot.dof())
            .map(|j| rng.random_range(limits.lower[j]..limits.upper[j]))
            .collect();
        let (scene_min, self_min) = clearances(robot, &scene, &q);
        let margin = (scene_min - buffer).min(self_min);
        if margin.abs() < SLACK_M {
            continue;
        }
        assert_eq!(
            margin > 0.0,
            v.is_valid(&q),
            "{q:?}: scene clearance {scene_min}, self gap {self_min}"
        );
        if margin > 0.0 {
            valid += 1
        } else {
            invalid += 1
        }
    }
    assert!(
        valid >= 20 && invalid >= 20,
        "{valid} valid, {invalid} invalid"
    );
    eprintln!("independent check vs Validity: {valid} valid, {invalid} invalid, all agreeing");
}

#[test]
fn gen_on_the_ur5e_makes_valid_expert_trajectories() {
    let robot = ur5e();
    assert_eq!(robot.dof(), 6);
    let dir = common::TempDir::unmade("ur5e-gen");
    // Two candidates per set and a short RRT* budget, as tests/gen.rs.
    let mut opts = GenOptions::new(EnvKind::Tabletop, 1, 22);
    opts.set_size = 2;
    opts.expert.rrt_star.max_iterations = 800;
    let s = gen_run(robot, &opts, &dir, &quiet).unwrap();
    assert_eq!((s.scenes, s.resumed), (1, 0));
    let rejected = s.counts.no_plan + s.counts.too_long + s.counts.invalid_sample;
    assert_eq!(s.counts.problems, 2 * (s.counts.pairs - rejected));
    assert!(
        s.counts.problems > 0,
        "no UR5e problem survived: {:?}",
        s.counts
    );
    let set = ExpertSet::read(&s.output, robot).unwrap();
    assert_eq!(set.len(), s.counts.problems);
    assert_eq!(set.len() % 2, 0, "two problems per pair");

    let (mut samples, mut scene_min, mut self_min) = (0usize, f64::INFINITY, f64::INFINITY);
    for (i, t) in set.trajectories.iter().enumerate() {
        assert!(
            t.len() >= 2 && t.len() <= 60,
            "problem {i}: {} samples",
            t.len()
        );
        assert_eq!(set.env[i], Some(EnvKind::Tabletop));
        let scene = parry_scene(&set.obstacles[i]);
        assert!(!scene.is_empty(), "problem {i}: a tabletop has tables");
        for (k, q) in t.iter().enumerate() {
            assert_eq!(q.len(), 6, "problem {i}: sample {k} has {} joints", q.len());
            assert!(
                in_planning_limits(robot, q, SLACK_RAD),
                "problem {i}: sample {k} {q:?} outside 0.95 × the real limits"
            );
            let (sc, sf) = clearances(robot, &scene, q);
            assert!(
                sc >= opts.buffer - SLACK_M,
                "problem {i}: sample {k} {q:?}: a sphere {sc} m from an obstacle (buffer {})",
                opts.buffer
            );
            assert!(
                sf >= -SLACK_M,
                "problem {i}: sample {k} {q:?}: self spheres overlap by {} m",
                -sf
            );
            scene_min = scene_min.min(sc);
            self_min = self_min.min(sf);
            samples += 1;
        }
        // The time parametrisation's limits at 0.055 s.
        common::assert_within_speed_limits(
            t,
            &robot.velocity_limits,
            &robot.acceleration_limits,
            i,
        );
    }
    // Each pair: one scene, the second problem the first one reversed.
    for (k, p) in set.trajectories.chunks(2).enumerate() {
        assert_eq!(set.obstacles[2 * k], set.obstacles[2 * k + 1], "pair {k}");
        assert_eq!(
            p[0][0],
            *p[1].last().unwrap(),
            "pair {k}: ends at the start"
        );
        assert_eq!(
            *p[0].last().unwrap(),
            p[1][0],
            "pair {k}: starts at the goal"
        );
    }
    eprintln!(
        "UR5e gen: {} problems, {samples} samples; smallest sphere–obstacle distance {scene_min:.5} m \
         (buffer {}), smallest self gap {self_min:.5} m",
        set.len(),
        opts.buffer
    );
}

#[test]
fn eval_on_the_ur5e_runs_a_six_joint_model_and_refuses_a_seven_joint_one() {
    let robot = ur5e();
    let dir = common::TempDir::new("ur5e-eval");
    // Three problems in batches of two: the second batch is a partial one.
    let problems = generate_set(
        robot,
        EnvKind::Tabletop,
        7,
        3,
        &EnvOptions::default(),
        &|| {},
    )
    .unwrap();
    for (i, p) in problems.iter().enumerate() {
        assert_eq!(p.start.len(), 6, "problem {i}");
        let (sc, sf) = clearances(robot, &parry_scene(&p.obstacles), &p.start);
        assert!(
            sc > 0.0 && sf >= -SLACK_M,
            "problem {i}: start in collision ({sc}, {sf})"
        );
    }
    let problems_path = dir.join("problems.json");
    ProblemSet::new(problems.clone())
        .save(&problems_path)
        .unwrap();

    // A fresh tiny MπFormer of six joints, through its file and back.
    let config = MpiFormerConfig {
        dof: 6,
        ..testing::tiny_config()
    };
    let fresh = MpiFormerWeights::random(config, &mut testing::rng(22)).unwrap();
    let weights_path = dir.join("ur5e.safetensors");
    std::fs::write(&weights_path, fresh.to_safetensors().unwrap()).unwrap();
    let w = ModelWeights::from_safetensors(&std::fs::read(&weights_path).unwrap(), None).unwrap();
    let out = dir.join("out");
    let gpu = testing::host();
    let mut last = (0, 0);
    let (tables, written) = eval_run(
        gpu,
        &EvalRun {
            robot,
            weights: &w,
            weights_path: &weights_path,
            problems: &problems_path,
            batch: 2,
            out: &out,
            observation_seed: 0,
            depth: false,
        },
        &mut |_, done, total| last = (done, total),
    )
    .unwrap();
    assert!(last.1 > 0 && last.0 == last.1, "progress ended at {last:?}");
    assert_eq!(tables.len(), 1, "fully observed only");
    let e = &tables[0].evaluation;
    assert_eq!((e.results.len(), e.outcomes.len()), (3, 3));
    for (i, (o, p)) in e.outcomes.iter().zip(&problems).enumerate() {
        let first = o.trajectory.first().expect("the start is a state");
        let end = o.trajectory.last().unwrap();
        assert_eq!((first.len(), end.len()), (6, 6), "problem {i}");
        assert!(end.iter().all(|v| v.is_finite()), "problem {i}: {end:?}");
        // Rolled out from its own start (f32 on the device).
        for (a, b) in first.iter().zip(&p.start) {
            assert!((a - b).abs() < 1e-5, "problem {i}: starts at {first:?}");
        }
        assert_eq!(e.results[i].index, i);
    }
    for name in ["eval.md", "eval.json", "problems.csv"] {
        let path = out.join(name);
        assert!(written.contains(&path), "{name} not reported");
        assert!(std::fs::metadata(&path).unwrap().len() > 0, "{name} empty");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("eval.json")).unwrap()).unwrap();
    assert_eq!(json["problems"].as_array().unwrap().len(), 3);
    let csv = std::fs::read_to_string(out.join("problems.csv")).unwrap();
    assert_eq!(csv.lines().count(), 4, "a header and a row per problem");

    // The Panda's seven joints on this arm: refused, by the joint counts,
    // before anything is written.
    let seven = ModelWeights::MpiFormer(
        MpiFormerWeights::random(testing::tiny_config(), &mut testing::rng(23)).unwrap(),
    );
    let refused_out = dir.join("refused");
    let err = eval_run(
        gpu,
        &EvalRun {
            robot,
            weights: &seven,
            weights_path: Path::new("panda.safetensors"),
            problems: &problems_path,
            batch: 2,
            out: &refused_out,
            observation_seed: 0,
            depth: false,
        },
        &mut |_, _, _| {},
    )
    .err()
    .expect("a 7-joint model is refused on the UR5e");
    let msg = err.to_string();
    assert!(
        msg.contains("6 arm joints") && msg.contains("7 joints"),
        "{msg}"
    );
    assert!(!refused_out.join("eval.md").exists());
}
