//! The depth camera: analytic depths, the GPU renderer and back-projection
//! against their f64 CPU twins, robot masking, the randomised poses, and the
//! downsampling rule.

mod common;

use avoid_everything::perception::camera::{
    jitter, predefined, CameraJitter, DepthCamera, Intrinsics,
};
use avoid_everything::perception::depth::{cpu, downsample, DepthRig, View, SEG_ROBOT, SEG_SCENE};
use avoid_everything::robot::Robot;
use avoid_everything::scene::env::cubby::CubbyParams;
use avoid_everything::scene::env::EnvKind;
use avoid_everything::scene::{Cuboid, Obstacles};
use avoid_everything::testing;
use glam::{DMat3, DMat4, DVec3};

const BOUNDS: [[f32; 3]; 2] = [[-1.5, -1.5, -0.1], [1.5, 1.5, 1.5]];

/// A quarter of the default camera's resolution (the CPU twin is slow).
fn small_intrinsics() -> Intrinsics {
    let k = Intrinsics::default();
    Intrinsics {
        width: 160,
        height: 120,
        fx: k.fx / 4.0,
        fy: k.fy / 4.0,
        cx: 80.0,
        cy: 60.0,
    }
}

/// At (0, 0, 1) looking along +x: camera x = −y, y = −z, z = +x in the world.
fn looking_along_x() -> DMat4 {
    let r = DMat3::from_cols(
        DVec3::new(0.0, -1.0, 0.0),
        DVec3::new(0.0, 0.0, -1.0),
        DVec3::X,
    );
    DMat4::from_mat3_translation(r, DVec3::new(0.0, 0.0, 1.0))
}

/// A cubby (with a wall behind the robot, as the camera sees it, when `wall`)
/// and a randomised cubby camera, from `seed`.
fn cubby_view(seed: u64, wall: bool) -> (Obstacles, DMat4, testing::TestRng) {
    let mut rng = testing::rng(seed);
    let mut scene = CubbyParams::sample(&mut rng).obstacles();
    if wall {
        scene.cuboids.push(block([0.3, -1.2, 0.5], [3.0, 0.1, 2.0]));
    }
    let camera = DepthCamera::for_env(EnvKind::Cubby, CameraJitter::default(), &mut rng).pose;
    (scene, camera, rng)
}

fn block(centre: [f64; 3], dims: [f64; 3]) -> Cuboid {
    Cuboid {
        centre,
        dims,
        quaternion: [1.0, 0.0, 0.0, 0.0],
    }
}

#[test]
fn depth_is_the_distance_along_the_optical_axis() {
    testing::each_device(|| {
        // A wall whose near face is at x = 2, and a box in front of its middle
        // with its near face at x = 1.2: depth 2 and 1.2 exactly (f32: 1e-5).
        let gpu = testing::gpu();
        let robot = Robot::panda().unwrap();
        let k = small_intrinsics();
        let scene = Obstacles {
            cuboids: vec![
                block([2.05, 0.0, 1.0], [0.1, 20.0, 20.0]),
                block([1.3, 0.0, 1.0], [0.2, 0.2, 0.2]),
            ],
            cylinders: vec![],
        };
        // The robot far behind the camera, out of view.
        let mut rig =
            DepthRig::new(gpu, &robot, 1, 2, k, [[-9.0, -9.0, -9.0], [9.0, 9.0, 9.0]]).unwrap();
        let mut away = robot.neutral.clone();
        away[0] = 3.0;
        let pose = DMat4::from_translation(DVec3::new(0.0, 0.0, 0.0)) * looking_along_x();
        let frame = rig
            .render(
                gpu,
                &[View {
                    camera: pose,
                    obstacles: &scene,
                    q: Some(&away),
                }],
            )
            .unwrap()
            .remove(0);
        let centre = (60 * 160 + 80) as usize;
        assert!(
            (frame.depth[centre] - 1.2).abs() < 1e-5,
            "{}",
            frame.depth[centre]
        );
        assert_eq!(frame.seg[centre], SEG_SCENE);
        let corner = 0;
        assert!(
            (frame.depth[corner] - 2.0).abs() < 1e-5,
            "{}",
            frame.depth[corner]
        );
        // Back-projected points lie on those faces.
        assert!(
            frame.points.len() == 160 * 120,
            "every pixel sees the wall: {}",
            frame.points.len()
        );
        for p in &frame.points {
            let on_wall = (p[0] - 2.0).abs() < 1e-4;
            let on_box = (p[0] - 1.2).abs() < 1e-4
                && p[1].abs() <= 0.1 + 1e-4
                && (p[2] - 1.0).abs() <= 0.1 + 1e-4;
            assert!(on_wall || on_box, "{p:?}");
        }
    });
}

#[test]
fn frames_match_the_cpu_twin_and_mask_the_robot() {
    testing::each_device(|| {
        // Silhouette pixels may differ (a ray grazing an edge in f32 vs f64): at
        // most 0.5 % of the pixels differ in segment or by more than 1e-4 m in depth.
        let gpu = testing::gpu();
        let robot = Robot::panda().unwrap();
        let k = small_intrinsics();
        let (scene, camera, _) = cubby_view(201, true);
        let q = robot.neutral.clone();
        let mut rig = DepthRig::new(gpu, &robot, 2, scene.primitives().len(), k, BOUNDS).unwrap();
        // The same view with the robot, and without it.
        let frames = rig
            .render(
                gpu,
                &[
                    View {
                        camera,
                        obstacles: &scene,
                        q: Some(&q),
                    },
                    View {
                        camera,
                        obstacles: &scene,
                        q: None,
                    },
                ],
            )
            .unwrap();
        let poses = robot.fk(&q).unwrap();
        let spheres: Vec<(DVec3, f64)> = robot
            .spheres
            .scene_all
            .iter()
            .map(|s| (poses[s.frame].transform_point3(s.centre), s.radius))
            .collect();
        let (depth, seg) = cpu::render(&k, camera, &scene, &spheres);
        let f = &frames[0];
        // A pixel differs if its segment does, or its depth by more than 1e-4 m
        // (a ray grazing an edge hits the shelf in one and the wall in the other).
        let differ = (0..seg.len())
            .filter(|&i| f.seg[i] != seg[i] || (f.depth[i] - depth[i]).abs() > 1e-4)
            .count();
        assert!(
            differ * 200 <= seg.len(),
            "{differ} of {} pixels differ",
            seg.len()
        );
        let robot_px = seg.iter().filter(|&&s| s == SEG_ROBOT).count();
        let scene_px = seg.iter().filter(|&&s| s == SEG_SCENE).count();
        assert!(
            robot_px > 100 && scene_px > 1000,
            "the view sees both: {robot_px} robot, {scene_px} scene pixels"
        );
        let want = cpu::points(&k, camera, &f.depth, &f.seg, BOUNDS);
        assert_eq!(f.points.len(), want.len());
        for (a, b) in f.points.iter().zip(&want) {
            for c in 0..3 {
                assert!((a[c] - b[c]).abs() < 1e-4, "{a:?} vs {b:?}");
            }
        }
        // Masking: robot pixels give no points; every scene pixel of the robot's
        // frame is the same scene pixel without the robot (it only occludes).
        let without = &frames[1];
        for i in 0..seg.len() {
            if f.seg[i] == SEG_SCENE {
                assert_eq!(without.seg[i], SEG_SCENE);
                assert_eq!(without.depth[i], f.depth[i]);
            }
        }
        assert!(
            without.points.len() > f.points.len(),
            "the robot hides part of the scene"
        );
    });
}

#[test]
fn camera_poses_are_reproducible_and_within_the_ranges() {
    for env in [EnvKind::Cubby, EnvKind::Tabletop] {
        let mut a = testing::rng(202);
        let mut b = testing::rng(202);
        let (pose, pivot) = predefined(env);
        assert_eq!(
            jitter(pose, pivot, CameraJitter::default(), &mut a),
            jitter(pose, pivot, CameraJitter::default(), &mut b)
        );
        let none = CameraJitter {
            yaw_deg: 0.0,
            tilt_deg: 0.0,
            shift_m: 0.0,
        };
        assert!(jitter(pose, pivot, none, &mut a).abs_diff_eq(pose, 1e-12));
        // The predefined camera looks at the robot: the base is in front of it and inside the image.
        let base = pose.inverse().transform_point3(DVec3::ZERO);
        let k = Intrinsics::default();
        let (u, v) = (k.fx * base.x / base.z + k.cx, k.fy * base.y / base.z + k.cy);
        assert!(
            base.z > 1.0 && (0.0..640.0).contains(&u) && (0.0..480.0).contains(&v),
            "{env}: base at ({u}, {v}), z {}",
            base.z
        );
        for _ in 0..50 {
            let j = jitter(pose, pivot, CameraJitter::default(), &mut a);
            // Yaw and tilt keep the pivot in place; the shift moves it by ≤ 0.25 m in y and z.
            let p0 = pose.transform_point3(DVec3::new(0.0, 0.0, pivot));
            let p1 = j.transform_point3(DVec3::new(0.0, 0.0, pivot));
            let d = p1 - p0;
            assert!(
                d.x.abs() < 1e-9 && d.y.abs() <= 0.25 + 1e-9 && d.z.abs() <= 0.25 + 1e-9,
                "{d:?}"
            );
            let angle = pose
                .z_axis
                .truncate()
                .angle_between(j.z_axis.truncate())
                .to_degrees();
            assert!(angle <= 30.0 + 10.0 + 1e-6, "{angle}");
        }
    }
}

#[test]
fn downsampling_draws_without_replacement() {
    let mut rng = testing::rng(203);
    let pts: Vec<[f32; 3]> = (0..1000).map(|i| [i as f32, 0.0, 0.0]).collect();
    let mut got = downsample(&pts, 300, &mut rng).unwrap();
    got.sort_by(|a, b| a[0].total_cmp(&b[0]));
    got.dedup();
    assert_eq!(got.len(), 300, "no point twice");
    // Fewer visible than wanted: every one of them, the rest repeats.
    let few = downsample(&pts[..10], 25, &mut rng).unwrap();
    assert_eq!(few.len(), 25);
    assert!(pts[..10].iter().all(|p| few.contains(p)));
    assert!(downsample(&[], 5, &mut rng).is_err());
}

#[test]
fn depth_observations_lie_on_the_obstacles_and_follow_the_seed() {
    testing::each_device(|| {
        use avoid_everything::eval::load_problems;
        use avoid_everything::observe::{Observe, Observer};
        use avoid_everything::perception::depth::DEPTH_BOUNDS;
        use avoid_everything::scene::max_primitives;
        let gpu = testing::gpu();
        let robot = Robot::panda().unwrap();
        let problems = load_problems(
            concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/assets/fixtures/official_train.hdf5"
            )
            .as_ref(),
            &robot,
        )
        .unwrap();
        let how = |seed| Observe::Depth {
            seed,
            jitter: CameraJitter::default(),
        };
        let mut observer =
            Observer::new(gpu, how(4), &robot, 2, max_primitives(&problems)).unwrap();
        let a = observer.points(gpu, &problems, 0, 1024).unwrap();
        assert_eq!(a.len(), problems.len());
        for (p, pts) in problems.iter().zip(&a) {
            assert_eq!(pts.len(), 1024);
            for q in pts {
                let d = p
                    .obstacles
                    .sdf(DVec3::new(q[0] as f64, q[1] as f64, q[2] as f64));
                // A back-projected f32 depth: on the surface within 1 mm.
                assert!(d.abs() < 1e-3, "{q:?} is {d} m from the scene");
                assert!((0..3).all(|c| q[c] >= DEPTH_BOUNDS[0][c] && q[c] <= DEPTH_BOUNDS[1][c]));
            }
        }
        assert_eq!(
            observer.points(gpu, &problems, 0, 1024).unwrap(),
            a,
            "the same seed, the same clouds"
        );
        let mut other = Observer::new(gpu, how(5), &robot, 2, max_primitives(&problems)).unwrap();
        assert_ne!(other.points(gpu, &problems, 0, 1024).unwrap(), a);
    });
}

#[test]
fn a_real_frame_loses_the_robot_by_its_geometry() {
    testing::each_device(|| {
        // A rendered frame stands in for a real camera: its depth image, saved as
        // a 16-bit PNG in millimetres and read back, goes through back-projection
        // and geometric robot masking, against the twins.
        use avoid_everything::perception::depth::{CameraFrame, ROBOT_MARGIN_M};
        use avoid_everything::perception::image::{load_depth, save_depth_png};
        let gpu = testing::gpu();
        let robot = Robot::panda().unwrap();
        let k = small_intrinsics();
        let (scene, camera, _) = cubby_view(204, true);
        let q = robot.neutral.clone();
        let mut rig = DepthRig::new(gpu, &robot, 1, scene.primitives().len(), k, BOUNDS).unwrap();
        let rendered = rig
            .render(
                gpu,
                &[View {
                    camera,
                    obstacles: &scene,
                    q: Some(&q),
                }],
            )
            .unwrap()
            .remove(0);
        let dir = common::TempDir::new("depth-png");
        let path = dir.join("depth.png");
        save_depth_png(&rendered.depth, k.width, k.height, &path).unwrap();
        let depth = load_depth(&path, &k).unwrap();
        for (a, b) in depth.iter().zip(&rendered.depth) {
            assert!(
                (a - b).abs() <= 0.0005 + 1e-6,
                "millimetre rounding: {a} vs {b}"
            );
        }
        let got = rig
            .observe(
                gpu,
                &[CameraFrame {
                    camera,
                    depth: &depth,
                    q: &q,
                }],
            )
            .unwrap()
            .remove(0);
        // The twins: every pixel back-projected, then the robot's spheres cut out.
        let poses = robot.fk(&q).unwrap();
        let spheres: Vec<(DVec3, f64)> = robot
            .spheres
            .scene_all
            .iter()
            .map(|s| (poses[s.frame].transform_point3(s.centre), s.radius))
            .collect();
        let all_scene = vec![SEG_SCENE; depth.len()];
        let want = cpu::mask(
            &cpu::points(&k, camera, &depth, &all_scene, BOUNDS),
            &spheres,
            ROBOT_MARGIN_M as f64,
        );
        // f32 against f64 at the margin's edge: a handful of points may fall either side.
        assert!(
            got.len().abs_diff(want.len()) * 500 <= want.len(),
            "{} vs {}",
            got.len(),
            want.len()
        );
        for p in &got {
            let p = DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let clear = spheres
                .iter()
                .all(|&(c, r)| p.distance(c) >= r + ROBOT_MARGIN_M as f64 - 1e-4);
            assert!(clear, "{p} is on the robot");
        }
        // Everything the segmentation called the robot is gone; the scene stays
        // (but for points within the margin of the robot).
        assert!(got.len() < rendered.points.len() + 1);
        assert!(
            got.len() * 100 >= rendered.points.len() * 95,
            "{} of {}",
            got.len(),
            rendered.points.len()
        );
        // A depth image of the wrong size is refused.
        assert!(rig
            .observe(
                gpu,
                &[CameraFrame {
                    camera,
                    depth: &depth[1..],
                    q: &q
                }]
            )
            .is_err());
    });
}

#[test]
fn avoid_depth_cloud_turns_a_depth_image_into_obstacle_points() {
    testing::each_device(|| {
        use avoid_everything::perception::camera::Calibration;
        use avoid_everything::perception::image::save_depth_png;
        use avoid_everything::scene::problem::Pose;
        let gpu = testing::gpu();
        let robot = Robot::panda().unwrap();
        let k = Intrinsics::default();
        let (scene, camera, _) = cubby_view(205, false);
        let mut rig = DepthRig::new(gpu, &robot, 1, scene.primitives().len(), k, BOUNDS).unwrap();
        let q = robot.neutral.clone();
        let frame = rig
            .render(
                gpu,
                &[View {
                    camera,
                    obstacles: &scene,
                    q: Some(&q),
                }],
            )
            .unwrap()
            .remove(0);
        let dir_tmp = common::TempDir::new("depth-cloud");
        let dir = dir_tmp.path().to_path_buf();
        save_depth_png(&frame.depth, k.width, k.height, &dir.join("depth.png")).unwrap();
        let calib = Calibration {
            intrinsics: k,
            pose: Pose::of(camera),
        };
        std::fs::write(
            dir.join("camera.json"),
            serde_json::to_string(&calib).unwrap(),
        )
        .unwrap();
        let q_arg = q
            .iter()
            .map(|v| v.to_string())
            .collect::<Vec<_>>()
            .join(",");
        let run = |camera_file: &str, extra: &[&str]| {
            std::process::Command::new(env!("CARGO_BIN_EXE_avoid"))
                .args(["depth-cloud", "-q", "--q", &q_arg])
                .args(if extra.contains(&"--points") {
                    &[][..]
                } else {
                    &["--points", "2048"][..]
                })
                .args(extra)
                .arg("--depth")
                .arg(dir.join("depth.png"))
                .arg("--camera")
                .arg(dir.join(camera_file))
                .arg("--out")
                .arg(dir.join("cloud.safetensors"))
                .output()
                .unwrap()
        };
        for extra in [&[][..], &["--voxel", "0.01"][..]] {
            let out = run("camera.json", extra);
            assert!(
                out.status.success(),
                "{}",
                String::from_utf8_lossy(&out.stderr)
            );
            let bytes = std::fs::read(dir.join("cloud.safetensors")).unwrap();
            let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
            let t = st.tensor("points").unwrap();
            assert_eq!(t.shape(), [2048, 3]);
            let pts: Vec<f32> = bytemuck::pod_collect_to_vec(t.data());
            for p in pts.chunks(3) {
                // Millimetre depths and a pose through JSON: on the scene within 2 mm.
                let d = scene.sdf(DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
                assert!(d.abs() < 2e-3, "{p:?} is {d} m from the scene");
            }
        }
        // More points than pixels: refused up front. More than are visible:
        // all visible ones, none repeated, and the message says so.
        let out = run("camera.json", &["--points", "400000"]);
        assert!(
            !out.status.success() && String::from_utf8_lossy(&out.stderr).contains("pixels"),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let out = run("camera.json", &["--points", "300000"]);
        let said = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success() && said.contains("none repeated"),
            "{said}"
        );
        let bytes = std::fs::read(dir.join("cloud.safetensors")).unwrap();
        let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        let pts: Vec<f32> = bytemuck::pod_collect_to_vec(st.tensor("points").unwrap().data());
        let n = pts.len() / 3;
        assert!(n < 300_000, "{n} points");
        let mut distinct: Vec<[u32; 3]> = pts
            .chunks(3)
            .map(|p| [p[0].to_bits(), p[1].to_bits(), p[2].to_bits()])
            .collect();
        distinct.sort_unstable();
        distinct.dedup();
        assert_eq!(distinct.len(), n, "no point is repeated");
        // Calibration that does not match the image, and none at all.
        let small = Calibration {
            intrinsics: small_intrinsics(),
            pose: Pose::of(camera),
        };
        std::fs::write(
            dir.join("small.json"),
            serde_json::to_string(&small).unwrap(),
        )
        .unwrap();
        let out = run("small.json", &[]);
        assert!(!out.status.success());
        assert!(
            String::from_utf8_lossy(&out.stderr).contains("640 × 480"),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let out = run("missing.json", &[]);
        assert!(!out.status.success());
        assert!(String::from_utf8_lossy(&out.stderr).contains("missing.json"));
    });
}

#[test]
fn the_voxel_filter_keeps_one_point_per_voxel_nearest_its_centroid() {
    use avoid_everything::perception::depth::voxel_filter;
    // Three points in voxel (0, 0, 0) of edge 0.1, one in (1, 0, 0), one in (0, 0, −1).
    let pts = [
        [0.01, 0.01, 0.01],
        [0.05, 0.05, 0.05],
        [0.09, 0.09, 0.09],
        [0.15, 0.02, 0.02],
        [0.02, 0.02, -0.05],
    ];
    let mut got = voxel_filter(&pts, 0.1);
    got.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let mut want = vec![[0.05, 0.05, 0.05], [0.15, 0.02, 0.02], [0.02, 0.02, -0.05]];
    want.sort_by(|a, b| a.partial_cmp(b).unwrap());
    assert_eq!(got, want);
}

#[test]
fn a_policy_steps_from_a_depth_frame() {
    testing::each_device(|| {
        use avoid_everything::model::config::MpiFormerConfig;
        use avoid_everything::model::weights::MpiFormerWeights;
        use avoid_everything::perception::depth::{DepthObserver, Downsample};
        use avoid_everything::policy::{Observation, Policy};
        let gpu = testing::gpu();
        let robot = Robot::panda().unwrap();
        let k = small_intrinsics();
        let (scene, camera, mut rng) = cubby_view(206, false);
        let q = robot.neutral.clone();
        let mut rig = DepthRig::new(gpu, &robot, 1, scene.primitives().len(), k, BOUNDS).unwrap();
        let depth = rig
            .render(
                gpu,
                &[View {
                    camera,
                    obstacles: &scene,
                    q: Some(&q),
                }],
            )
            .unwrap()
            .remove(0)
            .depth;
        let config = MpiFormerConfig {
            d_model: 32,
            n_layers: 1,
            ff_width: 64,
            obstacle_points: 256,
            ..MpiFormerConfig::default()
        };
        let w = MpiFormerWeights::random(config, &mut rng).unwrap();
        let mut policy = Policy::new(gpu, &w, &robot, 1).unwrap();
        let target = robot.target_pose(&robot.neutral).unwrap();
        let mut observer = DepthObserver::new(gpu, &robot, k, 256, Downsample::Uniform, 3).unwrap();
        let got = policy
            .step_depth(gpu, &mut observer, &q, target, (camera, &depth))
            .unwrap();
        // The same as stepping on the points a same-seeded observer makes.
        let mut twin = DepthObserver::new(gpu, &robot, k, 256, Downsample::Uniform, 3).unwrap();
        let points = twin
            .observe(
                gpu,
                avoid_everything::perception::depth::CameraFrame {
                    camera,
                    depth: &depth,
                    q: &q,
                },
            )
            .unwrap();
        let want = policy
            .step(
                gpu,
                &[Observation {
                    q: &q,
                    target,
                    obstacle_points: &points,
                }],
            )
            .unwrap()
            .remove(0);
        assert_eq!(got, want);
    });
}
