//! The plain CPU twin of the GEMM kernels (f64 accumulation): the spec the
//! GPU variants are tested against.

use super::{Activation, GemmSpec};

pub fn activate(x: f64, activation: Activation) -> f64 {
    match activation {
        Activation::None => x,
        Activation::Relu => x.max(0.0),
        Activation::Gelu => 0.5 * x * (1.0 + libm::erf(x / std::f64::consts::SQRT_2)),
        Activation::LeakyRelu => {
            if x > 0.0 {
                x
            } else {
                super::LEAKY_SLOPE as f64 * x
            }
        }
    }
}

/// Computes `spec` on the CPU, writing C in place (reading it first when the
/// spec accumulates). Buffers must be at least `spec.spans()` long.
pub fn gemm(spec: &GemmSpec, a: &[f32], b: &[f32], bias: Option<&[f32]>, c: &mut [f32]) {
    let (sa, sb, sc) = (spec.a, spec.b, spec.c);
    for batch in 0..spec.batch {
        for i in 0..spec.m {
            let row: Vec<f64> = (0..spec.k)
                .map(|k| {
                    a[sa.offset + batch * sa.batch_stride + i * sa.row_stride + k * sa.col_stride]
                        as f64
                })
                .collect();
            // With row_norm: LayerNorm without the affine part, then the product.
            let row = match spec.row_norm {
                None => row,
                Some(eps) => {
                    let mean = row.iter().sum::<f64>() / spec.k as f64;
                    let var = row.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / spec.k as f64;
                    let inv = 1.0 / (var + eps as f64).sqrt();
                    row.iter().map(|v| (v - mean) * inv).collect()
                }
            };
            for j in 0..spec.n {
                let mut sum: f64 = row
                    .iter()
                    .enumerate()
                    .map(|(k, av)| {
                        av * b[sb.offset
                            + batch * sb.batch_stride
                            + k * sb.row_stride
                            + j * sb.col_stride] as f64
                    })
                    .sum();
                if let Some(bias) = bias {
                    sum += bias[j] as f64;
                }
                let ci = sc.offset + batch * sc.batch_stride + i * sc.row_stride + j;
                let v = activate(sum, spec.activation);
                c[ci] = if spec.accumulate {
                    (c[ci] as f64 + v) as f32
                } else {
                    v as f32
                };
            }
        }
    }
}

/// Σ_k |A(i,k)|·|B(k,j)| + |bias_j| for every output: the scale a float32
/// dot product's rounding error is proportional to (for tolerances).
pub fn magnitude(spec: &GemmSpec, a: &[f32], b: &[f32], bias: Option<&[f32]>) -> Vec<f32> {
    let abs_a: Vec<f32> = a.iter().map(|x| x.abs()).collect();
    let abs_b: Vec<f32> = b.iter().map(|x| x.abs()).collect();
    let abs_bias: Option<Vec<f32>> = bias.map(|v| v.iter().map(|x| x.abs()).collect());
    let plain = GemmSpec {
        row_norm: None,
        activation: Activation::None,
        accumulate: false,
        ..*spec
    };
    let mut out = vec![0.0f32; spec.spans().3];
    gemm(&plain, &abs_a, &abs_b, abs_bias.as_deref(), &mut out);
    out
}
