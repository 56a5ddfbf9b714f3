//! A robot as data: the folder form (robot.toml and its defaults), cuRobo
//! robot configs, and the typed errors of both (issue 22).

mod common;

use std::path::{Path, PathBuf};

use avoid_everything::robot::{Robot, RobotFiles};
use common::TempDir;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn panda_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/panda")
}

fn random_q(r: &Robot, rng: &mut ChaCha8Rng) -> Vec<f64> {
    (0..r.dof())
        .map(|j| rng.random_range(r.real_limits.lower[j]..r.real_limits.upper[j]))
        .collect()
}

fn same_pose(a: glam::DMat4, b: glam::DMat4) -> bool {
    a.to_cols_array()
        .iter()
        .zip(b.to_cols_array())
        .all(|(x, y)| (x - y).abs() < 1e-12)
}

#[test]
fn the_panda_folder_on_disk_is_the_embedded_panda() {
    let embedded = Robot::panda().unwrap();
    let disk = Robot::load(Some(&panda_dir())).unwrap();
    let also = Robot::load(Some(&panda_dir().join("robot.toml"))).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..20 {
        let q = random_q(&embedded, &mut rng);
        assert_eq!(embedded.fk(&q).unwrap(), disk.fk(&q).unwrap());
        assert_eq!(embedded.fk(&q).unwrap(), also.fk(&q).unwrap());
    }
    assert_eq!(embedded.spheres.scene, disk.spheres.scene);
    assert_eq!(embedded.spheres.self_pairs, disk.spheres.self_pairs);
    assert_eq!(embedded.points, disk.points);
    assert_eq!(embedded.neutral, disk.neutral);
}

/// The Panda described the way a new arm would be: two required lines, the
/// fingers locked, everything else from the defaults.
#[test]
fn a_short_robot_toml_takes_the_documented_defaults() {
    let dir = TempDir::new("robot-short");
    std::fs::copy(panda_dir().join("panda.urdf"), dir.join("arm.urdf")).unwrap();
    std::fs::copy(panda_dir().join("spheres.yml"), dir.join("spheres.yml")).unwrap();
    std::fs::write(
        dir.join("robot.toml"),
        "urdf = \"arm.urdf\"\nee_link = \"right_gripper\"\nlock_joints = { panda_finger_joint1 = 0.04 }\n",
    )
    .unwrap();
    let r = Robot::load(Some(dir.path())).unwrap();
    let panda = Robot::panda().unwrap();
    assert_eq!(
        r.dof(),
        7,
        "the seven arm joints, the locked finger left out"
    );
    assert_eq!(r.chain.frames[r.base], "panda_link0", "the URDF's root");
    for i in 0..7 {
        let mid = 0.5 * (r.real_limits.lower[i] + r.real_limits.upper[i]);
        assert_eq!(r.neutral[i], mid);
        // No real_limits given: the URDF's soft limits.
        assert_eq!(r.real_limits.lower[i], panda.published_limits.lower[i]);
    }
    assert_eq!(r.acceleration_limits, vec![10.0; 7]);
    assert_eq!(
        r.chain.frames[r.gripper_root], "panda_link7",
        "below the last joint"
    );
    assert_eq!(r.points.robot.len(), 2048);
    assert_eq!(r.points.loss_source.len(), 1024);
    assert_eq!(r.points.gripper.len(), 128);
    let gripper_links = r.gripper_links();
    for f in r.points.gripper.frames(&r.chain).unwrap() {
        assert!(gripper_links.contains(&(f as usize)));
    }
    // The base sphere is left out of scene checks by default; self pairs skip
    // each link with its nearest ancestor that has spheres.
    assert_eq!(r.spheres.scene.len(), 58);
    let (l6, l7) = (
        r.chain.frame("panda_link6").unwrap(),
        r.chain.frame("panda_link7").unwrap(),
    );
    let s = &r.spheres.self_spheres;
    assert!(!r.spheres.self_pairs.iter().any(|&(i, j)| {
        let (a, b) = (s[i as usize].frame, s[j as usize].frame);
        (a, b) == (l6, l7) || (a, b) == (l7, l6)
    }));
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for _ in 0..20 {
        let q = random_q(&r, &mut rng);
        let q = panda.real_limits.clamp(&q).unwrap();
        assert!(same_pose(
            r.target_pose(&q).unwrap(),
            panda.target_pose(&q).unwrap()
        ));
    }
}

/// A cuRobo content tree: configs/robot/arm.yml naming assets/robot/… and
/// configs/robot/spheres/….
fn curobo_tree(yaml: &str) -> (TempDir, PathBuf) {
    let root = TempDir::new("robot-curobo");
    let configs = root.join("content/configs/robot");
    let assets = root.join("content/assets/robot/arm");
    std::fs::create_dir_all(configs.join("spheres")).unwrap();
    std::fs::create_dir_all(&assets).unwrap();
    std::fs::copy(panda_dir().join("panda.urdf"), assets.join("arm.urdf")).unwrap();
    std::fs::copy(
        panda_dir().join("spheres.yml"),
        configs.join("spheres/arm.yml"),
    )
    .unwrap();
    let path = configs.join("arm.yml");
    std::fs::write(&path, yaml).unwrap();
    (root, path)
}

const CUROBO: &str = r#"
robot_cfg:
  kinematics:
    use_usd_kinematics: False
    urdf_path: "robot/arm/arm.urdf"
    asset_root_path: "robot/arm"
    base_link: "panda_link0"
    ee_link: "right_gripper"
    collision_link_names: [panda_link0, panda_link1, panda_link2, panda_link3, panda_link4, panda_link5, panda_link6, panda_link7, panda_hand, panda_leftfinger, panda_rightfinger]
    collision_spheres: "spheres/arm.yml"
    collision_sphere_buffer: 0.004
    self_collision_ignore:
      panda_link0: ["panda_link1", "panda_link2"]
      panda_link1: ["panda_link2", "panda_link3", "panda_link4"]
      panda_link7: ["panda_hand", "panda_leftfinger", "panda_rightfinger"]
      panda_hand: ["panda_leftfinger", "panda_rightfinger"]
      panda_leftfinger: ["panda_rightfinger"]
    self_collision_buffer:
      panda_link0: 0.1
    lock_joints: {"panda_finger_joint1": 0.04}
    cspace:
      joint_names: ["panda_joint1", "panda_joint2", "panda_joint3", "panda_joint4", "panda_joint5", "panda_joint6", "panda_joint7", "panda_finger_joint1"]
      retract_config: [0.0, -1.3, 0.0, -2.5, 0.0, 1.0, 0.0, 0.04]
      null_space_weight: [1, 1, 1, 1, 1, 1, 1, 1]
      max_acceleration: 15.0
      max_jerk: 500.0
"#;

#[test]
fn a_curobo_robot_config_loads_as_users_have_it() {
    let (_root, path) = curobo_tree(CUROBO);
    let r = Robot::load(Some(&path)).unwrap();
    let panda = Robot::panda().unwrap();
    assert_eq!(r.dof(), 7);
    assert_eq!(r.neutral, vec![0.0, -1.3, 0.0, -2.5, 0.0, 1.0, 0.0]);
    assert_eq!(r.acceleration_limits, vec![15.0; 7]);
    assert_eq!(r.locked, vec![0.04]);
    // collision_sphere_buffer inflates the scene spheres; the self buffer the base's self spheres.
    assert_eq!(r.spheres.scene_all.len(), 59);
    for (a, b) in r.spheres.scene_all.iter().zip(&panda.spheres.scene_all) {
        assert!((a.radius - b.radius - 0.004).abs() < 1e-12);
    }
    let base = r.chain.frame("panda_link0").unwrap();
    let base_self: Vec<_> = r
        .spheres
        .self_spheres
        .iter()
        .filter(|s| s.frame == base)
        .collect();
    assert!((base_self[0].radius - (0.08 + 0.004 + 0.1)).abs() < 1e-12);
    // Ignored pairs are never tested, in either order.
    let s = &r.spheres.self_spheres;
    let (l0, l2, l3) = (
        base,
        r.chain.frame("panda_link2").unwrap(),
        r.chain.frame("panda_link3").unwrap(),
    );
    let tested = |x: usize, y: usize| {
        r.spheres.self_pairs.iter().any(|&(i, j)| {
            let (a, b) = (s[i as usize].frame, s[j as usize].frame);
            (a, b) == (x, y) || (a, b) == (y, x)
        })
    };
    assert!(!tested(l0, l2));
    assert!(tested(l0, l3));
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..20 {
        let q = random_q(&panda, &mut rng);
        assert!(same_pose(
            r.target_pose(&q).unwrap(),
            panda.target_pose(&q).unwrap()
        ));
    }
}

#[test]
fn inline_curobo_spheres_drop_placeholders() {
    let yaml = CUROBO.replace(
        "collision_spheres: \"spheres/arm.yml\"",
        "collision_spheres:\n      panda_link0:\n        - center: [0.0, 0.0, 0.05]\n          radius: 0.08\n        - center: [0.0, 0.0, 0.0]\n          radius: -100.0\n      panda_link1:\n        - center: [0.0, 0.0, -0.1]\n          radius: 0.07\n      panda_hand:\n        - center: [0.0, 0.0, 0.05]\n          radius: 0.05",
    );
    let (_root, path) = curobo_tree(&yaml);
    let r = Robot::load(Some(&path)).unwrap();
    // cuRobo marks unused slots with a negative radius: dropped.
    assert_eq!(r.spheres.scene_all.len(), 3);
    assert!((r.spheres.scene_all[1].radius - 0.074).abs() < 1e-12);
    // Default point counts: only links with spheres; the gripper's below link7.
    assert_eq!(
        r.points.robot.links,
        vec!["panda_link0", "panda_link1", "panda_hand"]
    );
    assert_eq!(r.points.gripper.links, vec!["panda_hand"]);
    assert_eq!(r.points.gripper.len(), 128);
}

fn load_err(dir: &Path) -> String {
    Robot::load(Some(dir)).unwrap_err().to_string()
}

#[test]
fn bad_robots_get_typed_errors_that_name_what_is_wrong() {
    let dir = TempDir::new("robot-bad");
    for f in [
        "panda.urdf",
        "spheres.yml",
        "self_spheres.yml",
        "robot.toml",
    ] {
        std::fs::copy(panda_dir().join(f), dir.join(f)).unwrap();
    }
    let toml = std::fs::read_to_string(panda_dir().join("robot.toml")).unwrap();
    let write = |text: &str| std::fs::write(dir.join("robot.toml"), text).unwrap();

    // A sphere file naming a link the URDF lacks.
    let spheres = std::fs::read_to_string(panda_dir().join("spheres.yml")).unwrap();
    std::fs::write(
        dir.join("spheres.yml"),
        spheres.replace("panda_link3:", "panda_link33:"),
    )
    .unwrap();
    assert!(
        load_err(&dir).contains("panda_link33"),
        "{}",
        load_err(&dir)
    );
    std::fs::write(dir.join("spheres.yml"), &spheres).unwrap();

    // Mismatched joint counts.
    write(&toml.replace("neutral = [-0.017792060227770554, ", "neutral = ["));
    let e = load_err(&dir);
    assert!(e.contains("neutral") && e.contains("7 joints"), "{e}");
    write(&toml.replace("\"panda_joint7\"]", "\"panda_joint7\", \"panda_joint8\"]"));
    assert!(
        load_err(&dir).contains("panda_joint8"),
        "{}",
        load_err(&dir)
    );
    // A joint both actuated and locked; an unknown field; a missing file.
    write(&toml.replace(
        "\"panda_joint7\"]",
        "\"panda_joint7\", \"panda_finger_joint1\"]",
    ));
    assert!(
        load_err(&dir).contains("both actuated and locked"),
        "{}",
        load_err(&dir)
    );
    write(&format!("{toml}\n[extra]\nspeed = 1\n"));
    assert!(load_err(&dir).contains("extra"), "{}", load_err(&dir));
    write(&toml.replace("panda.urdf", "missing.urdf"));
    assert!(
        load_err(&dir).contains("missing.urdf"),
        "{}",
        load_err(&dir)
    );
    // A movable joint that is neither actuated, locked nor a mimic.
    write(&toml.replace("lock_joints = { panda_finger_joint1 = 0.04 }", ""));
    assert!(
        load_err(&dir).contains("panda_finger_joint1"),
        "{}",
        load_err(&dir)
    );
    // A folder without robot.toml, and a file of another kind.
    std::fs::remove_file(dir.join("robot.toml")).unwrap();
    assert!(load_err(&dir).contains("robot.toml"), "{}", load_err(&dir));
    assert!(
        load_err(&dir.join("panda.urdf")).contains("cuRobo"),
        "{}",
        load_err(&dir.join("panda.urdf"))
    );
    assert!(Robot::load(Some(&dir.join("nothing-here"))).is_err());

    // cuRobo: retract_config of the wrong length, a missing kinematics section.
    let (_root, path) = curobo_tree(&CUROBO.replace("1.0, 0.0, 0.04]", "1.0, 0.04]"));
    let e = Robot::load(Some(&path)).unwrap_err().to_string();
    assert!(e.contains("retract_config"), "{e}");
    let (_root, path) = curobo_tree("robot_cfg:\n  other: 1\n");
    let e = Robot::load(Some(&path)).unwrap_err().to_string();
    assert!(e.contains("kinematics"), "{e}");
    let (_root, path) = curobo_tree(&CUROBO.replace("robot/arm/arm.urdf", "robot/arm/gone.urdf"));
    let e = Robot::load(Some(&path)).unwrap_err().to_string();
    assert!(e.contains("gone.urdf") && e.contains("tried"), "{e}");
    let _ = RobotFiles::panda();
}
