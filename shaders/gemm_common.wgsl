// gemm_common.wgsl — shared prelude of the GEMM family (prepended to each variant).
//
//   C[b](m, n) = (accumulate ? C[b](m, n) : 0) + act( Σ_k Â[b](m, k) · B[b](k, n) + bias[n] )
//
// with Â = A, or with ROW_NORM each row of A normalised as LayerNorm does
// without its affine part, Â(m, ·) = (A(m, ·) − μ_m)/√(σ²_m + eps) — computed as
// (A·B)(m, n)/σ_m − μ_m/σ_m · Σ_k B(k, n), the row statistics and column sums
// gathered from the loads the product makes anyway. A model folds LayerNorm's
// γ into B's rows and β·B into the bias, so a LayerNorm + Linear is one GEMM.
//
// Operands are strided views into flat f32 buffers, so transposes, batches and
// slices of larger buffers need no copies:
//   A(m, k) = a[a_off + b·a_bs + m·a_rs + k·a_cs]
//   B(k, n) = b[b_off + b·b_bs + k·b_rs + n·b_cs]
//   C(m, n) = c[c_off + b·c_bs + m·c_rs + n]
//
// Bindings (group 0):
//   0 a      storage read       f32 (or vec4<f32> in the vec4 variant), A's buffer
//   1 b      storage read       f32 (or vec4<f32>), B's buffer
//   2 bias   storage read       f32 [bias_off + n], read only when HAS_BIAS
//   3 c      storage read_write f32 (or vec4<f32>), C's buffer
//   4 p      uniform            GemmParams (mirrors `GemmParams` in src/gpu/gemm/mod.rs)
//
// Workgroup size WG_X × WG_Y is a per-adapter choice (pipeline-overridable).

struct GemmParams {
    m: u32, n: u32, k: u32, flags: u32,
    a_off: u32, a_rs: u32, a_cs: u32, a_bs: u32,
    b_off: u32, b_rs: u32, b_cs: u32, b_bs: u32,
    c_off: u32, c_rs: u32, c_bs: u32, bias_off: u32,
    eps: f32, _p0: u32, _p1: u32, _p2: u32,
}

const ACT_MASK: u32 = 3u;     // 0 none, 1 ReLU, 2 GELU (exact erf form), 3 LeakyReLU(0.01)
const LEAKY_SLOPE: f32 = 0.01;
const HAS_BIAS: u32 = 4u;
const ACCUMULATE: u32 = 8u;
const ROW_NORM: u32 = 16u;

override WG_X: u32 = 8u;
override WG_Y: u32 = 8u;

@group(0) @binding(2) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<uniform> p: GemmParams;

// erf_approx comes from erf.wgsl (prepended by the host).
fn gelu(x: f32) -> f32 {
    return 0.5 * x * (1.0 + erf_approx(x * 0.70710678118654752));
}

fn activate(v: vec4<f32>) -> vec4<f32> {
    switch (p.flags & ACT_MASK) {
        case 1u: { return max(v, vec4<f32>(0.0)); }
        case 2u: { return vec4<f32>(gelu(v.x), gelu(v.y), gelu(v.z), gelu(v.w)); }
        case 3u: { return select(v * LEAKY_SLOPE, v, v > vec4<f32>(0.0)); }
        default: { return v; }
    }
}

fn row_norm_on() -> bool {
    return (p.flags & ROW_NORM) != 0u;
}

// acc / σ − μ / σ · colsum for a row with Σa = stats.x and Σa² = stats.y over K.
fn normalise(acc: vec4<f32>, colsum: vec4<f32>, stats: vec2<f32>) -> vec4<f32> {
    if (!row_norm_on()) {
        return acc;
    }
    let k = f32(p.k);
    let mean = stats.x / k;
    let inv = inverseSqrt(max(stats.y / k - mean * mean, 0.0) + p.eps);
    return acc * inv - colsum * (mean * inv);
}

fn bias_at(col: u32) -> f32 {
    if ((p.flags & HAS_BIAS) != 0u && col < p.n) {
        return bias[p.bias_off + col];
    }
    return 0.0;
}

// Bias for columns col0 .. col0+3 (zero past the last column).
fn bias4(col0: u32) -> vec4<f32> {
    return vec4<f32>(bias_at(col0), bias_at(col0 + 1u), bias_at(col0 + 2u), bias_at(col0 + 3u));
}

// The four rows starting at row0, clamped to the last row so that loads stay
// in bounds; rows past the edge are computed but never stored.
fn clamped4(first: u32, count: u32) -> vec4<u32> {
    let last = count - 1u;
    return vec4<u32>(first, min(first + 1u, last), min(first + 2u, last), min(first + 3u, last));
}
