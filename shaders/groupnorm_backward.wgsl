// groupnorm_backward.wgsl — the backward of groupnorm.wgsl's
// out = act(y), y = x̂·γ + β, x̂ = (x − μ_g)/√(σ²_g + eps) per (row, group).
// The activation's slope comes from the output's sign (LeakyReLU keeps it:
// out < 0 ⇔ y < 0), so the forward's output is all that is kept.
// group_norm_backward_input: one invocation per (group g, row b):
//   dy = dout · act'(out), dx̂ = dy·γ,
//   dx = (dx̂ − mean(dx̂) − x̂·mean(dx̂·x̂)) / √(σ² + eps) (written, not added),
//   and μ, 1/√(σ² + eps) into stats [B, G, 2].
// group_norm_backward_params: one invocation per channel c, after the first
//   pass: dγ[c] += Σ_b dy·x̂, dβ[c] += Σ_b dy.
// Bindings: 0 x · 1 gamma · 2 out · 3 dout · 4 dx · 5 dgamma · 6 dbeta
//           · 7 stats · 8 p GroupNormParams (as groupnorm.wgsl)

// GroupNormParams and group_stats come from groupnorm_common.wgsl.

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> gamma: array<f32>;
@group(0) @binding(2) var<storage, read> out: array<f32>;
@group(0) @binding(3) var<storage, read> dout: array<f32>;
@group(0) @binding(4) var<storage, read_write> dx: array<f32>;
@group(0) @binding(5) var<storage, read_write> dgamma: array<f32>;
@group(0) @binding(6) var<storage, read_write> dbeta: array<f32>;
@group(0) @binding(7) var<storage, read_write> stats: array<f32>;
@group(0) @binding(8) var<uniform> p: GroupNormParams;

// The gradient at y of element i.
fn dy_at(i: u32) -> f32 {
    if (p.act == 1u && out[i] < 0.0) {
        return dout[i] * 0.01;
    }
    return dout[i];
}

@compute @workgroup_size(64)
fn group_norm_backward_input(@builtin(global_invocation_id) gid: vec3<u32>) {
    let g = gid.x;
    let b = gid.y;
    if (g >= p.groups || b >= p.rows) {
        return;
    }
    let width = p.channels / p.groups;
    let first = b * p.channels + g * width;
    let moments = group_stats(first, width);
    let mean = moments.x;
    let inv = moments.y;
    var m1 = 0.0;
    var m2 = 0.0;
    for (var i = 0u; i < width; i = i + 1u) {
        let g_hat = dy_at(first + i) * gamma[g * width + i];
        m1 = m1 + g_hat;
        m2 = m2 + g_hat * (x[first + i] - mean) * inv;
    }
    m1 = m1 / f32(width);
    m2 = m2 / f32(width);
    for (var i = 0u; i < width; i = i + 1u) {
        let g_hat = dy_at(first + i) * gamma[g * width + i];
        let xh = (x[first + i] - mean) * inv;
        dx[first + i] = inv * (g_hat - m1 - xh * m2);
    }
    let s = (b * p.groups + g) * 2u;
    stats[s] = mean;
    stats[s + 1u] = inv;
}

@compute @workgroup_size(64)
fn group_norm_backward_params(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    if (c >= p.channels) {
        return;
    }
    let g = c / (p.channels / p.groups);
    var dg = 0.0;
    var db = 0.0;
    for (var b = 0u; b < p.rows; b = b + 1u) {
        let i = b * p.channels + c;
        let s = (b * p.groups + g) * 2u;
        let dy = dy_at(i);
        dg = dg + dy * (x[i] - stats[s]) * stats[s + 1u];
        db = db + dy;
    }
    dgamma[c] = dgamma[c] + dg;
    dbeta[c] = dbeta[c] + db;
}
