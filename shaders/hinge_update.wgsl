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
    let t = state[b * 16u + 7u] + 1.0;
    if (p.mode == 1u) {
        state[b * 16u + 7u] = t;
    }
    for (var j = 0u; j < 7u; j = j + 1u) {
        let g = out[b * 8u + 1u + j];
        var x = s[b * 7u + j];
        if (p.mode == 0u) {
            x = x - p.lr * g / (abs(g) + p.eps);
        } else {
            let m = p.beta1 * state[b * 16u + j] + (1.0 - p.beta1) * g;
            let v = p.beta2 * state[b * 16u + 8u + j] + (1.0 - p.beta2) * g * g;
            state[b * 16u + j] = m;
            state[b * 16u + 8u + j] = v;
            let m_hat = m / (1.0 - pow(p.beta1, t));
            let v_hat = v / (1.0 - pow(p.beta2, t));
            x = x * (1.0 - p.lr * p.weight_decay) - p.lr * m_hat / (sqrt(v_hat) + p.eps);
        }
        x = clamp(x, limit(p.lo0, p.lo1, j), limit(p.hi0, p.hi1, j));
        s[b * 7u + j] = x;
        vars[b * p.n_vars + j] = x;
    }
}
