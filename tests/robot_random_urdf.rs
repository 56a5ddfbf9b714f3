//! `Chain::from_urdf` on random serial URDFs (6 and 7 actuated joints,
//! revolute and prismatic, random origins and axes, a fixed joint and a mimic
//! joint, links and joints in shuffled file order): every link's pose at
//! random configurations against an f64 chain computed here from the random
//! parameters, not from the parsed file. Plus the typed errors for URDFs the
//! chain cannot take.
//!
//! Tolerance: 1e-9 (m and rotation entries). Eight or nine transforms with
//! offsets ≤ 0.5 m and prismatic travel ≤ 0.3 m; the URDF text carries every
//! number in shortest round-trip form, so the only differences are f64
//! rounding in the two evaluation orders (~1e-15).

use std::f64::consts::PI;

use avoid_everything::error::Error;
use avoid_everything::robot::Chain;
use glam::DMat4;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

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

fn rot3(r: [[f64; 3]; 3], t: [f64; 3]) -> M4 {
    let mut m = [[0.0; 4]; 4];
    for i in 0..3 {
        m[i][..3].copy_from_slice(&r[i]);
        m[i][3] = t[i];
    }
    m[3][3] = 1.0;
    m
}

fn mul3(a: [[f64; 3]; 3], b: [[f64; 3]; 3]) -> [[f64; 3]; 3] {
    std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum()))
}

/// URDF: R = Rz(yaw)·Ry(pitch)·Rx(roll).
fn rpy(r: [f64; 3]) -> [[f64; 3]; 3] {
    let (c0, s0, c1, s1, c2, s2) = (
        r[0].cos(),
        r[0].sin(),
        r[1].cos(),
        r[1].sin(),
        r[2].cos(),
        r[2].sin(),
    );
    let rx = [[1.0, 0.0, 0.0], [0.0, c0, -s0], [0.0, s0, c0]];
    let ry = [[c1, 0.0, s1], [0.0, 1.0, 0.0], [-s1, 0.0, c1]];
    let rz = [[c2, -s2, 0.0], [s2, c2, 0.0], [0.0, 0.0, 1.0]];
    mul3(rz, mul3(ry, rx))
}

/// Rodrigues: rotation by `t` about unit `k`.
fn axis_angle(k: [f64; 3], t: f64) -> [[f64; 3]; 3] {
    let (c, s, v) = (t.cos(), t.sin(), 1.0 - t.cos());
    let [x, y, z] = k;
    [
        [c + x * x * v, x * y * v - z * s, x * z * v + y * s],
        [y * x * v + z * s, c + y * y * v, y * z * v - x * s],
        [z * x * v - y * s, z * y * v + x * s, c + z * z * v],
    ]
}

#[derive(Clone, Copy, PartialEq, Debug)]
enum Kind {
    Fixed,
    Revolute,
    Prismatic,
}

#[derive(Clone, Debug)]
struct RandJoint {
    kind: Kind,
    xyz: [f64; 3],
    rpy: [f64; 3],
    axis: [f64; 3],
    /// Index into the actuated variables and (multiplier, offset) when a mimic.
    var: usize,
    mimic: Option<(f64, f64)>,
}

struct RandRobot {
    joints: Vec<RandJoint>,
    /// Actuated joint index (into `joints`) per variable.
    actuated: Vec<usize>,
}

fn unit(rng: &mut ChaCha8Rng) -> [f64; 3] {
    loop {
        let v: [f64; 3] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
        let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        if n > 0.2 && n < 1.0 {
            return v.map(|x| x / n);
        }
    }
}

fn random_robot(rng: &mut ChaCha8Rng, dof: usize) -> RandRobot {
    // dof actuated + one fixed + one mimic, in a random order along the chain.
    let mut kinds: Vec<Option<Kind>> = (0..dof).map(|_| None).collect();
    kinds.push(Some(Kind::Fixed));
    kinds.push(Some(Kind::Revolute)); // the mimic (its kind chosen below)
    let mut order: Vec<usize> = (0..kinds.len()).collect();
    order.shuffle(rng);
    let mut joints = Vec::new();
    let mut actuated = Vec::new();
    for &slot in &order {
        let moving = if rng.random_bool(0.7) {
            Kind::Revolute
        } else {
            Kind::Prismatic
        };
        let (kind, mimic) = match slot {
            s if s < dof => (moving, None),
            s if s == dof => (Kind::Fixed, None),
            _ => (
                moving,
                Some((rng.random_range(-2.0..2.0), rng.random_range(-0.5..0.5))),
            ),
        };
        if kind != Kind::Fixed && mimic.is_none() {
            actuated.push(joints.len());
        }
        joints.push(RandJoint {
            kind,
            xyz: std::array::from_fn(|_| rng.random_range(-0.5..0.5)),
            rpy: std::array::from_fn(|_| rng.random_range(-PI..PI)),
            axis: unit(rng),
            var: 0,
            mimic,
        });
    }
    // The mimic follows a random actuated variable.
    let target = rng.random_range(0..dof);
    for j in &mut joints {
        if j.mimic.is_some() {
            j.var = target;
        }
    }
    for (v, &i) in actuated.iter().enumerate() {
        joints[i].var = v;
    }
    RandRobot { joints, actuated }
}

fn joint_name(i: usize) -> String {
    format!("j{i}")
}

fn urdf_text(r: &RandRobot, rng: &mut ChaCha8Rng) -> String {
    let n = r.joints.len();
    let mut links: Vec<String> = (0..=n)
        .map(|i| format!("  <link name=\"l{i}\"/>\n"))
        .collect();
    links.shuffle(rng);
    let mut joints: Vec<String> = r
        .joints
        .iter()
        .enumerate()
        .map(|(i, j)| {
            let kind = match j.kind {
                Kind::Fixed => "fixed",
                Kind::Revolute => "revolute",
                Kind::Prismatic => "prismatic",
            };
            let f = |v: [f64; 3]| format!("{:?} {:?} {:?}", v[0], v[1], v[2]);
            let mut s = format!(
                "  <joint name=\"{}\" type=\"{kind}\">\n    <parent link=\"l{i}\"/>\n    <child link=\"l{}\"/>\n    <origin xyz=\"{}\" rpy=\"{}\"/>\n",
                joint_name(i),
                i + 1,
                f(j.xyz),
                f(j.rpy)
            );
            if j.kind != Kind::Fixed {
                s.push_str(&format!(
                    "    <axis xyz=\"{}\"/>\n    <limit lower=\"-3.5\" upper=\"3.5\" effort=\"10\" velocity=\"2\"/>\n",
                    f(j.axis)
                ));
            }
            if let Some((m, o)) = j.mimic {
                let target = joint_name(r.actuated[j.var]);
                s.push_str(&format!("    <mimic joint=\"{target}\" multiplier=\"{m:?}\" offset=\"{o:?}\"/>\n"));
            }
            s.push_str("  </joint>\n");
            s
        })
        .collect();
    joints.shuffle(rng);
    format!(
        "<?xml version=\"1.0\"?>\n<robot name=\"random\">\n{}{}</robot>\n",
        links.concat(),
        joints.concat()
    )
}

/// Every link's pose (l0 at the identity), from the random parameters.
fn reference_fk(r: &RandRobot, q: &[f64]) -> Vec<M4> {
    let mut poses = vec![rot3(
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        [0.0; 3],
    )];
    for j in &r.joints {
        let origin = rot3(rpy(j.rpy), j.xyz);
        let v = match j.mimic {
            Some((m, o)) => m * q[j.var] + o,
            None => q[j.var],
        };
        let motion = match j.kind {
            Kind::Fixed => rot3(axis_angle([0.0, 0.0, 1.0], 0.0), [0.0; 3]),
            Kind::Revolute => rot3(axis_angle(j.axis, v), [0.0; 3]),
            Kind::Prismatic => rot3(axis_angle([0.0, 0.0, 1.0], 0.0), j.axis.map(|a| a * v)),
        };
        let last = *poses.last().unwrap();
        poses.push(mul(&mul(&last, &origin), &motion));
    }
    poses
}

#[test]
fn random_serial_urdfs_match_an_independent_chain() {
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let mut worst = 0.0f64;
    for robot_n in 0..40 {
        let dof = if robot_n % 2 == 0 { 6 } else { 7 };
        let robot = random_robot(&mut rng, dof);
        let text = urdf_text(&robot, &mut rng);
        let vars: Vec<String> = robot.actuated.iter().map(|&i| joint_name(i)).collect();
        let chain = Chain::from_urdf(&text, "l0", &vars).unwrap_or_else(|e| panic!("{e}\n{text}"));
        assert_eq!(chain.joints.len(), robot.joints.len());
        let base = chain.frame("l0").unwrap();
        for _ in 0..25 {
            let q: Vec<f64> = robot
                .actuated
                .iter()
                .map(|&i| match robot.joints[i].kind {
                    Kind::Prismatic => rng.random_range(-0.3..0.3),
                    _ => rng.random_range(-3.0..3.0),
                })
                .collect();
            let got = chain.forward_from(&q, base, DMat4::IDENTITY);
            let want = reference_fk(&robot, &q);
            for (l, w) in want.iter().enumerate() {
                let g = got[chain.frame(&format!("l{l}")).unwrap()];
                for (i, row) in w.iter().enumerate().take(3) {
                    for (j, &x) in row.iter().enumerate() {
                        let err = (g.col(j)[i] - x).abs();
                        worst = worst.max(err);
                        assert!(
                            err <= 1e-9,
                            "robot {robot_n} link l{l} entry ({i},{j}): {} vs {x}\n{text}",
                            g.col(j)[i],
                        );
                    }
                }
            }
        }
    }
    eprintln!("worst entry error {worst:e}");
}

fn format_error(text: &str, base: &str, vars: &[&str]) -> String {
    let vars: Vec<String> = vars.iter().map(|s| s.to_string()).collect();
    match Chain::from_urdf(text, base, &vars) {
        Err(Error::Format { what, message }) => {
            assert_eq!(what, "URDF");
            message
        }
        Err(other) => panic!("expected a URDF format error, got {other}"),
        Ok(_) => panic!("accepted:\n{text}"),
    }
}

fn joint(name: &str, kind: &str, parent: &str, child: &str) -> String {
    format!(
        "<joint name=\"{name}\" type=\"{kind}\"><parent link=\"{parent}\"/><child link=\"{child}\"/><axis xyz=\"0 0 1\"/><limit lower=\"-1\" upper=\"1\" effort=\"1\" velocity=\"1\"/></joint>"
    )
}

fn robot(links: &[&str], joints: &[String]) -> String {
    let l: String = links
        .iter()
        .map(|l| format!("<link name=\"{l}\"/>"))
        .collect();
    format!("<robot name=\"bad\">{l}{}</robot>", joints.concat())
}

#[test]
fn a_link_with_two_parents_or_a_loop_is_refused() {
    let two_parents = robot(
        &["a", "b", "c"],
        &[
            joint("j1", "revolute", "a", "b"),
            joint("j2", "revolute", "a", "c"),
            joint("j3", "revolute", "b", "c"),
        ],
    );
    let m = format_error(&two_parents, "a", &["j1", "j2", "j3"]);
    assert!(m.contains("two parents or closes a loop"), "{m}");
    let looped = robot(
        &["a", "b", "c"],
        &[
            joint("j1", "revolute", "a", "b"),
            joint("j2", "revolute", "b", "c"),
            joint("j3", "revolute", "c", "a"),
        ],
    );
    let m = format_error(&looped, "a", &["j1", "j2", "j3"]);
    assert!(m.contains("two parents or closes a loop"), "{m}");
}

#[test]
fn floating_and_planar_joints_are_refused_by_name() {
    for kind in ["floating", "planar"] {
        let text = robot(
            &["a", "b", "c"],
            &[
                joint("j1", "revolute", "a", "b"),
                joint("free", kind, "b", "c"),
            ],
        );
        let m = format_error(&text, "a", &["j1"]);
        assert!(
            m.contains("\"free\"") && m.contains("unsupported type"),
            "{m}"
        );
    }
}

#[test]
fn an_actuated_joint_that_does_not_exist_is_refused_by_name() {
    let text = robot(&["a", "b"], &[joint("j1", "revolute", "a", "b")]);
    let m = format_error(&text, "a", &["j1", "elbow"]);
    assert!(m.contains("\"elbow\"") && m.contains("not found"), "{m}");
    // And a movable joint that is neither actuated nor a mimic.
    let m = format_error(&text, "a", &[]);
    assert!(
        m.contains("\"j1\"") && m.contains("neither actuated nor a mimic"),
        "{m}"
    );
}
