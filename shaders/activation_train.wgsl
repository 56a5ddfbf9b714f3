// activation_train.wgsl — standalone activations for training, where the
// pre-activation must be kept for the backward (inference fuses them into
// the GEMM epilogue).
//
// activation_forward: y = act(x), binding 1 unused (bind x again), y in binding 2.
// activation_backward: dX = dY ⊙ act′(X) elementwise, X the pre-activation.
// act: 1 ReLU (1 where x > 0), 2 GELU, exact erf form: Φ(x) + x·φ(x),
//   3 LeakyReLU(0.01). With accumulate = 1 the result is added to dX.
// row_width > 0: only the first `rows` rows of that width (a count the step
//   computed on the device: the packed SA edges) are touched.
// Bindings: 0 x f32 [N] · 1 dy f32 [N] · 2 dx (or y) f32 [N] · 3 p ActParams

struct ActParams {
    n: u32,
    act: u32,
    accumulate: u32,
    row_width: u32,
    rows: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> dy: array<f32>;
@group(0) @binding(2) var<storage, read_write> dx: array<f32>;
@group(0) @binding(3) var<uniform> p: ActParams;

// erf_approx comes from erf.wgsl (prepended by the host).

// Elements the pass covers (the host's `extent`).
fn extent() -> u32 {
    if (p.row_width == 0u) {
        return p.n;
    }
    return min(p.rows, p.n / p.row_width) * p.row_width;
}

fn derivative(v: f32) -> f32 {
    if (p.act == 1u) {
        return select(0.0, 1.0, v > 0.0);
    }
    if (p.act == 2u) {
        let cdf = 0.5 * (1.0 + erf_approx(v * 0.70710678118654752));
        let pdf = 0.39894228040143268 * exp(-0.5 * v * v);
        return cdf + v * pdf;
    }
    return select(0.01, 1.0, v > 0.0);
}

fn activate(v: f32) -> f32 {
    if (p.act == 1u) {
        return max(v, 0.0);
    }
    if (p.act == 2u) {
        return 0.5 * v * (1.0 + erf_approx(v * 0.70710678118654752));
    }
    return select(0.01 * v, v, v > 0.0);
}

@compute @workgroup_size(256)
fn activation_forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    if (i >= extent()) {
        return;
    }
    dx[i] = activate(x[i]);
}

@compute @workgroup_size(256)
fn activation_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    if (i >= extent()) {
        return;
    }
    let g = dy[i] * derivative(x[i]);
    if (p.accumulate == 1u) {
        dx[i] = dx[i] + g;
    } else {
        dx[i] = g;
    }
}
