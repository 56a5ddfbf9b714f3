//! The UR5e asset (assets/ur5e): its URDF's forward kinematics against an
//! independent implementation of Universal Robots' published DH table, its
//! limits, and its sphere model (spheres.yml is what the fitting tool makes
//! from the URDF; links whose spheres touch at the neutral pose are ignored
//! pairs in robot.toml).
//!
//! Tolerance: 1e-9 m and 1e-9 per rotation entry — both sides are f64 chains
//! of six transforms of unit size; the parser's rpy → quaternion → matrix
//! round trip costs ~1e-16 per joint.

use std::collections::HashMap;
use std::f64::consts::{FRAC_PI_2, PI};
use std::path::Path;

use avoid_everything::robot::fit_spheres::fit_spheres;
use avoid_everything::robot::Chain;
use glam::{DMat4, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/ur5e");

// Universal Robots, "DH parameters for calculations of kinematics and dynamics", UR5e.
const D: [f64; 6] = [0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996];
const A: [f64; 6] = [0.0, -0.425, -0.3922, 0.0, 0.0, 0.0];
const ALPHA: [f64; 6] = [FRAC_PI_2, 0.0, 0.0, FRAC_PI_2, -FRAC_PI_2, 0.0];

type M4 = [[f64; 4]; 4];

fn mul(a: &M4, b: &M4) -> M4 {
    let mut c = [[0.0; 4]; 4];
    for (i, row) in c.iter_mut().enumerate() {
        for (j, x) in row.iter_mut().enumerate() {
            *x = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

/// Standard DH: Rz(θ)·Tz(d)·Tx(a)·Rx(α), written out.
fn dh_step(theta: f64, d: f64, a: f64, alpha: f64) -> M4 {
    let (ct, st, ca, sa) = (theta.cos(), theta.sin(), alpha.cos(), alpha.sin());
    [
        [ct, -st * ca, st * sa, a * ct],
        [st, ct * ca, -ct * sa, a * st],
        [0.0, sa, ca, d],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

fn dh_fk(q: &[f64; 6]) -> M4 {
    let mut t: M4 = [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ];
    for i in 0..6 {
        t = mul(&t, &dh_step(q[i], D[i], A[i], ALPHA[i]));
    }
    t
}

fn joints() -> Vec<String> {
    [
        "shoulder_pan_joint",
        "shoulder_lift_joint",
        "elbow_joint",
        "wrist_1_joint",
        "wrist_2_joint",
        "wrist_3_joint",
    ]
    .map(String::from)
    .to_vec()
}

fn chain() -> Chain {
    let text = std::fs::read_to_string(Path::new(DIR).join("ur5e.urdf")).unwrap();
    Chain::from_urdf(&text, "base_link", &joints()).unwrap()
}

#[test]
fn tool0_matches_the_published_dh_table_at_random_configurations() {
    let chain = chain();
    let (base, tool) = (
        chain.frame("base_link").unwrap(),
        chain.frame("tool0").unwrap(),
    );
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    let mut worst = 0.0f64;
    for n in 0..200 {
        let q: [f64; 6] = std::array::from_fn(|i| {
            let lim = if i == 2 { PI } else { 2.0 * PI };
            // The first configuration is UR's zero pose.
            if n == 0 {
                0.0
            } else {
                rng.random_range(-lim..=lim)
            }
        });
        let got = chain.forward_from(&q, base, DMat4::IDENTITY)[tool];
        let want = dh_fk(&q);
        for (i, row) in want.iter().enumerate().take(3) {
            for (j, &w) in row.iter().enumerate() {
                let err = (got.col(j)[i] - w).abs();
                worst = worst.max(err);
                assert!(
                    err <= 1e-9,
                    "q {q:?}: entry ({i},{j}) {} vs DH {w}",
                    got.col(j)[i],
                );
            }
        }
    }
    // At zero the flange lies at x = a2 + a3, y = -(d4 + d6), z = d1 - d5.
    let zero = chain.forward_from(&[0.0; 6], base, DMat4::IDENTITY)[tool];
    let p = zero.w_axis.truncate();
    assert!(
        (p - DVec3::new(-0.8172, -0.2329, 0.0628)).length() < 1e-12,
        "{p}"
    );
    eprintln!("worst entry error {worst:e}");
}

#[test]
fn the_limits_are_the_published_ones() {
    let chain = chain();
    for name in joints() {
        let j = chain.joint(&name).unwrap();
        let lim = if name == "elbow_joint" { PI } else { 2.0 * PI };
        assert!((j.hard_limits.0 + lim).abs() < 1e-12 && (j.hard_limits.1 - lim).abs() < 1e-12);
        assert!((j.velocity_limit - PI).abs() < 1e-12, "{name}");
    }
}

fn toml_table() -> toml::Table {
    let text = std::fs::read_to_string(Path::new(DIR).join("robot.toml")).unwrap();
    text.parse::<toml::Table>().unwrap()
}

fn header_max_error(yaml: &str) -> f64 {
    yaml.lines()
        .find_map(|l| l.strip_prefix("# max_error: "))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .expect("spheres.yml states its max_error in a '# max_error: ' header line")
}

#[test]
fn the_shipped_spheres_are_the_tools_output_and_hold_the_bound() {
    let text = std::fs::read_to_string(Path::new(DIR).join("ur5e.urdf")).unwrap();
    let shipped = std::fs::read_to_string(Path::new(DIR).join("spheres.yml")).unwrap();
    let e = header_max_error(&shipped);
    let fit = fit_spheres(&text, Path::new(DIR), e).unwrap();
    assert_eq!(fit.uncovered_points, 0, "worst gap {}", fit.worst_gap);
    assert!(fit.protrusion_bound <= e && fit.max_protrusion <= e);
    let body: String = shipped
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| format!("{l}\n"))
        .collect();
    assert_eq!(
        body,
        fit.to_curobo_yaml(),
        "spheres.yml is stale: regenerate it with `avoid robot spheres`"
    );
    // Every link with geometry has spheres.
    for l in [
        "base_link",
        "shoulder_link",
        "upper_arm_link",
        "forearm_link",
        "wrist_1_link",
        "wrist_2_link",
        "wrist_3_link",
    ] {
        assert!(
            fit.links
                .iter()
                .any(|s| s.link == l && !s.spheres.is_empty()),
            "{l}"
        );
    }
}

#[test]
fn links_whose_spheres_touch_at_neutral_are_ignored_pairs() {
    let cfg = toml_table();
    assert_eq!(cfg["urdf"].as_str(), Some("ur5e.urdf"));
    assert_eq!(cfg["ee_link"].as_str(), Some("tool0"));
    let names: Vec<String> = cfg["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    assert_eq!(names, joints());
    let neutral: Vec<f64> = cfg["neutral"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_float().unwrap())
        .collect();
    let ignore: Vec<(String, String)> = cfg["self_collision_ignore"]
        .as_table()
        .unwrap()
        .iter()
        .flat_map(|(a, bs)| {
            bs.as_array()
                .unwrap()
                .iter()
                .map(|b| (a.clone(), b.as_str().unwrap().to_string()))
                .collect::<Vec<_>>()
        })
        .collect();
    let ignored = |a: &str, b: &str| {
        ignore
            .iter()
            .any(|(x, y)| (x == a && y == b) || (x == b && y == a))
    };

    let chain = chain();
    let poses = chain.forward_from(&neutral, chain.frame("base_link").unwrap(), DMat4::IDENTITY);
    let yaml: serde_yaml::Value = serde_yaml::from_str(
        &std::fs::read_to_string(Path::new(DIR).join(cfg["collision_spheres"].as_str().unwrap()))
            .unwrap(),
    )
    .unwrap();
    let mut world: HashMap<String, Vec<(DVec3, f64)>> = HashMap::new();
    for (link, spheres) in yaml["collision_spheres"].as_mapping().unwrap() {
        let link = link.as_str().unwrap().to_string();
        let pose = poses[chain.frame(&link).unwrap()];
        let s = spheres
            .as_sequence()
            .unwrap()
            .iter()
            .map(|s| {
                let c: Vec<f64> = s["center"]
                    .as_sequence()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap())
                    .collect();
                (
                    pose.transform_point3(DVec3::new(c[0], c[1], c[2])),
                    s["radius"].as_f64().unwrap(),
                )
            })
            .collect();
        world.insert(link, s);
    }
    let mut links: Vec<&String> = world.keys().collect();
    links.sort();
    let mut missing = Vec::new();
    for (i, a) in links.iter().enumerate() {
        for b in &links[i + 1..] {
            let touch = world[*a]
                .iter()
                .any(|(c, r)| world[*b].iter().any(|(d, s)| (*c - *d).length() < r + s));
            if touch && !ignored(a, b) {
                missing.push(format!("{a}–{b}"));
            }
        }
    }
    assert!(
        missing.is_empty(),
        "overlapping at neutral but not ignored pairs: {missing:?}"
    );
    // Ignored pairs name real links.
    for (a, b) in &ignore {
        assert!(chain.frame(a).is_ok() && chain.frame(b).is_ok(), "{a} {b}");
    }
}
