//! FPS and ball query on the GPU against their CPU twins: indices exactly.

use avoid_everything::gpu::Recorder;
use avoid_everything::model::ball_query::{self, ball_query, EMPTY};
use avoid_everything::model::fps::{self, kept, Fps, FpsStart};
use avoid_everything::testing;
use rand::Rng;

/// `batch` clouds of `n` points: clustered (like a robot and boxes) so balls
/// overflow and FPS spreads over gaps.
fn clouds(rng: &mut testing::TestRng, batch: usize, n: usize) -> Vec<[f32; 3]> {
    (0..batch * n)
        .map(|i| {
            let cluster = (i * 7 / n) as f32;
            [
                cluster * 0.2 + rng.random_range(-0.05..0.05),
                rng.random_range(-0.5..0.5),
                rng.random_range(0.0..0.3) * (cluster + 1.0) / 7.0,
            ]
        })
        .collect()
}

fn upload(
    gpu: &avoid_everything::gpu::Gpu,
    pts: &[[f32; 3]],
) -> avoid_everything::gpu::GpuTensor<f32> {
    let flat: Vec<f32> = pts.iter().flat_map(|p| [p[0], p[1], p[2], 0.0]).collect();
    gpu.tensor("points", &[pts.len(), 4], &flat).unwrap()
}

#[test]
fn fps_matches_the_cpu_twin_index_for_index() {
    let gpu = testing::gpu();
    let mut rng = testing::rng(71);
    for (batch, n) in [(3, 1001), (2, 6272), (1, 5)] {
        let k = kept(n, 0.25);
        let pts = clouds(&mut rng, batch, n);
        let pos = upload(gpu, &pts);
        let out = gpu.filled::<u32>("fps out", &[batch, k], EMPTY).unwrap();
        let f = Fps::new(gpu, &pos, batch, n, k, &out).unwrap();
        for start in [FpsStart::First, FpsStart::Seeded(9)] {
            f.set_start(gpu, start).unwrap();
            let mut rec = Recorder::new(gpu, "fps");
            rec.dispatch(f.dispatch());
            rec.run().unwrap();
            let got = gpu.read(&out).unwrap();
            let starts = start.starts(batch, n);
            for b in 0..batch {
                let want = fps::cpu::fps(&pts[b * n..(b + 1) * n], k, starts[b]);
                assert_eq!(
                    &got[b * k..(b + 1) * k],
                    &want[..],
                    "example {b}, n {n}, {start:?}"
                );
                let mut unique = want.clone();
                unique.sort_unstable();
                unique.dedup();
                assert_eq!(unique.len(), k, "FPS picked a point twice");
            }
        }
    }
    assert_eq!(
        (kept(6272, 0.25), kept(1568, 0.25), kept(392, 0.25)),
        (1568, 392, 98)
    );
}

#[test]
fn ball_query_matches_the_cpu_twin_and_truncates_by_index() {
    let gpu = testing::gpu();
    let mut rng = testing::rng(72);
    let (batch, n, k, max) = (3, 777, 201, 64);
    let pts = clouds(&mut rng, batch, n);
    let centres: Vec<u32> = (0..batch * k)
        .map(|_| rng.random_range(0..n as u32))
        .collect();
    let pos = upload(gpu, &pts);
    let idx = gpu.tensor("centres", &[batch, k], &centres).unwrap();
    for radius in [0.05f32, 0.3] {
        let nbr = gpu.filled::<u32>("nbr", &[batch, k, max], 7).unwrap();
        let count = gpu.filled::<u32>("count", &[batch, k], 999).unwrap();
        let d = ball_query(gpu, &pos, &idx, batch, n, k, radius, max, &nbr, &count).unwrap();
        let mut rec = Recorder::new(gpu, "ball");
        rec.dispatch(&d);
        rec.run().unwrap();
        let (got_n, got_c) = (gpu.read(&nbr).unwrap(), gpu.read(&count).unwrap());
        let mut truncated = 0;
        for b in 0..batch {
            let (want_n, want_c) = ball_query::cpu::ball_query(
                &pts[b * n..(b + 1) * n],
                &centres[b * k..(b + 1) * k],
                radius,
                max,
            );
            assert_eq!(
                &got_c[b * k..(b + 1) * k],
                &want_c[..],
                "counts, example {b}, r {radius}"
            );
            assert_eq!(
                &got_n[b * k * max..(b + 1) * k * max],
                &want_n[..],
                "neighbours, example {b}, r {radius}"
            );
            truncated += want_c.iter().filter(|&&c| c as usize == max).count();
            // Every centre is inside its own ball, so no ball is empty.
            assert!(want_c.iter().all(|&c| c >= 1));
        }
        if radius > 0.1 {
            assert!(truncated > 0, "the large radius must overflow some balls");
        }
    }
    let bad = gpu.zeros::<u32>("nbr", &[1]);
    assert!(ball_query(gpu, &pos, &idx, batch, n, k, 0.1, max, &bad, &bad).is_err());
}
