//! Embeddings, token assembly, LayerNorm and attention on the GPU against
//! their CPU twins, on seeded random inputs with poisoned outputs.

use avoid_everything::gpu::Recorder;
use avoid_everything::ops::attention::{self, AttnShape};
use avoid_everything::ops::layernorm::{self, Rows};
use avoid_everything::ops::tokens::{self, frequencies};
use avoid_everything::testing::{self, Tolerance};
use rand::Rng;

fn run(d: &avoid_everything::gpu::Dispatch) {
    let gpu = testing::gpu();
    let mut rec = Recorder::new(gpu, "op");
    rec.dispatch(d);
    rec.run().unwrap();
}

#[test]
fn layernorm_matches_on_contiguous_and_strided_rows() {
    testing::each_device(|| {
        // f32 sums over 512 values: 1e-5 abs on unit-scale outputs.
        let gpu = testing::gpu();
        let mut rng = testing::rng(91);
        let (width, tokens, batch) = (96, 7, 3);
        let x = testing::uniform(&mut rng, batch * tokens * width, -2.0, 3.0);
        let gamma = testing::uniform(&mut rng, width, 0.5, 1.5);
        let beta = testing::uniform(&mut rng, width, -0.5, 0.5);
        let (gx, gg, gb) = (
            gpu.tensor("x", &[x.len()], &x).unwrap(),
            gpu.tensor("g", &[width], &gamma).unwrap(),
            gpu.tensor("b", &[width], &beta).unwrap(),
        );
        for rows in [
            Rows::contiguous(batch * tokens, width),
            Rows {
                rows: batch,
                width,
                offset: (tokens - 1) * width,
                row_stride: tokens * width,
            },
        ] {
            let out = testing::poisoned(gpu, "ln", &[rows.rows, width]);
            run(&layernorm::layernorm(gpu, &gx, rows, &gg, &gb, &out).unwrap());
            let want = layernorm::cpu::layernorm(&x, rows, &gamma, &beta);
            testing::assert_close(
                &format!("layernorm {rows:?}"),
                &gpu.read(&out).unwrap(),
                &want,
                Tolerance::abs(1e-5),
            );
        }
    });
}

#[test]
fn attention_matches_for_all_and_last_queries() {
    testing::each_device(|| {
        // Softmax-weighted sums in f32 over 100 tokens: 1e-5 abs.
        let gpu = testing::gpu();
        let mut rng = testing::rng(92);
        let shape = AttnShape {
            batch: 2,
            tokens: 100,
            heads: 8,
            head_dim: 16,
            q_begin: 0,
        };
        let d = shape.heads * shape.head_dim;
        let qkv = testing::uniform(&mut rng, shape.batch * shape.tokens * 3 * d, -1.5, 1.5);
        let gq = gpu.tensor("qkv", &[qkv.len()], &qkv).unwrap();
        for q_begin in [0, 99] {
            let s = AttnShape { q_begin, ..shape };
            let out = gpu.zeros::<f32>("attn", &[shape.batch, shape.tokens, d]);
            // Poison the rows the kernel must write.
            for b in 0..s.batch {
                let at = (b * s.tokens + q_begin) * d;
                gpu.write_at(&out, at, &vec![testing::POISON; (s.tokens - q_begin) * d])
                    .unwrap();
            }
            run(&attention::attention(gpu, &gq, s, &out).unwrap());
            let want = attention::cpu::attention(&qkv, s);
            testing::assert_close(
                &format!("attention q_begin {q_begin}"),
                &gpu.read(&out).unwrap(),
                &want,
                Tolerance::abs(1e-5),
            );
        }
    });
}

#[test]
fn point_features_add_ids_to_robot_points_only() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let mut rng = testing::rng(93);
        let (batch, n, robot, f) = (2, 301, 120, 4);
        let labels: Vec<f32> = (0..batch * n)
            .map(|i| {
                if i % n < robot {
                    0.0
                } else if i % n < 290 {
                    1.0
                } else {
                    2.0
                }
            })
            .collect();
        let cloud: Vec<f32> = labels
            .iter()
            .flat_map(|&l| [rng.random_range(-1.0..1.0), 0.0, 0.5, l])
            .collect();
        let le = testing::uniform(&mut rng, 3 * f, -1.0, 1.0);
        let pid = testing::uniform(&mut rng, robot * f, -1.0, 1.0);
        let (gc, gl, gp) = (
            gpu.tensor("cloud", &[batch, n, 4], &cloud).unwrap(),
            gpu.tensor("le", &[3, f], &le).unwrap(),
            gpu.tensor("pid", &[robot, f], &pid).unwrap(),
        );
        let x = testing::poisoned(gpu, "x", &[batch, n, f]);
        run(&tokens::point_features(gpu, &gc, batch, n, &gl, &gp, robot, &x).unwrap());
        let want: Vec<f32> = (0..batch)
            .flat_map(|b| {
                tokens::cpu::point_features(&labels[b * n..(b + 1) * n], &le, &pid, robot)
            })
            .collect();
        testing::assert_close(
            "point features",
            &gpu.read(&x).unwrap(),
            &want,
            Tolerance::EXACT,
        );
    });
}

#[test]
fn positional_encoding_follows_the_spec_layout() {
    // d = 512: 86 frequencies, coordinate-major, sin/cos interleaved, z truncated to f < 84.
    assert_eq!(frequencies(512), 86);
    let (lo, hi) = ([-1.5f32, -1.5, -0.1], [1.5f32, 1.5, 1.5]);
    let p = [0.3f32, -0.2, 0.7];
    let e = tokens::cpu::positional_encoding(p, lo, hi, 512);
    assert_eq!(e.len(), 512);
    let u_z = 2.0
        * std::f64::consts::PI
        * ((0.7f32 as f64 + 0.1f32 as f64) / (1.5f32 as f64 + 0.1f32 as f64) - 0.5);
    let a = u_z * std::f64::consts::PI / 10000f64.powf(83.0 / 86.0);
    assert!((e[511] - a.cos()).abs() < 1e-12 && (e[510] - a.sin()).abs() < 1e-12);
    let u_x = 2.0 * std::f64::consts::PI * ((0.3f32 as f64 + 1.5) / 3.0 - 0.5);
    assert!((e[0] - (u_x * std::f64::consts::PI).sin()).abs() < 1e-12);
}

#[test]
fn point_tokens_match_the_cpu_twin() {
    testing::each_device(|| {
        // sin/cos of angles up to π² in f32 (pow and trig): 2e-5 abs.
        let gpu = testing::gpu();
        // The Panda's 7 joints first (as before), then other arms'.
        for dof in [7usize, 6, 8] {
            let mut rng = testing::rng(94);
            let (batch, t, d) = (2, 98, 64);
            let feat = testing::uniform(&mut rng, batch * t * d, -1.0, 1.0);
            let pos: Vec<[f32; 3]> = (0..batch * t)
                .map(|_| {
                    [
                        rng.random_range(-1.5..1.5),
                        rng.random_range(-1.5..1.5),
                        rng.random_range(-0.1..1.5),
                    ]
                })
                .collect();
            let consts =
                testing::uniform(&mut rng, tokens::token_constant_rows(dof) * d, -1.0, 1.0);
            let q = testing::uniform(&mut rng, batch * dof, -1.0, 1.0);
            let bounds = [-1.5f32, -1.5, -0.1, 1.5, 1.5, 1.5];
            let gfeat = gpu.tensor("feat", &[batch, t, d], &feat).unwrap();
            let gpos = gpu
                .tensor(
                    "pos",
                    &[batch, t, 4],
                    &pos.iter()
                        .flat_map(|p| [p[0], p[1], p[2], 0.0])
                        .collect::<Vec<_>>(),
                )
                .unwrap();
            let (gq, gc, gb) = (
                gpu.tensor("q", &[batch, dof], &q).unwrap(),
                gpu.tensor("consts", &[consts.len()], &consts).unwrap(),
                gpu.tensor("bounds", &[6], &bounds).unwrap(),
            );
            let tok = testing::poisoned(gpu, "tok", &[batch, t + 2, d]);
            run(
                &tokens::point_tokens(gpu, &gfeat, &gpos, &gq, batch, t, d, &gc, &gb, &tok)
                    .unwrap(),
            );
            let got = gpu.read(&tok).unwrap();
            for b in 0..batch {
                let want = tokens::cpu::point_tokens(
                    &feat[b * t * d..(b + 1) * t * d],
                    &pos[b * t..(b + 1) * t],
                    &q[b * dof..(b + 1) * dof],
                    &consts,
                    [-1.5, -1.5, -0.1],
                    [1.5, 1.5, 1.5],
                    d,
                );
                testing::assert_close(
                    &format!("tokens {b} (dof {dof})"),
                    &got[b * (t + 2) * d..(b + 1) * (t + 2) * d],
                    &want,
                    Tolerance::abs(2e-5),
                );
            }
        }
    });
}
