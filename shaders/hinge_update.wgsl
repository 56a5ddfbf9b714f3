// hinge_update.wgsl — hinge_update (see hinge.wgsl).

@group(0) @binding(0) var<storage, read> out: array<f32>;
@group(0) @binding(1) var<storage, read_write> s: array<f32>;
@group(0) @binding(2) var<storage, read_write> state: array<f32>;
@group(0) @binding(3) var<storage, read_write> vars: array<f32>;
@group(0) @binding(4) var<uniform> p: UpdateParams;

fn limit(a: vec4<f32>, b: vec4<f32>, j: u32) -> f32 {
    if (j < 4u) {
        return a[j];
    }
    return b[j - 4u];
}

@compute @workgroup_size(64)
fn hinge_update(@builtin(global_invocation_id) gid: vec3<u32>) {
    let b = gid.x;
    if (b >= p.batch) {
        return;
    }
    let n = p.dof;
    let row = b * (2u * n + 2u); // state row: m[0..n], t at [n], v[n + 1..2n + 1]
    let t = state[row + n] + 1.0;
    if (p.mode == 1u) {
        state[row + n] = t;
    }
    for (var j = 0u; j < n; j = j + 1u) {
        let g = out[b * (1u + n) + 1u + j];
        var x = s[b * n + j];
        if (p.mode == 0u) {
            x = x - p.lr * g / (abs(g) + p.eps);
        } else {
            let m = p.beta1 * state[row + j] + (1.0 - p.beta1) * g;
            let v = p.beta2 * state[row + n + 1u + j] + (1.0 - p.beta2) * g * g;
            state[row + j] = m;
            state[row + n + 1u + j] = v;
            let m_hat = m / (1.0 - pow(p.beta1, t));
            let v_hat = v / (1.0 - pow(p.beta2, t));
            x = x * (1.0 - p.lr * p.weight_decay) - p.lr * m_hat / (sqrt(v_hat) + p.eps);
        }
        x = clamp(x, limit(p.lo0, p.lo1, j), limit(p.hi0, p.hi1, j));
        s[b * n + j] = x;
        vars[b * p.n_vars + j] = x;
    }
}
