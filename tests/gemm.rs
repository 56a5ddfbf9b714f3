//! GEMM kernels against their CPU twin (`gpu::gemm::cpu`) on seeded random
//! inputs at odd shapes, every variant, with outputs poisoned first.
//!
//! Tolerance: |gpu − cpu| ≤ 2e-6·Σ_k|a||b| + 1e-6·|cpu|. The CPU twin sums in
//! f64; float32 summation over K terms in a different order errs by about
//! √K·ε·Σ|a||b| (ε = 6e-8): at K = 2048 that is ~3e-6, so 2e-6 is loose enough
//! for random-order error yet 100× tighter than a single wrong term would be.
//! The GELU epilogue's erf approximation adds ≤ 1.5e-7·|x|.

use avoid_everything::gpu::gemm::{cpu, Activation, Gemm, GemmSpec, GemmTuning, GemmVariant};
use avoid_everything::gpu::{counters, Gpu, Recorder};
use avoid_everything::testing::{self, compare_with, TestRng};

fn run_case(gpu: &Gpu, rng: &mut TestRng, spec: GemmSpec, variant: GemmVariant) {
    let (na, nb, nbias, nc) = spec.spans();
    let a = testing::uniform(rng, na, -1.0, 1.0);
    let b = testing::uniform(rng, nb, -1.0, 1.0);
    let bias = spec.bias.then(|| testing::uniform(rng, nbias, -1.0, 1.0));
    // C starts as data; the elements the GEMM must write are poisoned unless
    // it accumulates into them. Elements outside the view must stay as they were.
    let mut c0 = testing::uniform(rng, nc, -1.0, 1.0);
    if !spec.accumulate {
        for i in view_indices(&spec) {
            c0[i] = testing::POISON;
        }
    }

    let ga = gpu.tensor("a", &[na], &a).unwrap();
    let gb = gpu.tensor("b", &[nb], &b).unwrap();
    let gbias = bias
        .as_ref()
        .map(|v| gpu.tensor("bias", &[nbias], v).unwrap());
    let gc = gpu.tensor("c", &[nc], &c0).unwrap();
    let gemm = Gemm::with_variant(
        gpu,
        spec,
        variant,
        GemmTuning::for_gpu(gpu),
        &ga,
        &gb,
        gbias.as_ref(),
        &gc,
    )
    .unwrap_or_else(|e| panic!("{variant:?} {spec:?}: {e}"));
    let mut rec = Recorder::new(gpu, "gemm test");
    gemm.record(&mut rec);
    rec.run().unwrap();
    let got = gpu.read(&gc).unwrap();

    let mut want = c0.clone();
    cpu::gemm(&spec, &a, &b, bias.as_deref(), &mut want);
    let scale = cpu::magnitude(&spec, &a, &b, bias.as_deref());
    // Elements of C outside the view (strided C) keep their initial value.
    let cmp = compare_with(&got, &want, |i, w| {
        let acc = if spec.accumulate || c0[i].is_finite() {
            c0[i].abs()
        } else {
            0.0
        };
        2e-6 * (scale[i] + acc) + 1e-6 * w.abs()
    });
    testing::assert_comparison(
        &format!(
            "{variant:?} M={} K={} N={} {spec:?}",
            spec.m, spec.k, spec.n
        ),
        &cmp,
    );
}

/// Indices of C that the GEMM writes.
fn view_indices(spec: &GemmSpec) -> Vec<usize> {
    let c = spec.c;
    let mut out = Vec::new();
    for batch in 0..spec.batch {
        for i in 0..spec.m {
            for j in 0..spec.n {
                out.push(c.offset + batch * c.batch_stride + i * c.row_stride + j);
            }
        }
    }
    out
}

/// The shapes MπFormer uses (M×K×N) plus awkward ones.
const SHAPES: &[(usize, usize, usize)] = &[
    (1, 7, 512),      // joint token
    (100, 512, 2048), // transformer FF up
    (6272, 7, 64),    // SA1 first layer, per source point
    (1, 512, 7),      // action decoder
    (3, 5, 2),
    (37, 13, 29),
    (33, 64, 65),
];

#[test]
fn strided_matches_cpu_at_odd_shapes() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let mut rng = testing::rng(11);
        for &(m, k, n) in SHAPES {
            run_case(gpu, &mut rng, GemmSpec::new(m, k, n), GemmVariant::Strided);
        }
    });
}

#[test]
fn vec4_matches_cpu_where_it_applies() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let mut rng = testing::rng(12);
        for &(m, k, n) in &[
            (1, 8, 512),
            (100, 512, 2048),
            (98, 260, 516),
            (5, 4, 4),
            (37, 12, 20),
            (131, 64, 68),
        ] {
            run_case(gpu, &mut rng, GemmSpec::new(m, k, n), GemmVariant::Vec4);
        }
    });
}

#[test]
fn auto_variant_choice_follows_the_layout() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let a = gpu.zeros::<f32>("a", &[100 * 512]);
        let b = gpu.zeros::<f32>("b", &[512 * 12]);
        let c = gpu.zeros::<f32>("c", &[100 * 12]);
        let aligned = Gemm::new(gpu, GemmSpec::new(100, 512, 12), &a, &b, None, &c).unwrap();
        assert_eq!(aligned.variant(), GemmVariant::Vec4);
        let odd = Gemm::new(gpu, GemmSpec::new(100, 512, 7), &a, &b, None, &c).unwrap();
        assert_eq!(odd.variant(), GemmVariant::Strided);
    });
}

#[test]
fn transposes_bias_activations_and_batches() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let mut rng = testing::rng(13);
        for act in [
            Activation::None,
            Activation::Relu,
            Activation::Gelu,
            Activation::LeakyRelu,
        ] {
            let (m, k, n) = (19, 24, 36);
            let specs = [
                GemmSpec::new(m, k, n).with_bias().activation(act),
                GemmSpec::new(m, k, n).trans_a().with_bias().activation(act),
                GemmSpec::new(m, k, n).trans_b().with_bias().activation(act),
                GemmSpec::new(m, k, n).trans_a().trans_b().activation(act),
                GemmSpec::new(m, k, n)
                    .batched(3)
                    .with_bias()
                    .activation(act),
                GemmSpec::new(m, k, n)
                    .trans_b()
                    .batched(5)
                    .accumulate()
                    .activation(act),
            ];
            for spec in specs {
                run_case(gpu, &mut rng, spec, GemmVariant::Strided);
                if spec.fits_vec4() {
                    run_case(gpu, &mut rng, spec, GemmVariant::Vec4);
                }
            }
        }
    });
}

#[test]
fn gelu_is_the_exact_erf_form_over_a_wide_range() {
    testing::each_device(|| {
        // GELU(x) on x in [-8, 8] through a 1×1×N product with A = 1.
        let gpu = testing::gpu();
        let n = 4001;
        let xs: Vec<f32> = (0..n)
            .map(|i| -8.0 + 16.0 * i as f32 / (n - 1) as f32)
            .collect();
        let spec = GemmSpec::new(1, 1, n).activation(Activation::Gelu);
        let a = gpu.tensor("one", &[1], &[1.0f32]).unwrap();
        let b = gpu.tensor("x", &[n], &xs).unwrap();
        let c = testing::poisoned(gpu, "gelu", &[n]);
        let gemm = Gemm::new(gpu, spec, &a, &b, None, &c).unwrap();
        let mut rec = Recorder::new(gpu, "gelu");
        gemm.record(&mut rec);
        rec.run().unwrap();
        let got = gpu.read(&c).unwrap();
        let want: Vec<f32> = xs
            .iter()
            .map(|&x| cpu::activate(x as f64, Activation::Gelu) as f32)
            .collect();
        // erf approximation error 1.5e-7, times |x|/2, plus f32 rounding.
        testing::assert_close(
            "gelu",
            &got,
            &want,
            testing::Tolerance {
                abs: 1e-6,
                rel: 1e-6,
            },
        );
    });
}

#[test]
fn strided_views_write_only_their_slice() {
    testing::each_device(|| {
        // C is a 6-column slice (columns 3..9) of a 10-column buffer; B is a slice too.
        let gpu = testing::gpu();
        let mut rng = testing::rng(14);
        let mut spec = GemmSpec::new(9, 5, 6);
        spec.b.offset = 7;
        spec.b.row_stride = 11;
        spec.c.offset = 3;
        spec.c.row_stride = 10;
        run_case(gpu, &mut rng, spec, GemmVariant::Strided);
    });
}

#[test]
fn bad_shapes_are_typed_errors() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let a = gpu.zeros::<f32>("a", &[10 * 4]);
        let b = gpu.zeros::<f32>("b", &[4 * 3]);
        let c = gpu.zeros::<f32>("c", &[10 * 3]);
        let short_c = gpu.zeros::<f32>("c", &[29]);
        assert!(Gemm::new(gpu, GemmSpec::new(10, 4, 3), &a, &b, None, &c).is_ok());
        let err = Gemm::new(gpu, GemmSpec::new(10, 4, 3), &a, &b, None, &short_c)
            .err()
            .unwrap();
        assert!(
            err.to_string().contains("operand C") && err.to_string().contains("at least 30"),
            "{err}"
        );
        let err = Gemm::new(gpu, GemmSpec::new(10, 4, 3).with_bias(), &a, &b, None, &c)
            .err()
            .unwrap();
        assert!(err.to_string().contains("bias"), "{err}");
        let err = Gemm::with_variant(
            gpu,
            GemmSpec::new(10, 4, 3),
            GemmVariant::Vec4,
            GemmTuning::for_gpu(gpu),
            &a,
            &b,
            None,
            &c,
        )
        .err()
        .unwrap();
        assert!(err.to_string().contains("vec4"), "{err}");
        let err = Gemm::new(gpu, GemmSpec::new(0, 4, 3), &a, &b, None, &c)
            .err()
            .unwrap();
        assert!(err.to_string().contains("positive"), "{err}");
    });
}

#[test]
fn a_chain_of_gemms_is_one_submit() {
    testing::each_device(|| {
        // A two-layer MLP recorded into one encoder: one pass, one submit.
        let gpu = testing::gpu();
        let mut rng = testing::rng(15);
        let x = gpu
            .tensor(
                "x",
                &[64 * 16],
                &testing::uniform(&mut rng, 64 * 16, -1.0, 1.0),
            )
            .unwrap();
        let w1 = gpu
            .tensor(
                "w1",
                &[16 * 32],
                &testing::uniform(&mut rng, 16 * 32, -1.0, 1.0),
            )
            .unwrap();
        let w2 = gpu
            .tensor(
                "w2",
                &[32 * 8],
                &testing::uniform(&mut rng, 32 * 8, -1.0, 1.0),
            )
            .unwrap();
        let h = gpu.zeros::<f32>("h", &[64 * 32]);
        let y = gpu.zeros::<f32>("y", &[64 * 8]);
        let l1 = Gemm::new(
            gpu,
            GemmSpec::new(64, 16, 32).activation(Activation::Relu),
            &x,
            &w1,
            None,
            &h,
        )
        .unwrap();
        let l2 = Gemm::new(gpu, GemmSpec::new(64, 32, 8), &h, &w2, None, &y).unwrap();
        let ((), used) = counters::count(|| {
            let mut rec = Recorder::new(gpu, "mlp");
            l1.record(&mut rec);
            l2.record(&mut rec);
            rec.run().unwrap();
        });
        assert_eq!(
            (used.dispatches, used.passes, used.submits),
            (2, 1, 1),
            "{used}"
        );
        assert_eq!(used.uploads + used.readbacks, 0, "{used}");
        // And the chained result is right.
        let xs = gpu.read(&x).unwrap();
        let (w1s, w2s) = (gpu.read(&w1).unwrap(), gpu.read(&w2).unwrap());
        let mut hs = vec![0.0; 64 * 32];
        cpu::gemm(
            &GemmSpec::new(64, 16, 32).activation(Activation::Relu),
            &xs,
            &w1s,
            None,
            &mut hs,
        );
        let mut ys = vec![0.0; 64 * 8];
        cpu::gemm(&GemmSpec::new(64, 32, 8), &hs, &w2s, None, &mut ys);
        testing::assert_close(
            "mlp",
            &gpu.read(&y).unwrap(),
            &ys,
            testing::Tolerance {
                abs: 1e-4,
                rel: 1e-5,
            },
        );
    });
}

#[test]
fn row_norm_is_layernorm_before_the_product() {
    testing::each_device(|| {
        // Rows with an offset and spread like a residual stream. Tolerance
        // 1e-4·(1 + |want|): the kernel forms (A·B)/σ − μ/σ·ΣB in f32, so
        // rounding scales with the un-normalised product (|μ|·√K·|B|), not with
        // the result; measured ≤ 7e-6 here.
        let gpu = testing::gpu();
        let mut rng = testing::rng(16);
        let cases = [
            (100, 512, 1536),
            (37, 64, 20),
            (5, 12, 7),
            (1, 512, 2048),
            (3, 40, 21),
        ];
        for (m, k, n) in cases {
            let mut a = testing::uniform(&mut rng, m * k, -2.0, 2.0);
            for (i, v) in a.iter_mut().enumerate() {
                *v += 0.3 * ((i / k) % 5) as f32 - 0.6;
            }
            let b = testing::uniform(&mut rng, k * n, -0.1, 0.1);
            let bias = testing::uniform(&mut rng, n, -0.5, 0.5);
            let spec = GemmSpec::new(m, k, n)
                .row_norm(1e-5)
                .with_bias()
                .activation(Activation::Gelu);
            let (ga, gb, gbias) = (
                gpu.tensor("a", &[m * k], &a).unwrap(),
                gpu.tensor("b", &[k * n], &b).unwrap(),
                gpu.tensor("bias", &[n], &bias).unwrap(),
            );
            let mut want = vec![0.0; m * n];
            cpu::gemm(&spec, &a, &b, Some(&bias), &mut want);
            for variant in [
                GemmVariant::Strided,
                GemmVariant::Vec4,
                GemmVariant::RowVector,
            ] {
                if (variant == GemmVariant::Vec4 && !spec.fits_vec4())
                    || (variant == GemmVariant::RowVector && m > 4)
                {
                    continue;
                }
                let gc = testing::poisoned(gpu, "c", &[m * n]);
                let g = Gemm::with_variant(
                    gpu,
                    spec,
                    variant,
                    GemmTuning::for_gpu(gpu),
                    &ga,
                    &gb,
                    Some(&gbias),
                    &gc,
                )
                .unwrap();
                let mut rec = Recorder::new(gpu, "row norm");
                g.record(&mut rec);
                rec.run().unwrap();
                let cmp = testing::compare(
                    &gpu.read(&gc).unwrap(),
                    &want,
                    testing::Tolerance {
                        abs: 1e-4,
                        rel: 1e-4,
                    },
                );
                println!(
                    "row_norm {variant:?} {m}x{k}x{n}: max abs {:e}",
                    cmp.max_abs
                );
                testing::assert_comparison(&format!("row_norm {variant:?} {m}x{k}x{n}"), &cmp);
            }
        }
    });
}

#[test]
fn short_wide_and_matrix_vector_products_match_cpu() {
    // The shapes the host splits by columns (M < 256, M < N) and runs as
    // matrix-vector products (M ≤ 4): MπNets' fc layers, the decoders, the
    // action token of the last encoder layer — large enough to run in parallel.
    testing::each_device(|| {
        let gpu = testing::gpu();
        let mut rng = testing::rng(17);
        let specs = [
            GemmSpec::new(1, 1024, 2048)
                .trans_b()
                .with_bias()
                .activation(Activation::LeakyRelu),
            GemmSpec::new(1, 512, 2048)
                .with_bias()
                .activation(Activation::Gelu),
            GemmSpec::new(3, 512, 1536)
                .trans_b()
                .accumulate()
                .activation(Activation::Gelu),
            GemmSpec::new(2, 300, 700).trans_a().with_bias(),
            GemmSpec::new(4, 256, 520).batched(3).accumulate(),
            GemmSpec::new(100, 512, 2048)
                .trans_b()
                .with_bias()
                .activation(Activation::Relu),
            GemmSpec::new(120, 300, 900)
                .trans_a()
                .accumulate()
                .activation(Activation::Gelu),
        ];
        for spec in specs {
            run_case(gpu, &mut rng, spec, GemmVariant::Strided);
        }
    });
}

#[test]
fn tall_narrow_products_match_cpu() {
    // The host's narrow path (N ≤ 64, rows of A contiguous, ≥ 64 rows per
    // task): the SA edge MLPs. Rows not a multiple of its 6-row block, widths
    // not a multiple of its 16-column panel, B either way round, LayerNorm'd
    // rows, bias, activations and accumulation; then a wider product beside it.
    testing::each_device(|| {
        let gpu = testing::gpu();
        let mut rng = testing::rng(23);
        let specs = [
            GemmSpec::new(1003, 64, 64)
                .with_bias()
                .activation(Activation::Relu),
            GemmSpec::new(997, 37, 50).trans_b().accumulate(),
            GemmSpec::new(640, 131, 16)
                .trans_b()
                .with_bias()
                .accumulate()
                .activation(Activation::Gelu),
            GemmSpec::new(385, 67, 61).batched(2).with_bias(),
            GemmSpec::new(701, 64, 64).row_norm(1e-5).with_bias(),
            GemmSpec::new(4099, 7, 64)
                .with_bias()
                .activation(Activation::LeakyRelu),
            GemmSpec::new(300, 64, 65).with_bias(),
        ];
        for spec in specs {
            run_case(gpu, &mut rng, spec, GemmVariant::Strided);
        }
    });
}

#[test]
fn short_wide_products_match_cpu() {
    // Short products with a wide B, as the transformer runs at small
    // batches (the host cuts them by columns): odd row counts and widths,
    // long K, B either way round, LayerNorm'd rows, bias, activations,
    // accumulation, batches.
    testing::each_device(|| {
        let gpu = testing::gpu();
        let mut rng = testing::rng(29);
        let specs = [
            GemmSpec::new(100, 2048, 512)
                .trans_b()
                .with_bias()
                .accumulate(),
            GemmSpec::new(101, 600, 1000)
                .with_bias()
                .activation(Activation::Gelu),
            GemmSpec::new(17, 257, 83).trans_b().accumulate(),
            GemmSpec::new(250, 300, 130)
                .trans_b()
                .accumulate()
                .activation(Activation::LeakyRelu),
            GemmSpec::new(64, 512, 1536).row_norm(1e-5).trans_b(),
            GemmSpec::new(33, 100, 200).batched(3).with_bias(),
        ];
        for spec in specs {
            run_case(gpu, &mut rng, spec, GemmVariant::Strided);
        }
    });
}

#[test]
fn long_k_products_match_cpu() {
    // The host's split-K path (K ≥ 8192 and ≥ 16 × M, N: the SA weight and
    // bias gradients, K = the edge count): A transposed as in dW = Xᵀ·dY, K
    // not a multiple of the slices' 256, a matrix-vector slice (M = 1),
    // batches, bias, activations and accumulation into C.
    testing::each_device(|| {
        let gpu = testing::gpu();
        let mut rng = testing::rng(29);
        let specs = [
            GemmSpec::new(40, 20_011, 24).trans_a().accumulate(),
            GemmSpec::new(64, 8_193, 64)
                .trans_a()
                .with_bias()
                .activation(Activation::Relu),
            GemmSpec::new(1, 9_000, 64).accumulate(),
            GemmSpec::new(3, 12_000, 50).trans_b().with_bias(),
            GemmSpec::new(16, 10_000, 16)
                .batched(2)
                .trans_b()
                .with_bias()
                .accumulate()
                .activation(Activation::Gelu),
        ];
        for spec in specs {
            run_case(gpu, &mut rng, spec, GemmVariant::Strided);
        }
    });
}

#[test]
fn a_gemm_taller_than_one_grid_runs_as_several_dispatches() {
    // 65535 row blocks of 4 × 8 rows fit one grid dimension: a training
    // batch's edge GEMMs (2.1 M rows at batch 50) need more.
    testing::each_device(|| {
        let gpu = testing::gpu();
        let mut rng = testing::rng(18);
        let spec = GemmSpec::new(2_097_120 + 37, 2, 4)
            .with_bias()
            .activation(Activation::Relu);
        let ((), used) = avoid_everything::gpu::counters::count(|| {
            run_case(gpu, &mut rng, spec, GemmVariant::Strided)
        });
        assert!(used.dispatches >= 2, "{used}");
    });
}

#[test]
fn row_vector_matches_cpu_for_every_epilogue_and_layout() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let mut rng = testing::rng(31);
        for m in 1..=4 {
            // K below, at and well above the 16 lanes; N not a multiple of the 16 columns.
            for &(k, n) in &[(3, 5), (16, 16), (37, 50), (512, 33), (2112, 70)] {
                run_case(
                    gpu,
                    &mut rng,
                    GemmSpec::new(m, k, n),
                    GemmVariant::RowVector,
                );
            }
        }
        for act in [
            Activation::None,
            Activation::Relu,
            Activation::Gelu,
            Activation::LeakyRelu,
        ] {
            for spec in [
                GemmSpec::new(1, 300, 40).with_bias().activation(act),
                GemmSpec::new(3, 64, 21)
                    .trans_a()
                    .with_bias()
                    .activation(act),
                GemmSpec::new(2, 45, 18).trans_b().activation(act),
                GemmSpec::new(4, 29, 17)
                    .trans_a()
                    .trans_b()
                    .batched(3)
                    .with_bias()
                    .activation(act),
                GemmSpec::new(1, 130, 24)
                    .batched(5)
                    .accumulate()
                    .activation(act),
            ] {
                run_case(gpu, &mut rng, spec, GemmVariant::RowVector);
            }
        }
        // More than four rows is refused, and the automatic choice takes it for M ≤ 4.
        let a = gpu.zeros::<f32>("a", &[5 * 8]);
        let b = gpu.zeros::<f32>("b", &[8 * 8]);
        let c = gpu.zeros::<f32>("c", &[5 * 8]);
        let five = GemmSpec::new(5, 8, 8);
        let tuning = GemmTuning::for_gpu(gpu);
        assert!(
            Gemm::with_variant(gpu, five, GemmVariant::RowVector, tuning, &a, &b, None, &c)
                .is_err()
        );
        let one = Gemm::new(gpu, GemmSpec::new(1, 8, 8), &a, &b, None, &c).unwrap();
        assert_eq!(one.variant(), GemmVariant::RowVector);
    });
}

#[test]
fn a_device_row_count_limits_the_rows_computed() {
    // `rows_from`: M is read from a device tensor at each record, so the rows
    // past it keep their sentinel; re-recording after the count changes follows it.
    const UNTOUCHED: f32 = -7777.0;
    testing::each_device(|| {
        let gpu = testing::gpu();
        let mut rng = testing::rng(23);
        for variant in [
            GemmVariant::Vec4,
            GemmVariant::Strided,
            GemmVariant::RowVector,
        ] {
            let m = if variant == GemmVariant::RowVector {
                4
            } else {
                77
            };
            let spec = GemmSpec::new(m, 12, 8)
                .with_bias()
                .activation(Activation::Relu);
            let (na, nb, nbias, nc) = spec.spans();
            let a = testing::uniform(&mut rng, na, -1.0, 1.0);
            let b = testing::uniform(&mut rng, nb, -1.0, 1.0);
            let bias = testing::uniform(&mut rng, nbias, -1.0, 1.0);
            let t = |name: &str, v: &[f32]| gpu.tensor(name, &[v.len()], v).unwrap();
            let (ga, gb, gbias) = (t("a", &a), t("b", &b), t("bias", &bias));
            let gc = gpu.zeros::<f32>("c", &[nc]);
            let rows = gpu.tensor("rows", &[3], &[9u32, 0, 0]).unwrap();
            let gemm = Gemm::with_variant(
                gpu,
                spec,
                variant,
                GemmTuning::for_gpu(gpu),
                &ga,
                &gb,
                Some(&gbias),
                &gc,
            )
            .unwrap()
            .rows_from(&rows, 1, Gemm::rows_per_dispatch(gpu))
            .unwrap();
            let mut full = vec![0.0f32; nc];
            cpu::gemm(&spec, &a, &b, Some(&bias), &mut full);
            for live in [m - 1, 0, 3] {
                gpu.write(&rows, &[9, live as u32, 0]).unwrap();
                gpu.write(&gc, &vec![UNTOUCHED; nc]).unwrap();
                let mut rec = Recorder::new(gpu, "device rows");
                gemm.record(&mut rec);
                rec.run().unwrap();
                let got = gpu.read(&gc).unwrap();
                let mut want = vec![UNTOUCHED; nc];
                want[..live * 8].copy_from_slice(&full[..live * 8]);
                let cmp = compare_with(&got, &want, |_, w| 1e-5 * (1.0 + w.abs()));
                testing::assert_comparison(&format!("{variant:?} with {live} of {m} rows"), &cmp);
            }
        }
        // A count index past the tensor is refused: one element per dispatch.
        let spec = GemmSpec::new(8, 4, 4);
        let t = |n: usize| gpu.zeros::<f32>("t", &[n]);
        let rows = gpu.zeros::<u32>("rows", &[1]);
        let small = Gemm::new(gpu, spec, &t(32), &t(16), None, &t(32)).unwrap();
        assert!(small.rows_from(&rows, 1, 8).is_err());
        let tall = GemmSpec::new(Gemm::rows_per_dispatch(gpu) + 37, 1, 4);
        let (na, _, _, nc) = tall.spans();
        let (ga, gb, gc) = (t(na), t(4), t(nc));
        let gemm = Gemm::new(gpu, tall, &ga, &gb, None, &gc).unwrap();
        assert!(gemm
            .rows_from(&rows, 0, Gemm::rows_per_dispatch(gpu))
            .is_err());
        // Two dispatches, each reading its own rows: all of the first part's, 20 of the second's.
        let part = Gemm::rows_per_dispatch(gpu);
        let two = gpu.tensor("parts", &[2], &[part as u32, 20]).unwrap();
        let gemm = Gemm::new(gpu, tall, &ga, &gb, None, &gc).unwrap();
        assert!(
            gemm.rows_from(&two, 0, part - 1).is_err(),
            "a part size that is not the product's"
        );
        let gemm = Gemm::new(gpu, tall, &ga, &gb, None, &gc).unwrap();
        let gemm = gemm.rows_from(&two, 0, part).unwrap();
        gpu.write(&ga, &vec![1.0f32; na]).unwrap();
        gpu.write(&gb, &[1.0f32, 2.0, 3.0, 4.0]).unwrap();
        gpu.write(&gc, &vec![UNTOUCHED; nc]).unwrap();
        let mut rec = Recorder::new(gpu, "two parts");
        gemm.record(&mut rec);
        rec.run().unwrap();
        let got = gpu.read(&gc).unwrap();
        let written = |r: usize| got[r * 4..r * 4 + 4] == [1.0, 2.0, 3.0, 4.0];
        assert!(written(0) && written(part - 1) && written(part) && written(part + 19));
        assert!(got[(part + 20) * 4..].iter().all(|&v| v == UNTOUCHED));
        let depth = Gemm::new(gpu, spec, &t(32), &t(16), None, &t(32)).unwrap();
        assert!(depth.depth_from(&rows, 1).is_err());
    });
}
