//! Backward kernels: each GPU pass against its f64 twin on random inputs,
//! and each twin against central differences of an independent f64 forward
//! of L = Σ C ⊙ layer(x) (so dL/dy = C).

use avoid_everything::gpu::gemm::{cpu::activate, Activation};
use avoid_everything::gpu::{Gpu, GpuTensor, Recorder};
use avoid_everything::ops::activation::{derivative, ActivationBackward, ActivationForward};
use avoid_everything::ops::attention::backward::{cpu as attn_cpu, AttentionBackward};
use avoid_everything::ops::attention::{attention_with, AttnParams, AttnShape};
use avoid_everything::ops::batchnorm::{cpu as bn_cpu, BatchNormTensors, BatchNormTrain};
use avoid_everything::ops::dropout::{cpu as drop_cpu, Dropout};
use avoid_everything::ops::layernorm::backward::{
    cpu as ln_cpu, LayerNormBackward, LayerNormGrads,
};
use avoid_everything::ops::linear::{cpu as lin_cpu, LinearBackward, LinearGrads};
use avoid_everything::ops::sa::edges_backward::{
    cpu as edge_cpu, EdgeBackward, EdgeShape, EdgeTensors,
};
use avoid_everything::ops::sa::pool_train::{cpu as pool_cpu, MaxPoolTrain, PoolTensors};
use avoid_everything::ops::sa::EMPTY;
use avoid_everything::ops::tokens::backward::{EmbeddingBackward, FeatureGrads, TokenGrads};
use avoid_everything::ops::tokens::cpu as tok_cpu;
use avoid_everything::testing;
use rand::Rng;

fn random(n: usize, lo: f64, hi: f64, seed: u64) -> Vec<f64> {
    let mut rng = testing::rng(seed);
    (0..n).map(|_| rng.random_range(lo..hi)).collect()
}

fn upload(gpu: &Gpu, label: &str, v: &[f64]) -> GpuTensor<f32> {
    let f: Vec<f32> = v.iter().map(|&x| x as f32).collect();
    gpu.tensor(label, &[v.len()], &f).unwrap()
}

fn read(gpu: &Gpu, t: &GpuTensor<f32>) -> Vec<f64> {
    gpu.read(t).unwrap().into_iter().map(|v| v as f64).collect()
}

fn assert_near(what: &str, got: &[f64], want: &[f64], rel: f64) {
    let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-12);
    for (i, (a, b)) in got.iter().zip(want).enumerate() {
        assert!(
            (a - b).abs() <= rel * scale,
            "{what}[{i}]: {a} vs {b} (scale {scale})"
        );
    }
}

/// Central differences of `f` at `x` for a few coordinates.
fn fd_check(what: &str, x: &[f64], grad: &[f64], f: impl Fn(&[f64]) -> f64) {
    let h = 1e-6;
    let mut x = x.to_vec();
    for i in (0..x.len()).step_by((x.len() / 11).max(1)) {
        let x0 = x[i];
        x[i] = x0 + h;
        let up = f(&x);
        x[i] = x0 - h;
        let down = f(&x);
        x[i] = x0;
        let fd = (up - down) / (2.0 * h);
        assert!(
            (fd - grad[i]).abs() <= 1e-6 * fd.abs().max(1.0),
            "{what}[{i}]: analytic {}, central differences {fd}",
            grad[i]
        );
    }
}

#[test]
fn linear_backward_matches_its_twin_and_differences() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let (m, k, n) = (13, 20, 9);
        let (x, w, b, c) = (
            random(m * k, -1.0, 1.0, 1),
            random(k * n, -1.0, 1.0, 2),
            random(n, -1.0, 1.0, 3),
            random(m * n, -1.0, 1.0, 4),
        );
        let loss = |x: &[f64], w: &[f64], b: &[f64]| -> f64 {
            let mut l = 0.0;
            for i in 0..m {
                for j in 0..n {
                    let y: f64 = (0..k).map(|t| x[i * k + t] * w[t * n + j]).sum::<f64>() + b[j];
                    l += c[i * n + j] * y;
                }
            }
            l
        };
        let (dx, dw, db) = lin_cpu::linear_backward(&x, &w, &c, m, k, n);
        fd_check("dX", &x, &dx, |x| loss(x, &w, &b));
        fd_check("dW", &w, &dw, |w| loss(&x, w, &b));
        fd_check("db", &b, &db, |b| loss(&x, &w, b));

        let (gx, gw, gdy) = (
            upload(gpu, "x", &x),
            upload(gpu, "w", &w),
            upload(gpu, "dy", &c),
        );
        let (gdx, gdw, gdb) = (
            gpu.zeros::<f32>("dx", &[m * k]),
            gpu.zeros::<f32>("dw", &[k * n]),
            gpu.zeros::<f32>("db", &[n]),
        );
        let t = LinearGrads {
            x: &gx,
            w: &gw,
            dy: &gdy,
            dx: Some(&gdx),
            dw: &gdw,
            db: Some(&gdb),
        };
        let back = LinearBackward::new(gpu, m, k, n, t, false, true).unwrap();
        for pass in 1..=2 {
            let mut rec = Recorder::new(gpu, "linear backward");
            back.record(&mut rec);
            rec.run().unwrap();
            // dX is overwritten each pass; dW and db accumulate.
            let p = pass as f64;
            assert_near("dX", &read(gpu, &gdx), &dx, 1e-5);
            let scaled = |v: &[f64]| v.iter().map(|x| x * p).collect::<Vec<_>>();
            assert_near("dW", &read(gpu, &gdw), &scaled(&dw), 1e-5);
            assert_near("db", &read(gpu, &gdb), &scaled(&db), 1e-5);
        }
    });
}

#[test]
fn activation_backward_matches_its_twin_and_differences() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let n = 1000;
        let x = random(n, -3.0, 3.0, 5);
        let dy = random(n, -1.0, 1.0, 6);
        for act in [Activation::Relu, Activation::Gelu, Activation::LeakyRelu] {
            // The twin's derivative against differences of the GEMM twin's activation.
            for &v in x.iter().step_by(50) {
                let h = 1e-6;
                let fd = (activate(v + h, act) - activate(v - h, act)) / (2.0 * h);
                assert!(
                    (fd - derivative(act, v)).abs() < 1e-6,
                    "{act:?} at {v}: {fd}"
                );
            }
            let want: Vec<f64> = x
                .iter()
                .zip(&dy)
                .map(|(&v, &g)| g * derivative(act, v))
                .collect();
            let (gx, gdy) = (upload(gpu, "x", &x), upload(gpu, "dy", &dy));
            let gdx = upload(gpu, "dx", &vec![0.5; n]);
            let back = ActivationBackward::new(gpu, act, &gx, &gdy, &gdx, true).unwrap();
            let mut rec = Recorder::new(gpu, "activation backward");
            back.record(&mut rec);
            rec.run().unwrap();
            let plus_half: Vec<f64> = want.iter().map(|v| v + 0.5).collect();
            assert_near(&format!("{act:?}"), &read(gpu, &gdx), &plus_half, 1e-6);
        }
        let t = gpu.zeros::<f32>("t", &[4]);
        assert!(ActivationBackward::new(
            gpu,
            Activation::Gelu,
            &t,
            &t,
            &gpu.zeros::<f32>("s", &[3]),
            false
        )
        .is_err());
    });
}

#[test]
fn activations_over_a_device_row_count_leave_the_other_rows_alone() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let (rows, width, real) = (50, 6, 37);
        let n = rows * width;
        let x = random(n, -3.0, 3.0, 7);
        let dy = random(n, -1.0, 1.0, 8);
        let count = gpu.tensor("count", &[2], &[5u32, real as u32]).unwrap();
        let (gx, gdy) = (upload(gpu, "x", &x), upload(gpu, "dy", &dy));
        for act in [Activation::Relu, Activation::Gelu, Activation::LeakyRelu] {
            let (gy, gdx) = (
                upload(gpu, "y", &vec![UNTOUCHED; n]),
                upload(gpu, "dx", &vec![UNTOUCHED; n]),
            );
            let fwd = ActivationForward::new(gpu, act, &gx, &gy)
                .unwrap()
                .rows_from(gpu, &count, 1, width)
                .unwrap();
            let back = ActivationBackward::new(gpu, act, &gx, &gdy, &gdx, false)
                .unwrap()
                .rows_from(gpu, &count, 1, width)
                .unwrap();
            let mut rec = Recorder::new(gpu, "activations over rows");
            fwd.record(&mut rec);
            back.record(&mut rec);
            rec.run().unwrap();
            let within = |i: usize, v: f64| if i < real * width { v } else { UNTOUCHED };
            let want_y: Vec<f64> = (0..n).map(|i| within(i, activate(x[i], act))).collect();
            let want_dx: Vec<f64> = (0..n)
                .map(|i| within(i, dy[i] * derivative(act, x[i])))
                .collect();
            assert_near(&format!("{act:?} forward"), &read(gpu, &gy), &want_y, 1e-6);
            assert_near(
                &format!("{act:?} backward"),
                &read(gpu, &gdx),
                &want_dx,
                1e-6,
            );
        }
        // A width that does not divide the tensor, or a count past the tensor's end.
        let (t, u) = (gpu.zeros::<f32>("t", &[n]), gpu.zeros::<f32>("u", &[n]));
        let make = || ActivationForward::new(gpu, Activation::Relu, &t, &u).unwrap();
        assert!(make().rows_from(gpu, &count, 1, 7).is_err());
        assert!(make().rows_from(gpu, &count, 2, width).is_err());
    });
}

#[test]
fn layernorm_backward_matches_its_twin_and_differences() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let (rows, width, eps) = (7, 33, 1e-5);
        let x = random(rows * width, -2.0, 2.0, 7);
        let gamma = random(width, 0.5, 1.5, 8);
        let beta = random(width, -0.5, 0.5, 9);
        let c = random(rows * width, -1.0, 1.0, 10);
        let loss = |x: &[f64], gamma: &[f64], beta: &[f64]| -> f64 {
            let mut l = 0.0;
            for (r, row) in x.chunks(width).enumerate() {
                let mean = row.iter().sum::<f64>() / width as f64;
                let var = row.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / width as f64;
                for (j, v) in row.iter().enumerate() {
                    let y = (v - mean) / (var + eps).sqrt() * gamma[j] + beta[j];
                    l += c[r * width + j] * y;
                }
            }
            l
        };
        let (dx, dg, db) = ln_cpu::layernorm_backward(&x, &gamma, &c, width, eps);
        fd_check("dx", &x, &dx, |x| loss(x, &gamma, &beta));
        fd_check("dγ", &gamma, &dg, |g| loss(&x, g, &beta));
        fd_check("dβ", &beta, &db, |b| loss(&x, &gamma, b));

        let (gx, gg, gdy) = (
            upload(gpu, "x", &x),
            upload(gpu, "gamma", &gamma),
            upload(gpu, "dy", &c),
        );
        let (gdx, gdg, gdb) = (
            gpu.zeros::<f32>("dx", &[rows * width]),
            gpu.zeros::<f32>("dgamma", &[width]),
            gpu.zeros::<f32>("dbeta", &[width]),
        );
        let t = LayerNormGrads {
            x: &gx,
            gamma: &gg,
            dy: &gdy,
            dx: &gdx,
            dgamma: &gdg,
            dbeta: &gdb,
        };
        let back = LayerNormBackward::new(gpu, rows, width, eps as f32, t, false).unwrap();
        let mut rec = Recorder::new(gpu, "layernorm backward");
        back.record(&mut rec);
        rec.run().unwrap();
        assert_near("dx", &read(gpu, &gdx), &dx, 1e-4);
        assert_near("dγ", &read(gpu, &gdg), &dg, 1e-5);
        assert_near("dβ", &read(gpu, &gdb), &db, 1e-5);
    });
}

#[test]
fn attention_backward_matches_its_twin_and_differences() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        for q_begin in [0, 5] {
            let s = AttnShape {
                batch: 2,
                tokens: 6,
                heads: 2,
                head_dim: 4,
                q_begin,
            };
            let d = s.heads * s.head_dim;
            let qkv = random(s.batch * s.tokens * 3 * d, -1.0, 1.0, 11);
            let c = random(s.batch * s.tokens * d, -1.0, 1.0, 12);
            // The f64 forward agrees with the model's forward twin.
            let f32_qkv: Vec<f32> = qkv.iter().map(|&v| v as f32).collect();
            let model: Vec<f64> = avoid_everything::ops::attention::cpu::attention(&f32_qkv, s)
                .iter()
                .map(|&v| v as f64)
                .collect();
            assert_near("forward", &attn_cpu::attention(&qkv, &s), &model, 1e-5);
            let loss = |x: &[f64]| -> f64 {
                attn_cpu::attention(x, &s)
                    .iter()
                    .zip(&c)
                    .map(|(a, b)| a * b)
                    .sum()
            };
            let want = attn_cpu::attention_backward(&qkv, &c, &s);
            fd_check("dqkv", &qkv, &want, loss);
            let (gq, gdo) = (upload(gpu, "qkv", &qkv), upload(gpu, "dout", &c));
            let gdq = upload(gpu, "dqkv", &vec![7.0; qkv.len()]);
            let back = AttentionBackward::new(gpu, &gq, &gdo, &gdq, s).unwrap();
            let mut rec = Recorder::new(gpu, "attention backward");
            back.record(&mut rec);
            rec.run().unwrap();
            assert_near(
                &format!("dqkv (q_begin {q_begin})"),
                &read(gpu, &gdq),
                &want,
                1e-5,
            );
        }
    });
}

#[test]
fn attention_with_probability_dropout_matches_its_twin_and_differences() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let (seed, rate) = (91u32, 0.3);
        for q_begin in [0, 5] {
            let s = AttnShape {
                batch: 2,
                tokens: 6,
                heads: 2,
                head_dim: 4,
                q_begin,
            };
            let d = s.heads * s.head_dim;
            let qkv = random(s.batch * s.tokens * 3 * d, -1.0, 1.0, 13);
            let c = random(s.batch * s.tokens * d, -1.0, 1.0, 14);
            let drop = Some((seed, rate));
            let dropped: usize = (0..s.batch)
                .flat_map(|b| (0..s.heads).map(move |h| (b, h)))
                .map(|(b, h)| {
                    attn_cpu::factors(&s, b, h, drop)
                        .iter()
                        .flatten()
                        .filter(|&&m| m == 0.0)
                        .count()
                })
                .sum();
            assert!(
                dropped > 0,
                "the mask drops nothing: the test tests nothing"
            );
            let gq = upload(gpu, "qkv", &qkv);
            let out = gpu.zeros::<f32>("out", &[s.batch * s.tokens * d]);
            let params = avoid_everything::gpu::uniform(
                gpu,
                "attention params",
                &AttnParams::new(s).with_dropout(seed, rate),
            );
            let fwd = attention_with(gpu, &gq, s, &out, params).unwrap();
            let gdo = upload(gpu, "dout", &c);
            let gdq = upload(gpu, "dqkv", &vec![7.0; qkv.len()]);
            let back = AttentionBackward::new(gpu, &gq, &gdo, &gdq, s).unwrap();
            back.set_dropout(gpu, seed, rate);
            let mut rec = Recorder::new(gpu, "attention with dropout");
            rec.dispatch(&fwd);
            back.record(&mut rec);
            rec.run().unwrap();
            let want_out = attn_cpu::attention_dropped(&qkv, &s, drop);
            assert_near("forward", &read(gpu, &out), &want_out, 1e-5);
            let loss = |x: &[f64]| -> f64 {
                attn_cpu::attention_dropped(x, &s, drop)
                    .iter()
                    .zip(&c)
                    .map(|(a, b)| a * b)
                    .sum()
            };
            let want = attn_cpu::attention_backward_dropped(&qkv, &c, &s, drop);
            fd_check("dqkv with dropout", &qkv, &want, loss);
            assert_near(
                &format!("dqkv with dropout (q_begin {q_begin})"),
                &read(gpu, &gdq),
                &want,
                1e-5,
            );
        }
    });
}

/// Edges of `rows` centres × `slots` with random real counts; empty slots
/// repeat slot 0, as the ball query leaves them.
fn edges(rows: usize, slots: usize, width: usize, seed: u64) -> (Vec<f64>, Vec<u32>, Vec<bool>) {
    let mut rng = testing::rng(seed);
    let counts: Vec<u32> = (0..rows)
        .map(|_| rng.random_range(1..=slots as u32))
        .collect();
    let mut x = random(rows * slots * width, -2.0, 2.0, seed + 1);
    let mut real = vec![false; rows * slots];
    for r in 0..rows {
        for s in 0..slots {
            real[r * slots + s] = (s as u32) < counts[r];
            if !real[r * slots + s] {
                for c in 0..width {
                    x[(r * slots + s) * width + c] = x[r * slots * width + c];
                }
            }
        }
    }
    (x, counts, real)
}

/// What the rows that are not real hold before and after a BatchNorm pass:
/// only real rows are written.
const UNTOUCHED: f64 = 7.0;

#[test]
fn training_batchnorm_matches_its_twin_and_differences() {
    testing::each_device(|| {
        // Centres of padded slots, and the packed edges' one centre of E real rows.
        for (rows, slots, seed) in [(10, 4, 20), (1, 40, 40)] {
            let (x, counts, real) = edges(rows, slots, 6, seed);
            assert!(
                real.iter().any(|r| !r),
                "{rows} × {slots}: no row to leave untouched"
            );
            batchnorm_case(rows, slots, 6, &x, &counts, &real, seed);
        }
    });
}

fn batchnorm_case(
    rows: usize,
    slots: usize,
    width: usize,
    x: &[f64],
    counts: &[u32],
    real: &[bool],
    seed: u64,
) {
    let gpu = testing::gpu();
    let eps = 1e-5;
    let case = format!("{rows} × {slots}");
    let gamma = random(width, 0.5, 1.5, seed + 2);
    let beta = random(width, -0.5, 0.5, seed + 3);
    let c = random(x.len(), -1.0, 1.0, seed + 4);
    // Only real rows reach the loss (the repeated slots never win a max).
    let dy: Vec<f64> = (0..x.len())
        .map(|i| if real[i / width] { c[i] } else { 0.0 })
        .collect();
    let loss = |x: &[f64], g: &[f64], b: &[f64]| -> f64 {
        let (y, ..) = bn_cpu::batchnorm_train(x, real, g, b, &dy, eps);
        y.iter().zip(&dy).map(|(a, b)| a * b).sum()
    };
    let (y, dx, dg, db, mean, var) = bn_cpu::batchnorm_train(x, real, &gamma, &beta, &dy, eps);
    fd_check("dγ", &gamma, &dg, |g| loss(x, g, &beta));
    fd_check("dβ", &beta, &db, |b| loss(x, &gamma, b));
    // x: perturb real rows only (a repeated slot is a copy, not an input).
    let real_x: Vec<usize> = (0..x.len()).filter(|&i| real[i / width]).collect();
    let sub: Vec<f64> = real_x.iter().map(|&i| x[i]).collect();
    let sub_dx: Vec<f64> = real_x.iter().map(|&i| dx[i]).collect();
    fd_check("dx", &sub, &sub_dx, |v| {
        let mut full = x.to_vec();
        for (k, &i) in real_x.iter().enumerate() {
            full[i] = v[k];
        }
        loss(&full, &gamma, &beta)
    });

    let g = |l: &str, v: &[f64]| upload(gpu, l, v);
    let (gx, gg, gb, gdy) = (
        g("x", x),
        g("gamma", &gamma),
        g("beta", &beta),
        g("dy", &dy),
    );
    let gc = gpu.tensor("counts", &[rows], counts).unwrap();
    let running0: Vec<f64> = [vec![0.0; width], vec![1.0; width]].concat();
    let grun = g("running", &running0);
    let (gy, gdx) = (
        g("y", &vec![UNTOUCHED; x.len()]),
        g("dx", &vec![UNTOUCHED; x.len()]),
    );
    let (gdg, gdb) = (
        gpu.zeros::<f32>("dg", &[width]),
        gpu.zeros::<f32>("db", &[width]),
    );
    let t = BatchNormTensors {
        x: &gx,
        count: &gc,
        gamma: &gg,
        beta: &gb,
        y: &gy,
        running: &grun,
        dy: &gdy,
        dx: &gdx,
        dgamma: &gdg,
        dbeta: &gdb,
    };
    let bn = BatchNormTrain::new(gpu, rows, slots, width, eps as f32, t).unwrap();
    let mut rec = Recorder::new(gpu, "bn");
    bn.record_forward(&mut rec);
    bn.record_backward(&mut rec);
    rec.run().unwrap();
    let kept = |v: &[f64]| -> Vec<f64> {
        v.iter()
            .enumerate()
            .map(|(i, &v)| if real[i / width] { v } else { UNTOUCHED })
            .collect()
    };
    assert_near(&format!("y, {case}"), &read(gpu, &gy), &kept(&y), 1e-5);
    assert_near(&format!("dx, {case}"), &read(gpu, &gdx), &kept(&dx), 1e-4);
    assert_near(&format!("dγ, {case}"), &read(gpu, &gdg), &dg, 1e-5);
    assert_near(&format!("dβ, {case}"), &read(gpu, &gdb), &db, 1e-5);
    let n = real.iter().filter(|&&r| r).count() as f64;
    let want_running: Vec<f64> = mean
        .iter()
        .map(|m| 0.1 * m)
        .chain(var.iter().map(|v| 0.9 + 0.1 * v * n / (n - 1.0)))
        .collect();
    assert_near(
        &format!("running, {case}"),
        &read(gpu, &grun),
        &want_running,
        1e-5,
    );
}

/// Exclusive prefix sums of `counts`, then their total (edge_offsets' layout).
fn offsets_of(counts: &[usize]) -> Vec<u32> {
    let mut o = vec![0u32];
    for &c in counts {
        o.push(o.last().unwrap() + c as u32);
    }
    o
}

#[test]
fn training_max_pool_routes_the_gradient_to_the_first_maximum() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        // Packed edges: centre r owns offsets[r] .. offsets[r + 1]; centre 4 has none.
        let (rows, slots, width) = (9, 5, 7);
        let mut rng = testing::rng(30);
        let counts: Vec<usize> = (0..rows)
            .map(|r| {
                if r == 4 {
                    0
                } else {
                    rng.random_range(1..=slots)
                }
            })
            .collect();
        let offsets = offsets_of(&counts);
        let edges = offsets[rows] as usize;
        // The rows past the edges hold values larger than any edge's: never pooled.
        let mut h = random(rows * slots * width, -2.0, 2.0, 31);
        for v in &mut h[edges * width..] {
            *v = 50.0;
        }
        let dout = random(rows * width, -1.0, 1.0, 32);
        let (out, arg) = pool_cpu::max_pool_argmax(&h[..edges * width], &offsets, width);
        assert!(arg[4 * width..5 * width].iter().all(|&a| a == u32::MAX));
        let mut want_dh = vec![0.0; h.len()];
        for r in 0..rows {
            for c in 0..width {
                if let Some(&e) = arg.get(r * width + c).filter(|&&e| e != u32::MAX) {
                    want_dh[e as usize * width + c] = dout[r * width + c];
                }
            }
        }
        fd_check("dh", &h[..edges * width], &want_dh[..edges * width], |h| {
            let (o, _) = pool_cpu::max_pool_argmax(h, &offsets, width);
            o.iter().zip(&dout).map(|(a, b)| a * b).sum()
        });
        let (gh, gdo) = (upload(gpu, "h", &h), upload(gpu, "dout", &dout));
        let goff = gpu.tensor("offsets", &[rows + 1], &offsets).unwrap();
        let gout = gpu.zeros::<f32>("out", &[rows * width]);
        let garg = gpu.zeros::<u32>("arg", &[rows * width]);
        let gdh = upload(gpu, "dh", &vec![9.0; h.len()]);
        let t = PoolTensors {
            h: &gh,
            offsets: &goff,
            out: &gout,
            arg: &garg,
            dout: &gdo,
            dh: &gdh,
        };
        let pool = MaxPoolTrain::new(gpu, rows, slots, width, t).unwrap();
        let mut rec = Recorder::new(gpu, "pool");
        pool.record_forward(&mut rec);
        pool.record_backward(&mut rec);
        rec.run().unwrap();
        assert_eq!(gpu.read(&garg).unwrap(), arg);
        assert_near("out", &read(gpu, &gout), &out, 1e-7);
        // Every row past the edges is zeroed too.
        assert_near("dh", &read(gpu, &gdh), &want_dh, 1e-7);
    });
}

#[test]
fn edge_backward_scatters_to_shared_sources_and_w_pos() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        // A chunk of two examples (1 and 2) of three; the lists start at offset 7.
        let s = EdgeShape {
            n: 20,
            k: 5,
            batch: 2,
            first: 1,
            slots: 6,
            width: 8,
            nbr_offset: 7,
        };
        let total = s.first + s.batch;
        let mut rng = testing::rng(40);
        let mut nbr = vec![EMPTY; s.nbr_offset + total * s.k * s.slots];
        let mut counts = Vec::new();
        for r in 0..total * s.k {
            let count = if r == 7 {
                0
            } else {
                rng.random_range(1..=s.slots)
            };
            if r >= s.first * s.k {
                counts.push(count);
            }
            for slot in 0..count {
                // Shared sources: few of them, so many edges add into each.
                nbr[s.nbr_offset + r * s.slots + slot] = rng.random_range(0..6);
            }
        }
        // The chunk's packed edges.
        let offsets = offsets_of(&counts);
        let pos = random(total * s.n * 4, -1.0, 1.0, 41);
        let centres = random(total * s.k * 4, -1.0, 1.0, 42);
        let slots_here = s.batch * s.k * s.slots;
        let mut dpre = random(slots_here * s.width, -1.0, 1.0, 43);
        // Rows past the edges are stale: they must reach nothing.
        for v in &mut dpre[offsets[s.batch * s.k] as usize * s.width..] {
            *v = 1e3;
        }
        let src_part = random(total * s.n * s.width, -1.0, 1.0, 44);
        let w_pos = random(3 * s.width, -1.0, 1.0, 45);
        // L = Σ over the packed edges of dpre · (src_part[j] + (pos_j − pos_i)·W_pos).
        let loss = |sp: &[f64], w: &[f64]| -> f64 {
            let mut l = 0.0;
            for r in 0..s.batch * s.k {
                let (b, centre) = (s.first + r / s.k, s.first * s.k + r);
                for e in offsets[r] as usize..offsets[r + 1] as usize {
                    let slot = e - offsets[r] as usize;
                    let j = nbr[s.nbr_offset + centre * s.slots + slot] as usize;
                    let src = b * s.n + j;
                    for c in 0..s.width {
                        let rel: f64 = (0..3)
                            .map(|a| {
                                (pos[src * 4 + a] - centres[centre * 4 + a]) * w[a * s.width + c]
                            })
                            .sum();
                        l += dpre[e * s.width + c] * (sp[src * s.width + c] + rel);
                    }
                }
            }
            l
        };
        let (dsrc, dwpos) = edge_cpu::edge_backward(&s, &pos, &centres, &nbr, &offsets, &dpre);
        fd_check("dsrc", &src_part, &dsrc, |sp| loss(sp, &w_pos));
        fd_check("dW_pos", &w_pos, &dwpos, |w| loss(&src_part, w));

        let (gpos, gcen, gdpre) = (
            upload(gpu, "pos", &pos),
            upload(gpu, "centres", &centres),
            upload(gpu, "dpre", &dpre),
        );
        let gnbr = gpu.tensor("nbr", &[nbr.len()], &nbr).unwrap();
        let goff = gpu.tensor("offsets", &[offsets.len()], &offsets).unwrap();
        let gdsrc = upload(gpu, "dsrc", &vec![0.25; dsrc.len()]);
        let gdw = upload(gpu, "dwpos", &vec![0.25; dwpos.len()]);
        let t = EdgeTensors {
            pos: &gpos,
            centres: &gcen,
            nbr: &gnbr,
            offsets: &goff,
            dpre: &gdpre,
            dsrc: &gdsrc,
            dwpos: &gdw,
        };
        let back = EdgeBackward::new(gpu, s, t).unwrap();
        let mut rec = Recorder::new(gpu, "edge backward");
        back.record(&mut rec);
        rec.run().unwrap();
        let plus = |v: &[f64]| v.iter().map(|x| x + 0.25).collect::<Vec<_>>();
        assert_near("dsrc", &read(gpu, &gdsrc), &plus(&dsrc), 1e-5);
        assert_near("dW_pos", &read(gpu, &gdw), &plus(&dwpos), 1e-5);
        // Example 0 is outside the chunk: its sources received nothing.
        assert!(read(gpu, &gdsrc)[..s.n * s.width]
            .iter()
            .all(|&v| v == 0.25));
    });
}

/// The slope of a function that is linear in x[i], by a unit central step
/// (exact for linear maps up to the f32 forward's rounding).
fn slope(x: &[f32], i: usize, f: &impl Fn(&[f32]) -> f64) -> f64 {
    let mut v = x.to_vec();
    v[i] = x[i] + 1.0;
    let up = f(&v);
    v[i] = x[i] - 1.0;
    (up - f(&v)) / 2.0
}

#[test]
fn embedding_backward_matches_the_forward_twins_slopes() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        // The Panda's 7 joints first (as before), then a 6-joint arm's.
        for dof in [7usize, 6] {
            let (b, n, f, r, t, d) = (2, 12, 8, 5, 4, 8);
            let mut rng = testing::rng(50);
            let labels: Vec<f32> = (0..b * n)
                .map(|k| {
                    if k % n < r {
                        0.0
                    } else {
                        rng.random_range(0..3) as f32
                    }
                })
                .collect();
            let to32 = |v: Vec<f64>| v.into_iter().map(|x| x as f32).collect::<Vec<f32>>();
            let label_emb = to32(random(3 * f, -1.0, 1.0, 51));
            let point_id = to32(random(r * f, -1.0, 1.0, 52));
            let c = to32(random(b * n * f, -1.0, 1.0, 53));
            let feat_loss = |le: &[f32], pid: &[f32]| -> f64 {
                (0..b)
                    .map(|e| {
                        let x = tok_cpu::point_features(&labels[e * n..(e + 1) * n], le, pid, r);
                        x.iter()
                            .zip(&c[e * n * f..])
                            .map(|(a, w)| *a as f64 * *w as f64)
                            .sum::<f64>()
                    })
                    .sum()
            };
            let q = to32(random(b * dof, -1.0, 1.0, 54));
            let consts = to32(random((3 + dof) * d, -1.0, 1.0, 55));
            let feat = to32(random(b * t * d, -1.0, 1.0, 56));
            let pos: Vec<[f32; 3]> = (0..b * t)
                .map(|_| [rng.random(), rng.random(), rng.random()])
                .collect();
            let c2 = to32(random(b * (t + 2) * d, -1.0, 1.0, 57));
            let tok_loss = |k: &[f32]| -> f64 {
                (0..b)
                    .map(|e| {
                        let tok = tok_cpu::point_tokens(
                            &feat[e * t * d..(e + 1) * t * d],
                            &pos[e * t..(e + 1) * t],
                            &q[e * dof..(e + 1) * dof],
                            k,
                            [0.0; 3],
                            [1.0; 3],
                            d,
                        );
                        tok.iter()
                            .zip(&c2[e * (t + 2) * d..])
                            .map(|(a, w)| *a as f64 * *w as f64)
                            .sum::<f64>()
                    })
                    .sum()
            };
            let cloud: Vec<f32> = labels.iter().flat_map(|&l| [0.0, 0.0, 0.0, l]).collect();
            let up = |l: &str, v: &[f32]| gpu.tensor(l, &[v.len()], v).unwrap();
            let (gcloud, gdx, gdtok, gq) = (
                up("cloud", &cloud),
                up("dx", &c),
                up("dtok", &c2),
                up("q", &q),
            );
            let (gdl, gdp, gdc) = (
                gpu.zeros::<f32>("dlabel", &[3 * f]),
                gpu.zeros::<f32>("dpoint_id", &[r * f]),
                gpu.zeros::<f32>("dconsts", &[(3 + dof) * d]),
            );
            let fg = FeatureGrads {
                cloud: &gcloud,
                dx: &gdx,
                dlabel: &gdl,
                dpoint_id: &gdp,
            };
            let tg = TokenGrads {
                dtok: &gdtok,
                q: &gq,
                dconsts: &gdc,
            };
            let back = EmbeddingBackward::new(gpu, b, n, f, r, t, d, fg, tg).unwrap();
            let mut rec = Recorder::new(gpu, "embedding backward");
            back.record(&mut rec);
            rec.run().unwrap();
            let want_l: Vec<f64> = (0..3 * f)
                .map(|i| slope(&label_emb, i, &|v| feat_loss(v, &point_id)))
                .collect();
            let want_p: Vec<f64> = (0..r * f)
                .map(|i| slope(&point_id, i, &|v| feat_loss(&label_emb, v)))
                .collect();
            let want_c: Vec<f64> = (0..(3 + dof) * d)
                .map(|i| slope(&consts, i, &tok_loss))
                .collect();
            assert_near("d label embedding", &read(gpu, &gdl), &want_l, 1e-5);
            assert_near("d point ids", &read(gpu, &gdp), &want_p, 1e-5);
            assert_near("d token constants", &read(gpu, &gdc), &want_c, 1e-5);
        }
    });
}

#[test]
fn dropout_masks_are_seeded_reproducible_and_scaled() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let n = 100_000;
        let x = random(n, -1.0, 1.0, 60);
        let gx = upload(gpu, "x", &x);
        let out = gpu.zeros::<f32>("out", &[n]);
        let drop = Dropout::new(gpu, 0.1, &gx, &out).unwrap();
        let mut masks = Vec::new();
        for seed in [7u32, 8] {
            let mut rec = Recorder::new(gpu, "dropout");
            drop.set_seed(gpu, seed);
            drop.record(&mut rec);
            rec.run().unwrap();
            let got = read(gpu, &out);
            let keep: Vec<bool> = (0..n)
                .map(|i| drop_cpu::keep(seed, i as u32, 0.1))
                .collect();
            for i in 0..n {
                let want = if keep[i] { x[i] / 0.9 } else { 0.0 };
                assert!(
                    (got[i] - want).abs() < 1e-6,
                    "seed {seed} element {i}: {} vs {want}",
                    got[i]
                );
            }
            let kept = keep.iter().filter(|&&k| k).count() as f64 / n as f64;
            assert!((kept - 0.9).abs() < 0.005, "seed {seed}: kept {kept}");
            masks.push(keep);
        }
        let differ = masks[0]
            .iter()
            .zip(&masks[1])
            .filter(|(a, b)| a != b)
            .count();
        assert!(
            differ > n / 10,
            "two seeds share their mask ({differ} differences)"
        );
        assert!(Dropout::new(gpu, 1.0, &gx, &out).is_err());

        // The accumulating form adds the dropped values to what `out` holds.
        let base = random(n, -1.0, 1.0, 61);
        let acc = upload(gpu, "acc", &base);
        let add = Dropout::accumulating(gpu, 0.1, &gx, &acc).unwrap();
        add.set_seed(gpu, 7);
        let mut rec = Recorder::new(gpu, "dropout add");
        add.record(&mut rec);
        rec.run().unwrap();
        let want: Vec<f64> = (0..n)
            .map(|i| base[i] + if masks[0][i] { x[i] / 0.9 } else { 0.0 })
            .collect();
        assert_near("accumulated dropout", &read(gpu, &acc), &want, 1e-6);
    });
}

#[test]
fn group_norm_backward_matches_its_twin_and_differences() {
    testing::each_device(|| {
        use avoid_everything::ops::groupnorm::backward::{
            cpu as gn_cpu, GroupNormBackward, GroupNormGrads,
        };
        use avoid_everything::ops::groupnorm::{cpu as gn_fwd_cpu, group_norm, GroupNormShape};
        let gpu = testing::gpu();
        for activation in [Activation::None, Activation::LeakyRelu] {
            let s = GroupNormShape {
                rows: 5,
                channels: 24,
                groups: 4,
                activation,
            };
            let n = s.rows * s.channels;
            let x = random(n, -2.0, 2.0, 80);
            let gamma = random(s.channels, 0.5, 1.5, 81);
            let beta = random(s.channels, -0.5, 0.5, 82);
            let c = random(n, -1.0, 1.0, 83);
            // The f64 forward is the GPU forward's twin.
            let f32s = |v: &[f64]| v.iter().map(|&a| a as f32).collect::<Vec<f32>>();
            let fwd: Vec<f64> = gn_fwd_cpu::group_norm(&f32s(&x), s, &f32s(&gamma), &f32s(&beta))
                .iter()
                .map(|&v| v as f64)
                .collect();
            assert_near(
                "forward",
                &gn_cpu::group_norm(&x, s, &gamma, &beta),
                &fwd,
                1e-5,
            );
            let (dx, dg, db) = gn_cpu::group_norm_backward(&x, s, &gamma, &beta, &c);
            let loss = |x: &[f64], g: &[f64], b: &[f64]| -> f64 {
                gn_cpu::group_norm(x, s, g, b)
                    .iter()
                    .zip(&c)
                    .map(|(a, b)| a * b)
                    .sum()
            };
            fd_check("dx", &x, &dx, |v| loss(v, &gamma, &beta));
            fd_check("dγ", &gamma, &dg, |v| loss(&x, v, &beta));
            fd_check("dβ", &beta, &db, |v| loss(&x, &gamma, v));
            let (gx, gg, gb, gc) = (
                upload(gpu, "x", &x),
                upload(gpu, "γ", &gamma),
                upload(gpu, "β", &beta),
                upload(gpu, "dout", &c),
            );
            let out = gpu.zeros::<f32>("out", &[n]);
            let gdx = upload(gpu, "dx", &vec![3.0; n]);
            // dγ and dβ accumulate onto what they hold.
            let gdg = upload(gpu, "dγ", &vec![1.0; s.channels]);
            let gdb = upload(gpu, "dβ", &vec![1.0; s.channels]);
            let fwd = group_norm(gpu, &gx, s, &gg, &gb, &out).unwrap();
            let back = GroupNormBackward::new(
                gpu,
                s,
                GroupNormGrads {
                    x: &gx,
                    gamma: &gg,
                    out: &out,
                    dout: &gc,
                    dx: &gdx,
                    dgamma: &gdg,
                    dbeta: &gdb,
                },
            )
            .unwrap();
            let mut rec = Recorder::new(gpu, "group norm backward");
            rec.dispatch(&fwd);
            back.record(&mut rec);
            rec.run().unwrap();
            let plus1 = |v: &[f64]| v.iter().map(|a| a + 1.0).collect::<Vec<_>>();
            assert_near(&format!("dx ({activation:?})"), &read(gpu, &gdx), &dx, 1e-4);
            assert_near("dγ", &read(gpu, &gdg), &plus1(&dg), 1e-5);
            assert_near("dβ", &read(gpu, &gdb), &plus1(&db), 1e-5);
        }
    });
}
