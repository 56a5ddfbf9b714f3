//! Training-time obstacle surface points on the GPU: the kernel against its
//! twin, every point on the surface of the primitive it was allocated to,
//! the released area allocation, the cloud's other slices untouched, seeds.

use avoid_everything::gpu::Recorder;
use avoid_everything::scene::collision::GpuScenes;
use avoid_everything::scene::env::cubby::CubbyParams;
use avoid_everything::scene::env::tabletop;
use avoid_everything::scene::Obstacles;
use avoid_everything::testing;
use avoid_everything::train::surface::{cpu, offsets, SurfacePoints};

const N: usize = 4096;
const STRIDE: usize = 6272;
const OFFSET: usize = 2048;

fn scenes() -> Vec<Obstacles> {
    let mut rng = testing::rng(90);
    let cubby = CubbyParams::sample(&mut rng).obstacles();
    let table = (0..50)
        .find_map(|_| tabletop::sample_scene(&mut rng).filter(|(s, _)| !s.cylinders.is_empty()))
        .expect("a tabletop with a cylinder")
        .0;
    vec![cubby, table]
}

#[test]
fn surface_points_match_the_twin_and_lie_on_their_primitives() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let scenes = scenes();
        let refs: Vec<&Obstacles> = scenes.iter().collect();
        let max_prims = scenes.iter().map(|s| s.primitives().len()).max().unwrap();
        let g = GpuScenes::new(gpu, scenes.len(), max_prims).unwrap();
        g.set(gpu, &refs).unwrap();
        let cloud = gpu.zeros::<f32>("cloud", &[scenes.len() * STRIDE * 4]);
        let sampler = SurfacePoints::new(gpu, &g, N, &cloud, OFFSET, STRIDE, 1.0).unwrap();
        sampler.set_scenes(gpu, &refs).unwrap();
        let draw = |seed: u32| {
            let mut rec = Recorder::new(gpu, "surface points");
            sampler.record(gpu, &mut rec, seed);
            rec.run().unwrap();
            gpu.read(&cloud).unwrap()
        };
        let got = draw(5);
        for (b, scene) in scenes.iter().enumerate() {
            let want = cpu::surface_points(scene, b, N, 5).unwrap();
            let prims = scene.primitives();
            let off = offsets(&[scene], prims.len(), N).unwrap();
            for (i, w) in want.iter().enumerate() {
                let e = (b * STRIDE + OFFSET + i) * 4;
                let p = glam::DVec3::new(got[e] as f64, got[e + 1] as f64, got[e + 2] as f64);
                assert!(p.distance(*w) < 1e-4, "scene {b} point {i}: {p} vs {}", *w);
                assert_eq!(got[e + 3], 1.0, "label");
                let m = (0..prims.len())
                    .find(|&m| (off[m + 1] as usize) > i)
                    .unwrap();
                let d = prims[m].sdf(p);
                assert!(
                    d.abs() < 1e-4,
                    "scene {b} point {i} is {d} m off primitive {m}"
                );
            }
            // The allocation is the released one and fills exactly N points.
            assert_eq!(*off.last().unwrap() as usize, N);
            // The robot and target slices are untouched.
            let robot = &got[b * STRIDE * 4..(b * STRIDE + OFFSET) * 4];
            let target = &got[(b * STRIDE + OFFSET + N) * 4..(b + 1) * STRIDE * 4];
            assert!(robot.iter().chain(target).all(|&v| v == 0.0));
        }
        // The cubby floor (2 m × 2 m, both sides counted) takes its area share,
        // about half of the points (rounding moves a few).
        let prims = scenes[0].primitives();
        let floor = offsets(&[&scenes[0]], prims.len(), N).unwrap()[1] as f64;
        let total: f64 = prims.iter().map(|p| p.surface_area()).sum();
        let share = N as f64 * prims[0].surface_area() / total;
        assert!(
            (floor - share).abs() <= 8.0 && share > 0.4 * N as f64,
            "floor got {floor} points, its share is {share}"
        );
        // Same seed, same points; another seed, other points.
        assert_eq!(draw(5), got);
        let other = draw(6);
        let moved = (0..scenes.len() * STRIDE)
            .filter(|&k| (0..3).any(|c| other[k * 4 + c] != got[k * 4 + c]))
            .count();
        assert!(
            moved > scenes.len() * N * 9 / 10,
            "only {moved} points moved"
        );
    });
}

#[test]
fn bad_scenes_and_outputs_are_refused() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let g = GpuScenes::new(gpu, 2, 4).unwrap();
        let small = gpu.zeros::<f32>("cloud", &[100]);
        assert!(SurfacePoints::new(gpu, &g, N, &small, OFFSET, STRIDE, 1.0).is_err());
        let empty = Obstacles::default();
        let err = offsets(&[&empty], 4, N).unwrap_err();
        assert!(err.to_string().contains("0 primitives"), "{err}");
    });
}
