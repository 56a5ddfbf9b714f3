//! One training set-abstraction layer on the GPU against an f64 reference
//! of the layer in training mode (BatchNorm over the real edges), and every
//! parameter's and the input features' gradient against central differences
//! of that reference, for L = Σ C ⊙ layer(x).

use avoid_everything::gpu::Recorder;
use avoid_everything::testing;
use avoid_everything::train::sa::{SaInputs, SaKind, SaLayerTrain, SaShape};
use rand::seq::SliceRandom;
use rand::Rng;

const EMPTY: u32 = u32::MAX;

struct Geometry {
    pos: Vec<f64>,
    centres: Vec<f64>,
    nbr: Vec<u32>,
    counts: Vec<u32>,
}

fn linear(x: &[f64], w: &[f64], b: &[f64], k: usize, n: usize) -> Vec<f64> {
    x.chunks(k)
        .flat_map(|row| {
            (0..n).map(move |j| b[j] + (0..k).map(|t| row[t] * w[t * n + j]).sum::<f64>())
        })
        .collect()
}

/// BatchNorm over the rows in `real` (batch statistics), then ReLU.
fn bn_relu(x: &[f64], real: &[usize], g: &[f64], b: &[f64]) -> Vec<f64> {
    let c = g.len();
    let n = real.len() as f64;
    let mut out = vec![0.0; x.len()];
    for ch in 0..c {
        let m = real.iter().map(|&r| x[r * c + ch]).sum::<f64>() / n;
        let v = real
            .iter()
            .map(|&r| (x[r * c + ch] - m).powi(2))
            .sum::<f64>()
            / n;
        for &r in real {
            out[r * c + ch] = (((x[r * c + ch] - m) / (v + 1e-5).sqrt()) * g[ch] + b[ch]).max(0.0);
        }
    }
    out
}

fn leaky(x: Vec<f64>) -> Vec<f64> {
    x.into_iter()
        .map(|v| if v < 0.0 { 0.01 * v } else { v })
        .collect()
}

/// The layer over real edges only, in f64; `p` in `kind.params()` order.
fn reference(s: &SaShape, geo: &Geometry, p: &[Vec<f64>], x: &[f64]) -> Vec<f64> {
    let [ci, c1, c2, c3] = s.widths;
    // Real edges as (centre row, source row).
    let mut edges = Vec::new();
    for b in 0..s.batch {
        for i in 0..s.k {
            for slot in 0..s.slots {
                let j = geo.nbr[s.nbr_offset + (b * s.k + i) * s.slots + slot];
                if j != EMPTY {
                    edges.push((b * s.k + i, b * s.n + j as usize));
                }
            }
        }
    }
    let mut pre1 = Vec::with_capacity(edges.len() * c1);
    for &(ctr, src) in &edges {
        for o in 0..c1 {
            let mut v = p[2][o];
            for t in 0..ci {
                v += x[src * ci + t] * p[0][t * c1 + o];
            }
            for a in 0..3 {
                v += (geo.pos[src * 4 + a] - geo.centres[ctr * 4 + a]) * p[1][a * c1 + o];
            }
            pre1.push(v);
        }
    }
    let all: Vec<usize> = (0..edges.len()).collect();
    let pre3 = match s.kind {
        SaKind::MpiFormer => {
            let r1 = bn_relu(&pre1, &all, &p[3], &p[4]);
            let r2 = bn_relu(&linear(&r1, &p[5], &p[6], c1, c2), &all, &p[7], &p[8]);
            linear(&r2, &p[9], &p[10], c2, c3)
        }
        SaKind::MpiNets => {
            let r1 = leaky(pre1);
            let r2 = leaky(linear(&r1, &p[3], &p[4], c1, c2));
            leaky(linear(&r2, &p[5], &p[6], c2, c3))
        }
    };
    let mut out = vec![f64::NEG_INFINITY; s.batch * s.k * c3];
    for (e, &(ctr, _)) in edges.iter().enumerate() {
        for o in 0..c3 {
            out[ctr * c3 + o] = out[ctr * c3 + o].max(pre3[e * c3 + o]);
        }
    }
    out
}

#[test]
fn the_training_sa_layer_matches_the_reference_and_its_differences() {
    testing::each_device(|| {
        check_layer(SaKind::MpiFormer);
    });
}

#[test]
fn the_mpinets_training_sa_layer_matches_the_reference_and_its_differences() {
    testing::each_device(|| {
        check_layer(SaKind::MpiNets);
    });
}

fn check_layer(kind: SaKind) {
    let gpu = testing::gpu();
    let s = SaShape {
        batch: 2,
        n: 14,
        k: 4,
        slots: 5,
        widths: [3, 8, 8, 6],
        nbr_offset: 3,
        kind,
    };
    let names = kind.params();
    let mut rng = testing::rng(80);
    let mut r = |n: usize, lo: f64, hi: f64| -> Vec<f64> {
        (0..n).map(|_| rng.random_range(lo..hi)).collect()
    };
    let mut geo = Geometry {
        pos: r(s.batch * s.n * 4, -1.0, 1.0),
        centres: r(s.batch * s.k * 4, -1.0, 1.0),
        nbr: vec![EMPTY; s.nbr_offset + s.batch * s.k * s.slots],
        counts: vec![],
    };
    let mut rng = testing::rng(81);
    for row in 0..s.batch * s.k {
        let count = rng.random_range(1..=s.slots);
        let mut sources: Vec<u32> = (0..s.n as u32).collect();
        sources.shuffle(&mut rng);
        for (slot, &j) in sources.iter().take(count).enumerate() {
            geo.nbr[s.nbr_offset + row * s.slots + slot] = j;
        }
        geo.counts.push(count as u32);
    }
    let mut rng = testing::rng(82);
    let params: Vec<Vec<f64>> = s
        .param_sizes()
        .iter()
        .enumerate()
        .map(|(i, &n)| {
            let gamma = names[i].ends_with("gamma");
            (0..n)
                .map(|_| {
                    if gamma {
                        rng.random_range(0.8..1.2)
                    } else {
                        rng.random_range(-0.6..0.6)
                    }
                })
                .collect()
        })
        .collect();
    let x: Vec<f64> = (0..s.batch * s.n * s.widths[0])
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let c: Vec<f64> = (0..s.batch * s.k * s.widths[3])
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();

    let f32s = |v: &[f64]| v.iter().map(|&a| a as f32).collect::<Vec<f32>>();
    let up = |l: &str, v: &[f64]| gpu.tensor(l, &[v.len()], &f32s(v)).unwrap();
    let (gpos, gcen) = (up("pos", &geo.pos), up("centres", &geo.centres));
    let gnbr = gpu.tensor("nbr", &[geo.nbr.len()], &geo.nbr).unwrap();
    let gcounts = gpu
        .tensor("counts", &[geo.counts.len()], &geo.counts)
        .unwrap();
    let values: Vec<Vec<f32>> = params.iter().map(|v| f32s(v)).collect();
    let inputs = SaInputs {
        pos: &gpos,
        centres: &gcen,
        nbr: &gnbr,
        counts: &gcounts,
        x: None,
        dx: None,
    };
    let layer = SaLayerTrain::new(gpu, s, &values, inputs).unwrap();
    gpu.write(&layer.x, &f32s(&x)).unwrap();
    gpu.write(&layer.dout, &f32s(&c)).unwrap();
    layer.zero_grads(gpu).unwrap();
    let mut rec = Recorder::new(gpu, "sa layer");
    layer.record_forward(&mut rec);
    layer.record_backward(&mut rec);
    rec.run().unwrap();

    let want = reference(&s, &geo, &params, &x);
    let got = gpu.read(&layer.out).unwrap();
    let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for (i, (a, b)) in got.iter().zip(&want).enumerate() {
        assert!(
            (*a as f64 - b).abs() <= 1e-5 * scale,
            "out[{i}]: {a} vs {b}"
        );
    }
    // Running statistics moved from (0, 1) by momentum 0.1.
    if kind == SaKind::MpiFormer {
        let run1 = gpu.read(&layer.running[0]).unwrap();
        assert!(
            run1.iter().take(8).any(|&m| m.abs() > 1e-4),
            "running mean unchanged"
        );
    }

    let loss = |p: &[Vec<f64>], x: &[f64]| -> f64 {
        reference(&s, &geo, p, x)
            .iter()
            .zip(&c)
            .map(|(a, b)| a * b)
            .sum()
    };
    let h = 1e-6;
    let check = |name: &str, got: &[f32], fd: &[f64]| {
        let scale = fd.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        // A bias straight before a BatchNorm has no effect, so no gradient.
        if kind == SaKind::MpiFormer && (name == "b1" || name == "b2") {
            assert!(scale < 1e-6, "{name}: {scale}");
            assert!(got.iter().all(|g| g.abs() < 1e-4), "{name}: {got:?}");
            return;
        }
        assert!(
            scale > 1e-4,
            "{name}: the sampled gradients vanish ({scale})"
        );
        for (i, (g, f)) in got.iter().zip(fd).enumerate() {
            assert!(
                (*g as f64 - f).abs() <= 2e-3 * scale,
                "{name}[{i}]: GPU {g}, central differences {f} (scale {scale})"
            );
        }
    };
    for (k, name) in names.iter().enumerate() {
        let got = gpu.read(&layer.grads[k]).unwrap();
        let n = params[k].len();
        let idx: Vec<usize> = (0..n).step_by((n / 24).max(1)).collect();
        let fd: Vec<f64> = idx
            .iter()
            .map(|&i| {
                let mut p = params.clone();
                p[k][i] += h;
                let up = loss(&p, &x);
                p[k][i] -= 2.0 * h;
                (up - loss(&p, &x)) / (2.0 * h)
            })
            .collect();
        let sampled: Vec<f32> = idx.iter().map(|&i| got[i]).collect();
        check(name, &sampled, &fd);
    }
    let got = gpu.read(&layer.dx).unwrap();
    let fd: Vec<f64> = (0..x.len())
        .map(|i| {
            let mut xp = x.clone();
            xp[i] += h;
            let up = loss(&params, &xp);
            xp[i] -= 2.0 * h;
            (up - loss(&params, &xp)) / (2.0 * h)
        })
        .collect();
    check("dx", &got, &fd);
}
