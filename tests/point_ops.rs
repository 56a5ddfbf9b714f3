//! The sampling hierarchy (FPS and ball query, every level in one dispatch
//! each) on the GPU against the CPU twins: indices exactly.

use avoid_everything::gpu::{counters, Recorder};
use avoid_everything::model::ball_query;
use avoid_everything::model::fps::{self, kept, FpsRule, FpsStart};
use avoid_everything::model::sampling::{FpsReduction, Sampling, SamplingShape};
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

/// One level of one example from the CPU twins: indices, neighbours, counts, centres.
type CpuLevel = (Vec<u32>, Vec<u32>, Vec<u32>, Vec<[f32; 3]>);

/// The CPU twins down the same hierarchy, level by level.
fn cpu_hierarchy(
    pts: &[[f32; 3]],
    radii: &[f32],
    starts: &[u32],
    max: usize,
    rule: FpsRule,
    counts: Option<&[usize]>,
) -> Vec<CpuLevel> {
    let mut sources = pts.to_vec();
    radii
        .iter()
        .zip(starts)
        .enumerate()
        .map(|(l, (&r, &start))| {
            let k = counts.map_or_else(|| kept(sources.len(), 0.25), |c| c[l]);
            let idx = fps::cpu::fps_with(&sources, k, start, rule);
            let (nbr, count) = ball_query::cpu::ball_query(&sources, &idx, r, max);
            let centres: Vec<[f32; 3]> = idx.iter().map(|&i| sources[i as usize]).collect();
            sources = centres.clone();
            (idx, nbr, count, centres)
        })
        .collect()
}

/// Runs the sampling hierarchy on `batch` clouds of `n` points and checks every
/// level against the CPU twins: indices, neighbours and counts exactly, centres
/// bit for bit. Returns the number of saturated balls per level.
fn check_sampling(seed: u64, batch: usize, n: usize, radii: &[f32], start: FpsStart) -> Vec<usize> {
    check_sampling_with(
        seed,
        batch,
        n,
        radii,
        start,
        FpsRule::TorchCluster,
        None,
        64,
    )
}

/// FPS's reductions this device runs: the tree everywhere, subgroups where
/// the adapter has them (lavapipe does, with subgroups of 8).
fn reductions(gpu: &avoid_everything::gpu::Gpu) -> Vec<FpsReduction> {
    match FpsReduction::for_gpu(gpu) {
        FpsReduction::Subgroup if !gpu.is_host() => {
            vec![FpsReduction::Tree, FpsReduction::Subgroup]
        }
        _ => vec![FpsReduction::Tree],
    }
}

#[allow(clippy::too_many_arguments)]
fn check_sampling_with(
    seed: u64,
    batch: usize,
    n: usize,
    radii: &[f32],
    start: FpsStart,
    rule: FpsRule,
    counts: Option<Vec<usize>>,
    max: usize,
) -> Vec<usize> {
    let gpu = testing::gpu();
    let mut saturated = Vec::new();
    for reduction in reductions(gpu) {
        saturated = check_sampling_by(
            seed,
            batch,
            n,
            radii,
            start,
            rule,
            counts.clone(),
            max,
            reduction,
        );
    }
    saturated
}

#[allow(clippy::too_many_arguments)]
fn check_sampling_by(
    seed: u64,
    batch: usize,
    n: usize,
    radii: &[f32],
    start: FpsStart,
    rule: FpsRule,
    counts: Option<Vec<usize>>,
    max: usize,
    reduction: FpsReduction,
) -> Vec<usize> {
    let gpu = testing::gpu();
    let mut rng = testing::rng(seed);
    let mut pts = clouds(&mut rng, batch, n);
    // A few points at the origin: pointnet2_ops' FPS never picks them.
    for p in pts.iter_mut().skip(3).step_by(97) {
        *p = [0.01, -0.01, 0.0];
    }
    let pos = upload(gpu, &pts);
    let shape = SamplingShape {
        batch,
        n,
        ratio: 0.25,
        counts: counts.clone(),
        rule,
        radii: radii.to_vec(),
        max_neighbours: max,
    };
    let sampling = Sampling::with_reduction(gpu, &pos, &shape, reduction).unwrap();
    sampling.set_start(gpu, start).unwrap();
    let ((), used) = counters::count(|| {
        let mut rec = Recorder::new(gpu, "sampling");
        sampling.record(&mut rec);
        rec.run().unwrap();
    });
    assert_eq!(used.dispatches, 2, "FPS and ball query, all levels: {used}");
    let starts = sampling.start_indices(start);
    let mut saturated = vec![0; radii.len()];
    for b in 0..batch {
        let ex_starts: Vec<u32> = starts.iter().map(|s| s[b]).collect();
        let ex = &pts[b * n..(b + 1) * n];
        let want = cpu_hierarchy(ex, radii, &ex_starts, max, rule, counts.as_deref());
        if rule == FpsRule::Pointnet2 {
            let near = |i: u32| ex[i as usize].iter().map(|v| v * v).sum::<f32>() <= 1e-3;
            assert!(
                !want[0].0.iter().any(|&i| near(i)),
                "pointnet2 never picks a point near the origin"
            );
            assert!((0..n as u32).any(near), "the cloud has such points");
        }
        for (l, (idx, nbr, count, centres)) in want.iter().enumerate() {
            let lists = sampling.read_level(gpu, l).unwrap();
            let k = idx.len();
            let what = format!("level {l}, example {b}, n {n}, {start:?}, {reduction:?}");
            assert_eq!(&lists.idx[b * k..(b + 1) * k], &idx[..], "FPS {what}");
            let mut unique = idx.clone();
            unique.sort_unstable();
            unique.dedup();
            assert_eq!(unique.len(), k, "FPS picked a point twice, {what}");
            assert_eq!(
                &lists.count[b * k..(b + 1) * k],
                &count[..],
                "counts {what}"
            );
            assert_eq!(
                &lists.nbr[b * k * max..(b + 1) * k * max],
                &nbr[..],
                "neighbours {what}"
            );
            // Every centre is inside its own ball, so no ball is empty.
            assert!(count.iter().all(|&c| c >= 1), "{what}");
            saturated[l] += count.iter().filter(|&&c| c as usize == max).count();
            let got: Vec<[f32; 3]> = gpu.read(&sampling.centres[l]).unwrap()
                [b * k * 4..(b + 1) * k * 4]
                .chunks(4)
                .map(|p| [p[0], p[1], p[2]])
                .collect();
            assert_eq!(&got, centres, "centres {what}");
        }
    }
    saturated
}

#[test]
fn one_level_of_fps_and_ball_query_matches_the_cpu_twins() {
    testing::each_device(|| {
        for (seed, batch, n) in [(71, 3, 1001), (72, 1, 5), (73, 2, 777)] {
            for start in [FpsStart::First, FpsStart::Seeded(9)] {
                check_sampling(seed, batch, n, &[0.3], start);
            }
        }
        assert_eq!(
            (kept(6272, 0.25), kept(1568, 0.25), kept(392, 0.25)),
            (1568, 392, 98)
        );
    });
}

#[test]
fn the_three_level_hierarchy_matches_the_cpu_twins_and_truncates_by_index() {
    testing::each_device(|| {
        // The encoder's own sizes and radii, at batch 2.
        let saturated = check_sampling(74, 2, 6272, &[0.05, 0.3, 0.5], FpsStart::First);
        assert!(
            saturated[1] > 0 && saturated[2] > 0,
            "the large radii must overflow some balls: {saturated:?}"
        );
        check_sampling(75, 3, 900, &[0.1, 0.2], FpsStart::Seeded(4));
    });
}

#[test]
fn pointnet2_rules_with_fixed_counts_match_the_cpu_twins() {
    testing::each_device(|| {
        // MπNets: 512 then 128 centres, 128 neighbour slots.
        check_sampling_with(
            76,
            2,
            2000,
            &[0.05, 0.3],
            FpsStart::First,
            FpsRule::Pointnet2,
            Some(vec![512, 128]),
            128,
        );
    });
}

#[test]
fn bad_sampling_shapes_are_refused() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let pos = gpu.zeros::<f32>("pos", &[2, 10, 4]);
        let shape = |batch, n, radii: Vec<f32>, max| SamplingShape {
            batch,
            n,
            ratio: 0.25,
            counts: None,
            rule: FpsRule::TorchCluster,
            radii,
            max_neighbours: max,
        };
        for bad in [
            shape(2, 10, vec![], 64),
            shape(2, 10, vec![0.1; 4], 64),
            shape(2, 10, vec![-0.1], 64),
            shape(2, 10, vec![f32::NAN], 64),
            shape(2, 10, vec![0.1], 0),
            shape(3, 10, vec![0.1], 64),
            shape(0, 10, vec![0.1], 64),
        ] {
            assert!(Sampling::new(gpu, &pos, &bad).is_err(), "{bad:?}");
        }
    });
}
