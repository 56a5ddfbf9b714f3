//! The Panda as data on the CPU: chain, FK test vectors, limits, spheres, point sets.

#![allow(clippy::approx_constant)] // the published test vectors are quoted to 5 digits

use avoid_everything::robot::{Robot, RobotFiles};
use glam::{DMat4, DVec3};

fn panda() -> Robot {
    Robot::panda().expect("the shipped Panda loads")
}

fn close(a: DVec3, b: [f64; 3], tol: f64) -> bool {
    (a - DVec3::from(b)).abs().max_element() <= tol
}

#[test]
fn fk_matches_the_published_test_vectors() {
    // spec-world §1.3, tolerance 1e-5 m (the vectors are given to 5 digits).
    let r = panda();
    let f = r.fk(&[0.0; 7]).unwrap();
    let link8 = r.chain.frame("panda_link8").unwrap();
    let grasp = r.chain.frame("panda_grasptarget").unwrap();
    assert!(
        close(f[link8].w_axis.truncate(), [0.088, 0.0, 0.926], 1e-5),
        "{:?}",
        f[link8]
    );
    let rg = f[r.target_frame];
    assert!(
        close(rg.w_axis.truncate(), [0.088, 0.0, 0.826], 1e-5),
        "{rg:?}"
    );
    assert!(
        close(rg.x_axis.truncate(), [-0.70711, -0.70711, 0.0], 1e-5),
        "{rg:?}"
    );
    assert!(
        close(rg.y_axis.truncate(), [-0.70711, 0.70711, 0.0], 1e-5),
        "{rg:?}"
    );
    assert!(
        close(rg.z_axis.truncate(), [0.0, 0.0, -1.0], 1e-5),
        "{rg:?}"
    );
    assert!(close(f[grasp].w_axis.truncate(), [0.088, 0.0, 0.821], 1e-5));

    let f = r.fk(&r.neutral).unwrap();
    assert!(
        close(
            f[link8].w_axis.truncate(),
            [0.31058, 0.00565, 0.58654],
            1e-5
        ),
        "{:?}",
        f[link8].w_axis
    );
    let rg = f[r.target_frame];
    assert!(
        close(rg.w_axis.truncate(), [0.30650, 0.00729, 0.48664], 1e-5),
        "{:?}",
        rg.w_axis
    );
    // Rows of the rotation.
    let rows = [
        [-0.99877, -0.02813, -0.04076],
        [-0.02882, 0.99945, 0.01635],
        [0.04028, 0.01750, -0.99904],
    ];
    let m = glam::DMat3::from_mat4(rg).transpose();
    for (i, row) in rows.iter().enumerate() {
        assert!(
            close(m.col(i), *row, 1e-5),
            "row {i}: {:?} vs {row:?}",
            m.col(i)
        );
    }
}

#[test]
fn frames_and_gripper_chain_follow_the_official_layout() {
    let r = panda();
    let names: Vec<&str> = r
        .named_frames
        .iter()
        .map(|&f| r.chain.frames[f].as_str())
        .collect();
    assert_eq!(names.len(), 14);
    assert_eq!(names[11], "right_gripper");
    assert_eq!(r.chain.variables.len(), 8, "7 arm joints and the finger");
    // right_gripper = link8 · T(0,0,0.1) · Rz(135°), so placing the gripper at the
    // FK target pose must reproduce the arm's hand and finger frames.
    let q = [0.3, -0.2, 0.5, -1.9, 0.4, 1.8, -0.7];
    let arm = r.fk(&q).unwrap();
    let grip = r.gripper_fk(arm[r.target_frame]);
    for name in [
        "panda_link8",
        "panda_hand",
        "panda_leftfinger",
        "panda_rightfinger",
        "panda_grasptarget",
        "right_gripper",
    ] {
        let f = r.chain.frame(name).unwrap();
        let d = (arm[f] - grip[f])
            .to_cols_array()
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(d < 1e-12, "{name}: {d}");
    }
    // Fingers open by 0.04 each side along hand y.
    let hand = arm[r.chain.frame("panda_hand").unwrap()];
    let left = arm[r.chain.frame("panda_leftfinger").unwrap()];
    let local = hand.inverse() * left;
    assert!(close(local.w_axis.truncate(), [0.0, 0.04, 0.0584], 1e-12));
}

#[test]
fn limits_and_normalisation() {
    let r = panda();
    assert_eq!(r.real_limits.lower[5], 0.5);
    assert_eq!(r.real_limits.upper[5], 3.75);
    assert_eq!(r.published_limits.lower[5], -0.0175);
    assert_eq!(r.hard_limits.upper[3], 0.0);
    let p = r.planning_limits();
    assert!((p.upper[3] - (-0.0698 * 0.95)).abs() < 1e-12 && (p.lower[5] - 0.475).abs() < 1e-12);
    let n = r.real_limits.normalize(&r.neutral).unwrap();
    let back = r.real_limits.unnormalize(&n).unwrap();
    for (b, q) in back.iter().zip(&r.neutral) {
        assert!((b - q).abs() < 1e-12);
    }
    assert_eq!(
        r.real_limits.normalize(&r.real_limits.lower).unwrap(),
        vec![-1.0; 7]
    );
    assert_eq!(
        r.real_limits.normalize(&r.real_limits.upper).unwrap(),
        vec![1.0; 7]
    );
    // Joint 6 below 0.5 clamps to −1 in clamp_and_normalize.
    let mut q = r.neutral.clone();
    q[5] = 0.48;
    assert_eq!(r.real_limits.clamp_and_normalize(&q).unwrap()[5], -1.0);
    assert!(r.real_limits.unnormalize(&[1.5; 7]).is_err());
    assert!(r.real_limits.normalize(&[0.0; 6]).is_err());
    assert!(r.fk(&[f64::NAN; 7]).is_err());
}

#[test]
fn sphere_model_counts() {
    let r = panda();
    assert_eq!(r.spheres.scene_all.len(), 59);
    assert_eq!(r.spheres.scene.len(), 58);
    assert_eq!(r.spheres.self_spheres.len(), 56);
    // link7 and hand are adjacent in the self-collision order: never tested together.
    let l7 = r.chain.frame("panda_link7").unwrap();
    let hand = r.chain.frame("panda_hand").unwrap();
    let l6 = r.chain.frame("panda_link6").unwrap();
    let s = &r.spheres.self_spheres;
    let pair_links: Vec<(usize, usize)> = r
        .spheres
        .self_pairs
        .iter()
        .map(|&(i, j)| (s[i as usize].frame, s[j as usize].frame))
        .collect();
    assert!(!pair_links
        .iter()
        .any(|&(a, b)| (a, b) == (l7, hand) || (a, b) == (hand, l7)));
    assert!(pair_links.iter().any(|&(a, b)| (a, b) == (l6, hand)));
    // spec-world 1.10: a pair is tested exactly when its links are at least two
    // apart in the order link0, …, link7, hand.
    let order: Vec<usize> = (0..8)
        .map(|i| r.chain.frame(&format!("panda_link{i}")).unwrap())
        .chain([hand])
        .collect();
    let id = |f: usize| order.iter().position(|&o| o == f).unwrap();
    let mut expected = Vec::new();
    for i in 0..s.len() {
        for j in i + 1..s.len() {
            if id(s[i].frame).abs_diff(id(s[j].frame)) >= 2 {
                expected.push((i as u32, j as u32));
            }
        }
    }
    assert_eq!(r.spheres.self_pairs, expected);
    // The neutral pose is free of self-collision.
    let f = r.fk(&r.neutral).unwrap();
    let world = |i: u32| f[s[i as usize].frame].transform_point3(s[i as usize].centre);
    for &(i, j) in &r.spheres.self_pairs {
        let d = (world(i) - world(j)).length() - s[i as usize].radius - s[j as usize].radius;
        assert!(
            d >= 0.0,
            "neutral self-collides between spheres {i} and {j} ({d})"
        );
    }
}

#[test]
fn shipped_points_are_the_seeded_sampler_output() {
    let r = panda();
    assert_eq!(r.points.robot.len(), 2048);
    assert_eq!(r.points.loss_source.len(), 1025);
    assert_eq!(r.loss_points().len(), 867);
    assert_eq!(r.points.gripper.len(), 128);
    if r.points.source.starts_with("avoid-everything") {
        assert_eq!(
            r.sample_point_sets(None).unwrap(),
            r.points,
            "regenerate with `avoid robot points`"
        );
    }
    // Robot points come link by link in the official order, labels 0..10.
    let labels: Vec<u32> = r.points.robot.link_of.clone();
    assert!(labels.windows(2).all(|w| w[0] <= w[1]));
    assert_eq!(r.points.robot.links[0], "panda_link0");
    assert_eq!(r.points.robot.links[10], "panda_rightfinger");
    // Every sampled point lies on its link's sphere union surface.
    let spheres = &r.spheres.scene_all;
    let frames = r.points.robot.frames(&r.chain).unwrap();
    for (p, &f) in r.points.robot.points.iter().zip(&frames) {
        let p = DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        let d = spheres
            .iter()
            .filter(|s| s.frame == f as usize)
            .map(|s| (p - s.centre).length() - s.radius)
            .fold(f64::INFINITY, f64::min);
        assert!(d.abs() < 1e-6, "point {p:?} is {d} from its link's surface");
    }
}

#[test]
fn point_files_round_trip_and_bad_files_are_refused() {
    let r = panda();
    let bytes = r.points.to_safetensors().unwrap();
    let files = RobotFiles {
        points: Some(bytes.clone()),
        ..RobotFiles::panda()
    };
    assert_eq!(Robot::from_files(files).unwrap().points, r.points);
    let err = avoid_everything::robot::PointSets::from_safetensors(&bytes[..bytes.len() / 2])
        .unwrap_err();
    assert!(err.to_string().contains("point sets"), "{err}");
    let bad_urdf = RobotFiles {
        urdf: "<robot name=\"x\"><link name=\"a\"/></robot>".into(),
        ..RobotFiles::panda()
    };
    let err = Robot::from_files(bad_urdf).unwrap_err();
    assert!(err.to_string().contains("panda_link0"), "{err}");
    let _ = DMat4::IDENTITY;
}
