//! Data generation end to end on small runs: every stored sample valid and
//! within the limits, scenes identical whichever shard makes them, resume
//! that redoes nothing and changes no byte, the official layout (checked
//! with h5py when it is installed), merge and scene-disjoint splits.

mod common;

use std::path::Path;

use avoid_everything::data::expert::ExpertSet;
use avoid_everything::plan::gen::split::{merge, scenes, split};
use avoid_everything::plan::gen::{run, GenOptions, Shard};
use avoid_everything::plan::validity::Validity;
use avoid_everything::robot::Robot;
use avoid_everything::scene::env::EnvKind;
use avoid_everything::scene::{Cuboid, Cylinder, Obstacles};

/// A scratch folder, not made (`avoid gen` makes its own), removed on drop.
fn dir(name: &str) -> common::TempDir {
    common::TempDir::unmade(&format!("gen-{name}"))
}

/// Two candidates per set and a short RRT* budget: a scene in seconds.
fn small(env: EnvKind, scenes: u64, seed: u64) -> GenOptions {
    let mut o = GenOptions::new(env, scenes, seed);
    o.set_size = 2;
    o.expert.rrt_star.max_iterations = 800;
    o
}

fn quiet(_: usize, _: usize) {}

/// Every stored problem: valid samples with the buffer, within the velocity
/// and acceleration limits at 0.055 s, and the pair's second problem the
/// first one's goal → start.
fn check_problems(robot: &Robot, set: &ExpertSet, buffer: f64) {
    assert!(!set.is_empty());
    assert_eq!(set.len() % 2, 0, "two problems per pair");
    for (i, t) in set.trajectories.iter().enumerate() {
        let v = Validity::new(robot, &set.obstacles[i], buffer);
        assert!(
            t.len() >= 2 && t.len() <= 60,
            "problem {i}: {} samples",
            t.len()
        );
        for (k, q) in t.iter().enumerate() {
            assert!(v.is_valid(q), "problem {i}: sample {k} invalid");
        }
        common::assert_within_speed_limits(t, &v.velocity_limits, &v.acceleration_limits, i);
    }
    for p in set.trajectories.chunks(2) {
        assert_eq!(
            p[0][0],
            *p[1].last().unwrap(),
            "reversed problem ends at the start"
        );
        assert_eq!(
            *p[0].last().unwrap(),
            p[1][0],
            "reversed problem starts at the goal"
        );
    }
}

fn bytes(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn runs_are_valid_shard_independent_and_resume_without_changes() {
    let robot = Robot::panda().unwrap();
    let opts = small(EnvKind::Tabletop, 2, 5);
    let whole = dir("whole");
    let s = run(&robot, &opts, &whole, &quiet).unwrap();
    assert_eq!((s.scenes, s.resumed), (2, 0));
    // Tabletop sets hold n + 1 = 3 candidates: 9 pairs a scene.
    assert_eq!(s.counts.pairs, 18);
    let rejected = s.counts.no_plan + s.counts.too_long + s.counts.invalid_sample;
    assert_eq!(s.counts.problems, 2 * (s.counts.pairs - rejected));
    let set = ExpertSet::read(&s.output, &robot).unwrap();
    assert_eq!(set.len(), s.counts.problems);
    check_problems(&robot, &set, opts.buffer);

    // Shards make the same scenes, byte for byte.
    let (mut shard_files, mut shard_dirs) = (Vec::new(), Vec::new());
    for i in 0..2 {
        let d = dir(&format!("shard{i}"));
        let o = GenOptions {
            shard: Shard { index: i, count: 2 },
            ..opts
        };
        let r = run(&robot, &o, &d, &quiet).unwrap();
        assert_eq!(r.scenes, 1);
        assert!(r.output.ends_with(format!("shard_{i}_of_2.hdf5")));
        let name = format!("scenes/scene_{i:07}.hdf5");
        assert_eq!(bytes(&d.join(&name)), bytes(&whole.join(&name)), "{name}");
        shard_files.push(r.output);
        shard_dirs.push(d);
    }
    let merged = whole.join("merged.hdf5");
    assert_eq!(merge(&robot, &shard_files, &merged).unwrap(), set.len());
    assert_eq!(
        bytes(&merged),
        bytes(&s.output),
        "two scenes: shard order is scene order"
    );

    // A finished run resumes to the same bytes; so does one that lost a scene.
    let before = bytes(&s.output);
    let again = run(&robot, &opts, &whole, &quiet).unwrap();
    assert_eq!(again.resumed, 2);
    assert_eq!(bytes(&again.output), before);
    std::fs::remove_file(whole.join("scenes/scene_0000001.json")).unwrap();
    std::fs::remove_file(&s.output).unwrap();
    let redone = run(&robot, &opts, &whole, &quiet).unwrap();
    assert_eq!(redone.resumed, 1);
    assert_eq!(bytes(&redone.output), before);

    // Other options in the same directory: a typed error, nothing touched.
    let err = run(&robot, &small(EnvKind::Tabletop, 2, 6), &whole, &quiet).unwrap_err();
    assert!(err.to_string().contains("other options"), "{err}");
    assert_eq!(bytes(&redone.output), before);

    // The layout as libhdf5 sees it.
    h5py_check(&s.output, set.len());
}

#[test]
fn cubby_and_neutral_scenes() {
    let robot = Robot::panda().unwrap();
    let d = dir("cubby");
    let s = run(&robot, &small(EnvKind::Cubby, 1, 8), &d, &quiet).unwrap();
    // Cubby sets hold n = 2 candidates: 4 pairs.
    assert_eq!(s.counts.pairs, 4);
    let set = ExpertSet::read(&s.output, &robot).unwrap();
    assert!(set.env.iter().all(|&e| e == Some(EnvKind::Cubby)));
    assert!(set
        .obstacles
        .iter()
        .all(|o| o.cuboids.len() == 8 && o.cylinders.is_empty()));
    check_problems(&robot, &set, 0.005);
    h5py_check(&s.output, set.len());

    let d2 = dir("neutral");
    // Two scenes: objects near the arm can rule out every neutral candidate of one.
    let mut o = small(EnvKind::Tabletop, 2, 9);
    o.neutral = true;
    let s = run(&robot, &o, &d2, &quiet).unwrap();
    // Up to n = 2 neutral candidates × (3 of each set of 3) per scene.
    assert!(
        s.counts.pairs > 0 && s.counts.pairs <= 24 && s.counts.pairs.is_multiple_of(6),
        "{:?}",
        s.counts
    );
    let set = ExpertSet::read(&s.output, &robot).unwrap();
    check_problems(&robot, &set, 0.005);
    let neutral = &robot.neutral;
    // One end of every pair is a neutral candidate: NEUTRAL + U(0, 0.25).
    for p in set.trajectories.chunks(2) {
        let q = &p[0][0];
        assert!(
            q.iter()
                .zip(neutral)
                .all(|(a, b)| a - b >= -1e-6 && a - b < 0.25 + 1e-6),
            "{q:?} is not a neutral candidate"
        );
    }
}

fn h5py_check(file: &Path, problems: usize) {
    let has_h5py = std::process::Command::new("python3")
        .args(["-c", "import h5py"])
        .status()
        .is_ok_and(|s| s.success());
    if !has_h5py {
        eprintln!("python3 with h5py not found: the h5py layout check is skipped");
        return;
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/check_expert_hdf5.py");
    let out = std::process::Command::new("python3")
        .arg(script)
        .arg(file)
        .args(["--problems", &problems.to_string()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "h5py check failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn scene_set() -> ExpertSet {
    // Three scenes, two or three problems each, with both primitive kinds.
    let mut set = ExpertSet::default();
    for s in 0..3 {
        let mut o = Obstacles::default();
        o.cuboids.push(Cuboid::axis_aligned(
            [0.5 + s as f64 * 0.1, 0.0, 0.2],
            [0.1, 0.2, 0.3],
        ));
        if s != 1 {
            o.cylinders
                .push(Cylinder::upright([0.4, -0.3, 0.1], 0.05, 0.2));
        }
        for p in 0..(2 + s % 2) {
            let t: Vec<Vec<f64>> = (0..(3 + p + s))
                .map(|k| (0..7).map(|j| 0.1 * (k + j + s) as f64 - 0.3).collect())
                .collect();
            set.trajectories.push(t);
            set.obstacles.push(o.clone());
            set.env.push(Some(if s == 0 {
                EnvKind::Cubby
            } else {
                EnvKind::Tabletop
            }));
        }
    }
    set
}

fn rounded(set: &ExpertSet) -> ExpertSet {
    let r = |v: f64| v as f32 as f64;
    let mut out = set.clone();
    for t in &mut out.trajectories {
        t.iter_mut().flatten().for_each(|v| *v = r(*v));
    }
    for o in &mut out.obstacles {
        for c in &mut o.cuboids {
            c.centre = c.centre.map(r);
            c.dims = c.dims.map(r);
            c.quaternion = c.quaternion.map(r);
        }
        for c in &mut o.cylinders {
            c.centre = c.centre.map(r);
            (c.radius, c.height) = (r(c.radius), r(c.height));
            c.quaternion = c.quaternion.map(r);
        }
    }
    out
}

#[test]
fn datasets_round_trip_and_reject_what_does_not_fit() {
    let robot = Robot::panda().unwrap();
    let d = dir("dataset");
    let set = scene_set();
    let path = d.join("set.hdf5");
    set.write(&path).unwrap();
    assert_eq!(ExpertSet::read(&path, &robot).unwrap(), rounded(&set));
    h5py_check(&path, set.len());

    // An empty file (a shard with no scenes) is valid and reads back empty.
    let empty = d.join("empty.hdf5");
    ExpertSet::default().write(&empty).unwrap();
    assert!(ExpertSet::read(&empty, &robot).unwrap().is_empty());
    h5py_check(&empty, 0);

    let mut long = set.clone();
    long.trajectories[2] = vec![vec![0.0; 7]; 61];
    let err = long.write(&d.join("long.hdf5")).unwrap_err().to_string();
    assert!(err.contains("trajectory 2") && err.contains("61"), "{err}");
    assert!(!d.join("long.hdf5").exists());
    let mut short = set.clone();
    short.env.pop();
    assert!(short.encode().is_err());
    let err = ExpertSet::read(&d.join("missing.hdf5"), &robot)
        .unwrap_err()
        .to_string();
    assert!(err.contains("missing.hdf5"), "{err}");
}

#[test]
fn splits_keep_scenes_whole() {
    let robot = Robot::panda().unwrap();
    let d = dir("split");
    let set = scene_set();
    let input = d.join("all.hdf5");
    set.write(&input).unwrap();
    let s = split(&robot, &input, &d.join("data"), 0.2, 0.2, 3).unwrap();
    assert_eq!(s.train + s.val + s.test, set.len());
    assert_eq!(s.scenes, 3);
    assert!(s.val > 0 && s.test > 0 && s.train > 0, "{s:?}");
    let read = |name: &str| ExpertSet::read(&d.join("data").join(name), &robot).unwrap();
    let (train, val, test) = (
        read("train/train.hdf5"),
        read("val/val.hdf5"),
        read("test/test.hdf5"),
    );
    assert_eq!(read("val/val_pretrain.hdf5"), val);
    let mini = read("val/mini_train.hdf5");
    assert!(!mini.is_empty() && mini.len() <= train.len());
    let keys = |s: &ExpertSet| -> Vec<String> {
        scenes(s)
            .iter()
            .map(|g| format!("{:?}", s.obstacles[g[0]]))
            .collect()
    };
    let (a, b, c) = (keys(&train), keys(&val), keys(&test));
    for k in &a {
        assert!(
            !b.contains(k) && !c.contains(k),
            "a scene in train and another split"
        );
    }
    for k in &b {
        assert!(!c.contains(k), "a scene in val and test");
    }
    // Every problem of a scene went to the same split: counts per scene add up.
    assert_eq!(a.len() + b.len() + c.len(), 3);
    let err = split(&robot, &input, &d.join("bad"), 0.6, 0.5, 0).unwrap_err();
    assert!(err.to_string().contains("--val/--test"), "{err}");
}
