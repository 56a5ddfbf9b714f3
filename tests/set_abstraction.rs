//! A set-abstraction layer on the GPU after its sampling (BatchNorm folded, first Linear split,
//! packed edges, per-edge GEMMs over a device row count, max pool) against the unfolded f64 PointNetConv reference.
//!
//! Tolerance |gpu − cpu| ≤ 2e-4 + 1e-4·|cpu|: three f32 Linears of width ≤ 256
//! with folded BatchNorms (a reordering of the same arithmetic) accumulate a
//! few 1e-6 relative; a wrong edge, column order or fold errs by ≥ 1e-2.

use avoid_everything::gpu::{counters, Recorder};
use avoid_everything::model::ball_query;
use avoid_everything::model::fps::{self, FpsRule};
use avoid_everything::model::sa::{cpu, SaLayer, SaWeights};
use avoid_everything::model::sampling::{Sampling, SamplingShape};
use avoid_everything::testing::{self, Tolerance};
use rand::Rng;

fn check_layer(
    channels: [usize; 4],
    batch: usize,
    n: usize,
    radius: f32,
    seed: u64,
    max_edge_bytes: Option<u64>,
    chunks: u64,
) {
    let gpu = testing::gpu();
    let mut rng = testing::rng(seed);
    let w = SaWeights::random(&mut rng, channels);
    let c_in = w.in_features();
    let pts: Vec<[f32; 3]> = (0..batch * n)
        .map(|_| {
            [
                rng.random_range(-0.5..0.5),
                rng.random_range(-0.5..0.5),
                rng.random_range(0.0..0.6),
            ]
        })
        .collect();
    let x = testing::uniform(&mut rng, batch * n * c_in, -1.0, 1.0);
    let flat: Vec<f32> = pts.iter().flat_map(|p| [p[0], p[1], p[2], 0.0]).collect();
    let pos = gpu.tensor("pos", &[batch, n, 4], &flat).unwrap();
    let gx = gpu.tensor("x", &[batch, n, c_in], &x).unwrap();
    let shape = SamplingShape {
        batch,
        n,
        ratio: 0.25,
        counts: None,
        rule: FpsRule::TorchCluster,
        radii: vec![radius],
        max_neighbours: 64,
    };
    let sampling = Sampling::new(gpu, &pos, &shape).unwrap();
    let layer = SaLayer::new(gpu, &w, &sampling, 0, &pos, &gx, max_edge_bytes).unwrap();
    let ((), used) = counters::count(|| {
        let mut rec = Recorder::new(gpu, "sa");
        sampling.record(&mut rec);
        layer.record(&mut rec);
        rec.run().unwrap();
    });
    // FPS and ball query, the source GEMM, then 5 per edge chunk (offsets,
    // edge_hidden, two GEMMs, max_pool).
    assert_eq!(
        (used.dispatches, used.submits),
        (3 + 5 * chunks, 1),
        "{used}"
    );

    let k = layer.k;
    let (got_idx, got_centres, got) = (
        sampling.read_level(gpu, 0).unwrap().idx,
        gpu.read(&sampling.centres[0]).unwrap(),
        gpu.read(&layer.features).unwrap(),
    );
    let c_out = w.out_features();
    let mut saturated = 0;
    for b in 0..batch {
        let p = &pts[b * n..(b + 1) * n];
        let idx = fps::cpu::fps(p, k, 0);
        assert_eq!(&got_idx[b * k..(b + 1) * k], &idx[..]);
        for (i, &ci) in idx.iter().enumerate() {
            let c = &got_centres[(b * k + i) * 4..(b * k + i) * 4 + 3];
            assert_eq!(c, &p[ci as usize][..], "centre {i} of example {b}");
        }
        let (nbr, count) = ball_query::cpu::ball_query(p, &idx, radius, 64);
        saturated += count.iter().filter(|&&c| c == 64).count();
        let want = cpu::set_abstraction(
            &w,
            &x[b * n * c_in..(b + 1) * n * c_in],
            p,
            &idx,
            &nbr,
            &count,
            64,
        );
        testing::assert_close(
            &format!("SA {channels:?}, example {b}"),
            &got[b * k * c_out..(b + 1) * k * c_out],
            &want,
            Tolerance {
                abs: 2e-4,
                rel: 1e-4,
            },
        );
    }
    assert!(
        saturated > 0 || radius < 0.1,
        "some balls should hold 64 neighbours"
    );
}

#[test]
fn sa1_widths_match_the_reference() {
    testing::each_device(|| {
        check_layer([4 + 3, 64, 64, 64], 2, 1001, 0.05, 81, None, 1);
        check_layer([4 + 3, 64, 64, 64], 1, 700, 0.3, 82, None, 1);
    });
}

#[test]
fn sa2_widths_match_the_reference() {
    testing::each_device(|| {
        check_layer([64 + 3, 128, 128, 256], 2, 392, 0.3, 83, None, 1);
    });
}

#[test]
fn the_edge_stage_runs_in_chunks_that_fit_the_binding_limit() {
    testing::each_device(|| {
        // One example's widest edge buffer: 175 centres × 64 slots × 64 × 4 B = 2.9 MB;
        // a 3 MB limit forces one example per chunk.
        check_layer([4 + 3, 64, 64, 64], 3, 700, 0.3, 85, Some(3_000_000), 3);
        // Two examples per chunk, the last chunk short.
        check_layer([4 + 3, 64, 64, 64], 3, 700, 0.3, 86, Some(6_000_000), 2);
    });
}

#[test]
fn bn_folding_is_exact_in_f64_terms() {
    let mut rng = testing::rng(84);
    let w = SaWeights::random(&mut rng, [7, 8, 8, 4]);
    let folded = w.lins[0].fold(&w.norms[0]);
    let h: Vec<f64> = (0..7).map(|_| rng.random_range(-1.0..1.0)).collect();
    for o in 0..8 {
        let lin = &w.lins[0];
        let y = lin.bias[o] as f64
            + (0..7)
                .map(|q| lin.weight[o * 7 + q] as f64 * h[q])
                .sum::<f64>();
        let bn = &w.norms[0];
        let want = (y - bn.running_mean[o] as f64) / (bn.running_var[o] as f64 + 1e-5).sqrt()
            * bn.weight[o] as f64
            + bn.bias[o] as f64;
        let got = folded.bias[o] as f64
            + (0..7)
                .map(|q| folded.weight[o * 7 + q] as f64 * h[q])
                .sum::<f64>();
        assert!((got - want).abs() < 1e-5, "output {o}: {got} vs {want}");
    }
}
