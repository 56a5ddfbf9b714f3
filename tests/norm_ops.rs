//! GroupNorm (+ LeakyReLU) on the GPU against its f64 CPU twin.

use avoid_everything::gpu::gemm::Activation;
use avoid_everything::gpu::Recorder;
use avoid_everything::ops::groupnorm::{cpu, group_norm, GroupNormShape};
use avoid_everything::testing::{self, Tolerance};

#[test]
fn group_norm_matches_the_cpu_twin() {
    testing::each_device(|| {
        // f32 sums over ≤ 256 channels then one affine map: 2e-5 abs + 1e-5 rel on
        // unit-scale outputs; a wrong group split or variance errs by ≥ 1e-1.
        let gpu = testing::gpu();
        let mut rng = testing::rng(181);
        for (rows, channels, groups, act) in [
            (3, 4096, 16, Activation::LeakyRelu),
            (1, 2048, 16, Activation::LeakyRelu),
            (5, 96, 4, Activation::None),
        ] {
            let s = GroupNormShape {
                rows,
                channels,
                groups,
                activation: act,
            };
            // An offset and scale per row, so the normalisation has work to do.
            let x: Vec<f32> = testing::uniform(&mut rng, rows * channels, -1.0, 1.0)
                .iter()
                .enumerate()
                .map(|(i, v)| v * (1.0 + (i / channels) as f32) + 3.0)
                .collect();
            let gamma = testing::uniform(&mut rng, channels, 0.5, 1.5);
            let beta = testing::uniform(&mut rng, channels, -0.5, 0.5);
            let t = |name: &str, v: &[f32]| gpu.tensor(name, &[v.len()], v).unwrap();
            let (gx, gg, gb) = (t("x", &x), t("gamma", &gamma), t("beta", &beta));
            let out = testing::poisoned(gpu, "out", &[rows * channels]);
            let d = group_norm(gpu, &gx, s, &gg, &gb, &out).unwrap();
            let mut rec = Recorder::new(gpu, "group norm");
            rec.dispatch(&d);
            rec.run().unwrap();
            let want = cpu::group_norm(&x, s, &gamma, &beta);
            testing::assert_close(
                &format!("{s:?}"),
                &gpu.read(&out).unwrap(),
                &want,
                Tolerance {
                    abs: 2e-5,
                    rel: 1e-5,
                },
            );
            if act == Activation::LeakyRelu {
                assert!(
                    want.iter().any(|&v| v < 0.0),
                    "negative outputs exercise the slope"
                );
            }
            // Channels that do not split into the groups are refused.
            let bad = GroupNormShape { groups: 7, ..s };
            assert!(group_norm(gpu, &gx, bad, &gg, &gb, &out).is_err());
        }
    });
}
