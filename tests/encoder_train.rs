//! One training encoder layer on the GPU: its forward against an f64
//! reference of the pre-norm layer, and every parameter's and the input's
//! gradient against central differences of that reference, for
//! L = Σ C ⊙ layer(x).

use avoid_everything::gpu::Recorder;
use avoid_everything::ops::attention::backward::cpu::attention_dropped;
use avoid_everything::ops::attention::AttnShape;
use avoid_everything::ops::dropout::{cpu::keep, site_seed};
use avoid_everything::testing;
use avoid_everything::train::encoder::{
    EncoderLayerTrain, LayerParams, LayerShape, SITE_ATTN_BRANCH, SITE_FF_BRANCH, SITE_FF_HIDDEN,
    SITE_PROBS,
};
use rand::Rng;

fn layernorm(x: &[f64], g: &[f64], b: &[f64]) -> Vec<f64> {
    let d = g.len();
    x.chunks(d)
        .flat_map(|row| {
            let m = row.iter().sum::<f64>() / d as f64;
            let v = row.iter().map(|x| (x - m).powi(2)).sum::<f64>() / d as f64;
            let s = 1.0 / (v + 1e-5).sqrt();
            (0..d)
                .map(move |c| (row[c] - m) * s * g[c] + b[c])
                .collect::<Vec<_>>()
        })
        .collect()
}

fn linear(x: &[f64], w: &[f64], b: &[f64], k: usize, n: usize) -> Vec<f64> {
    x.chunks(k)
        .flat_map(|row| {
            (0..n).map(move |j| b[j] + (0..k).map(|t| row[t] * w[t * n + j]).sum::<f64>())
        })
        .collect()
}

/// Inverted dropout of site `site` as the layer draws it under `drop`.
fn dropped(v: &[f64], drop: Option<(u32, f64)>, site: u32) -> Vec<f64> {
    let Some((seed, rate)) = drop else {
        return v.to_vec();
    };
    let s = site_seed(seed, site);
    v.iter()
        .enumerate()
        .map(|(i, &a)| {
            if keep(s, i as u32, rate) {
                a / (1.0 - rate)
            } else {
                0.0
            }
        })
        .collect()
}

/// The layer in f64 from the twelve parameters in `LayerParams::named`
/// order, with the layer's dropout masks under `drop` = (seed, rate).
fn reference(s: &LayerShape, p: &[Vec<f64>], x: &[f64], drop: Option<(u32, f64)>) -> Vec<f64> {
    let (d, ff) = (s.d, s.ff);
    let z1 = layernorm(x, &p[0], &p[1]);
    let qkv = linear(&z1, &p[2], &p[3], d, 3 * d);
    let shape = AttnShape {
        batch: s.batch,
        tokens: s.tokens,
        heads: s.heads,
        head_dim: d / s.heads,
        q_begin: 0,
    };
    let probs = drop.map(|(seed, rate)| (site_seed(seed, SITE_PROBS), rate));
    let att = attention_dropped(&qkv, &shape, probs);
    let o = dropped(&linear(&att, &p[4], &p[5], d, d), drop, SITE_ATTN_BRANCH);
    let x1: Vec<f64> = x.iter().zip(&o).map(|(a, b)| a + b).collect();
    let z2 = layernorm(&x1, &p[6], &p[7]);
    let h = linear(&z2, &p[8], &p[9], d, ff);
    let g: Vec<f64> = h
        .iter()
        .map(|&v| 0.5 * v * (1.0 + libm::erf(v / std::f64::consts::SQRT_2)))
        .collect();
    let g = dropped(&g, drop, SITE_FF_HIDDEN);
    let f = dropped(&linear(&g, &p[10], &p[11], ff, d), drop, SITE_FF_BRANCH);
    x1.iter().zip(&f).map(|(a, b)| a + b).collect()
}

#[test]
fn the_training_layer_matches_the_reference_and_its_differences() {
    testing::each_device(|| {
        check_layer(None);
    });
}

#[test]
fn the_layer_with_dropout_matches_the_reference_with_its_masks() {
    testing::each_device(|| {
        check_layer(Some((2024, 0.1)));
    });
}

fn check_layer(drop: Option<(u32, f64)>) {
    let gpu = testing::gpu();
    let s = LayerShape {
        batch: 2,
        tokens: 5,
        d: 16,
        heads: 2,
        ff: 32,
    };
    let mut rng = testing::rng(70);
    let params = LayerParams::random(&s, &mut rng);
    let n = s.batch * s.tokens * s.d;
    let x: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let c: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let p64: Vec<Vec<f64>> = params
        .named()
        .iter()
        .map(|(_, v)| v.iter().map(|&a| a as f64).collect())
        .collect();

    let rate = drop.map_or(0.0, |(_, r)| r);
    let layer = EncoderLayerTrain::with_dropout(gpu, s, &params, rate).unwrap();
    if let Some((seed, _)) = drop {
        layer.set_dropout_seed(gpu, seed);
    }
    let f32s = |v: &[f64]| v.iter().map(|&a| a as f32).collect::<Vec<f32>>();
    gpu.write(&layer.x, &f32s(&x)).unwrap();
    gpu.write(&layer.dout, &f32s(&c)).unwrap();
    layer.zero_grads(gpu).unwrap();
    let mut rec = Recorder::new(gpu, "layer");
    layer.record_forward(&mut rec);
    layer.record_backward(&mut rec);
    rec.run().unwrap();

    let want = reference(&s, &p64, &x, drop);
    if drop.is_some() {
        let plain = reference(&s, &p64, &x, None);
        assert!(
            plain.iter().zip(&want).any(|(a, b)| (a - b).abs() > 1e-3),
            "the masks change nothing: the test tests nothing"
        );
    }
    let got = gpu.read(&layer.out).unwrap();
    let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for (i, (a, b)) in got.iter().zip(&want).enumerate() {
        assert!(
            (*a as f64 - b).abs() <= 1e-5 * scale,
            "out[{i}]: {a} vs {b}"
        );
    }

    let loss = |p: &[Vec<f64>], x: &[f64]| -> f64 {
        reference(&s, p, x, drop)
            .iter()
            .zip(&c)
            .map(|(a, b)| a * b)
            .sum()
    };
    let h = 1e-5;
    let check = |name: &str, got: &[f32], fd: &dyn Fn(usize) -> f64, len: usize| {
        let fds: Vec<f64> = (0..len).map(fd).collect();
        let scale = fds.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(
            scale > 1e-4,
            "{name}: the sampled gradients vanish ({scale})"
        );
        for i in 0..len {
            let g = got[i] as f64;
            assert!(
                (g - fds[i]).abs() <= 2e-3 * scale,
                "{name}[{i}]: GPU {g}, central differences {} (scale {scale})",
                fds[i]
            );
        }
    };
    for (k, (name, v)) in params.named().iter().enumerate() {
        let got = gpu.read(&layer.grads[k]).unwrap();
        // Up to 24 entries per tensor, spread over it.
        let step = (v.len() / 24).max(1);
        let idx: Vec<usize> = (0..v.len()).step_by(step).collect();
        let fd = |j: usize| {
            let i = idx[j];
            let mut p = p64.clone();
            p[k][i] += h;
            let up = loss(&p, &x);
            p[k][i] -= 2.0 * h;
            (up - loss(&p, &x)) / (2.0 * h)
        };
        let sampled: Vec<f32> = idx.iter().map(|&i| got[i]).collect();
        check(name, &sampled, &fd, idx.len());
    }
    let got = gpu.read(&layer.dx).unwrap();
    let fd = |i: usize| {
        let mut xp = x.clone();
        xp[i] += h;
        let up = loss(&p64, &xp);
        xp[i] -= 2.0 * h;
        (up - loss(&p64, &xp)) / (2.0 * h)
    };
    check("dx", &got, &fd, n);
}
