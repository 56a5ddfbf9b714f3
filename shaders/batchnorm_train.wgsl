// batchnorm_train.wgsl — BatchNorm1d in training mode over the real edges of
// a set-abstraction layer, and its backward (spec-models §1.2.2: statistics
// over all edges of the mini-batch, as PyG's BatchNorm).
//
// Rows are edges e = r·S + s of x [R·S, C]; row e is real when s < count[r].
// Only real rows are read or written: the others (padding, or the unused tail
// of the packed edges, R = 1 with E = count[0] real rows) keep what they held.
// N = the number of real rows.
// bn_stats: one workgroup per channel c: mean and biased variance over the
//   real rows → stats[c] = (mean, 1/√(var + eps), N); the running statistics
//   move by momentum: rm ← (1 − m)·rm + m·mean, rv ← (1 − m)·rv + m·var·N/(N − 1).
// bn_apply: one invocation per (row, channel): y = (x − mean)·istd·γ + β.
// bn_grad_stats: one workgroup per channel: Σ dy and Σ dy·x̂ over real rows
//   → dγ += Σ dy·x̂, dβ += Σ dy (accumulated), kept in gstats for the next pass.
// bn_grad_input: one invocation per (row, channel): for real rows
//   dx = γ·istd/N · (N·dy − Σdy − x̂·Σ dy·x̂).
// Bindings (all): 0 x f32 [R·S, C] · 1 count u32 [R] · 2 gamma f32 [C]
//   · 3 beta f32 [C] · 4 y f32 [R·S, C] · 5 stats f32 [C, 3]
//   · 6 running f32 [2, C] (mean, var) · 7 dy f32 · 8 dx f32 · 9 dgamma f32 [C]
//   · 10 dbeta f32 [C] · 11 gstats f32 [C, 2] · 12 p BnParams

struct BnParams {
    rows: u32,     // R (centres)
    slots: u32,    // S
    width: u32,    // C
    _pad: u32,
    eps: f32,
    momentum: f32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> count: array<u32>;
@group(0) @binding(2) var<storage, read> gamma: array<f32>;
@group(0) @binding(3) var<storage, read> beta: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;
@group(0) @binding(5) var<storage, read_write> stats: array<f32>;
@group(0) @binding(6) var<storage, read_write> running: array<f32>;
@group(0) @binding(7) var<storage, read> dy: array<f32>;
@group(0) @binding(8) var<storage, read_write> dx: array<f32>;
@group(0) @binding(9) var<storage, read_write> dgamma: array<f32>;
@group(0) @binding(10) var<storage, read_write> dbeta: array<f32>;
@group(0) @binding(11) var<storage, read_write> gstats: array<f32>;
@group(0) @binding(12) var<uniform> p: BnParams;

const T: u32 = 256u;
var<workgroup> red_a: array<f32, 256>;
var<workgroup> red_b: array<f32, 256>;

fn is_real(e: u32) -> bool {
    return (e % p.slots) < count[e / p.slots];
}

fn reduce2(t: u32) {
    workgroupBarrier();
    for (var s = T / 2u; s > 0u; s = s / 2u) {
        if (t < s) {
            red_a[t] = red_a[t] + red_a[t + s];
            red_b[t] = red_b[t] + red_b[t + s];
        }
        workgroupBarrier();
    }
}

@compute @workgroup_size(256)
fn bn_stats(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let c = wid.x;
    let t = lid.x;
    let edges = p.rows * p.slots;
    // Two passes (mean, then squared deviations), as the LayerNorm kernels.
    var acc = 0.0;
    var real = 0.0;
    for (var e = t; e < edges; e = e + T) {
        if (is_real(e)) {
            acc = acc + x[e * p.width + c];
            real = real + 1.0;
        }
    }
    red_a[t] = acc;
    red_b[t] = real;
    reduce2(t);
    let n = red_b[0];
    let mean = red_a[0] / n;
    workgroupBarrier();
    var sq = 0.0;
    for (var e = t; e < edges; e = e + T) {
        if (is_real(e)) {
            let d = x[e * p.width + c] - mean;
            sq = sq + d * d;
        }
    }
    red_a[t] = sq;
    red_b[t] = 0.0;
    reduce2(t);
    if (t == 0u) {
        let var_ = red_a[0] / n;
        stats[c * 3u] = mean;
        stats[c * 3u + 1u] = inverseSqrt(var_ + p.eps);
        stats[c * 3u + 2u] = n;
        let unbiased = var_ * n / max(n - 1.0, 1.0);
        running[c] = (1.0 - p.momentum) * running[c] + p.momentum * mean;
        running[p.width + c] = (1.0 - p.momentum) * running[p.width + c] + p.momentum * unbiased;
    }
}

@compute @workgroup_size(64)
fn bn_apply(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    let e = gid.y + gid.z * 65535u;
    if (c >= p.width || e >= p.rows * p.slots || !is_real(e)) {
        return;
    }
    let xh = (x[e * p.width + c] - stats[c * 3u]) * stats[c * 3u + 1u];
    y[e * p.width + c] = xh * gamma[c] + beta[c];
}

@compute @workgroup_size(256)
fn bn_grad_stats(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let c = wid.x;
    let t = lid.x;
    let edges = p.rows * p.slots;
    var a = 0.0;
    var b = 0.0;
    for (var e = t; e < edges; e = e + T) {
        if (is_real(e)) {
            let g = dy[e * p.width + c];
            a = a + g;
            b = b + g * (x[e * p.width + c] - stats[c * 3u]) * stats[c * 3u + 1u];
        }
    }
    red_a[t] = a;
    red_b[t] = b;
    reduce2(t);
    if (t == 0u) {
        gstats[c * 2u] = red_a[0];
        gstats[c * 2u + 1u] = red_b[0];
        dbeta[c] = dbeta[c] + red_a[0];
        dgamma[c] = dgamma[c] + red_b[0];
    }
}

@compute @workgroup_size(64)
fn bn_grad_input(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    let e = gid.y + gid.z * 65535u;
    if (c >= p.width || e >= p.rows * p.slots || !is_real(e)) {
        return;
    }
    let n = stats[c * 3u + 2u];
    let istd = stats[c * 3u + 1u];
    let xh = (x[e * p.width + c] - stats[c * 3u]) * istd;
    let g = dy[e * p.width + c];
    dx[e * p.width + c] = gamma[c] * istd / n * (n * g - gstats[c * 2u] - xh * gstats[c * 2u + 1u]);
}
