// attention_backward.wgsl — the backward of attention.wgsl (same layouts).
//
// With a_ij = softmax_j(s_ij), s_ij = scale·Q_i·K_j, the dropout factors
// m_ij (keep/(1 − p), or 1 without dropout; the forward's mask, recomputed),
// O_i = Σ_j a_ij m_ij V_j, and dO the output's gradient (rows i < q_begin
// carry none):
//   D_i = dO_i·O_i,  ds_ij = a_ij (m_ij dO_i·V_j − D_i),
//   dQ_i = scale Σ_j ds_ij K_j,  dK_j = scale Σ_{i ≥ q_begin} ds_ij Q_i,
//   dV_j = Σ_{i ≥ q_begin} a_ij m_ij dO_i.
// attention_backward_queries: one invocation per (query i ≥ q_begin, head h,
//   example b): writes dQ_i (dQ of rows < q_begin is 0) and leaves the row's
//   maximum, softmax normaliser and D_i in stats [B, H, L, 3].
// attention_backward_keys: one invocation per (key j, head h, example b),
//   after the first pass: writes dK_j and dV_j.
// Bindings (both): 0 qkv f32 [B, L, 3d] · 1 dout f32 [B, L, d]
//   · 2 dqkv f32 [B, L, 3d] · 3 stats f32 [B, H, L, 3] · 4 p AttnParams
// AttnParams and dropout_factor are attention_common.wgsl (prepended).

@group(0) @binding(0) var<storage, read> qkv: array<f32>;
@group(0) @binding(1) var<storage, read> dout: array<f32>;
@group(0) @binding(2) var<storage, read_write> dqkv: array<f32>;
@group(0) @binding(3) var<storage, read_write> stats: array<f32>;
@group(0) @binding(4) var<uniform> p: AttnParams;

// Index of feature c of part (0 Q, 1 K, 2 V) of head h at token t of example b.
fn at(b: u32, t: u32, part: u32, h: u32, c: u32) -> u32 {
    let d = p.heads * p.head_dim;
    return (b * p.tokens + t) * 3u * d + part * d + h * p.head_dim + c;
}

fn grad_at(b: u32, t: u32, h: u32, c: u32) -> u32 {
    return (b * p.tokens + t) * p.heads * p.head_dim + h * p.head_dim + c;
}

fn score(b: u32, h: u32, i: u32, j: u32) -> f32 {
    var s = 0.0;
    for (var c = 0u; c < p.head_dim; c = c + 1u) {
        s = s + qkv[at(b, i, 0u, h, c)] * qkv[at(b, j, 1u, h, c)];
    }
    return s * p.scale;
}

// dO_i · V_j.
fn dov(b: u32, h: u32, i: u32, j: u32) -> f32 {
    var s = 0.0;
    for (var c = 0u; c < p.head_dim; c = c + 1u) {
        s = s + dout[grad_at(b, i, h, c)] * qkv[at(b, j, 2u, h, c)];
    }
    return s;
}

fn stat(b: u32, h: u32, i: u32, k: u32) -> u32 {
    return ((b * p.heads + h) * p.tokens + i) * 3u + k;
}

@compute @workgroup_size(32)
fn attention_backward_queries(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    let h = gid.y;
    let b = gid.z;
    if (i >= p.tokens || h >= p.heads || b >= p.batch) {
        return;
    }
    if (i < p.q_begin) {
        for (var c = 0u; c < p.head_dim; c = c + 1u) {
            dqkv[at(b, i, 0u, h, c)] = 0.0;
        }
        return;
    }
    var m = -3.4e38;
    for (var j = 0u; j < p.tokens; j = j + 1u) {
        m = max(m, score(b, h, i, j));
    }
    var z = 0.0;
    var dsum = 0.0; // Σ_j e_ij m_ij (dO_i·V_j), so D_i = dsum / z
    for (var j = 0u; j < p.tokens; j = j + 1u) {
        let e = exp(score(b, h, i, j) - m);
        z = z + e;
        dsum = dsum + e * dropout_factor(b, h, i, j) * dov(b, h, i, j);
    }
    let big_d = dsum / z;
    stats[stat(b, h, i, 0u)] = m;
    stats[stat(b, h, i, 1u)] = z;
    stats[stat(b, h, i, 2u)] = big_d;
    for (var c = 0u; c < p.head_dim; c = c + 1u) {
        dqkv[at(b, i, 0u, h, c)] = 0.0;
    }
    for (var j = 0u; j < p.tokens; j = j + 1u) {
        let a = exp(score(b, h, i, j) - m) / z;
        let ds = a * (dropout_factor(b, h, i, j) * dov(b, h, i, j) - big_d) * p.scale;
        for (var c = 0u; c < p.head_dim; c = c + 1u) {
            dqkv[at(b, i, 0u, h, c)] = dqkv[at(b, i, 0u, h, c)] + ds * qkv[at(b, j, 1u, h, c)];
        }
    }
}

@compute @workgroup_size(32)
fn attention_backward_keys(@builtin(global_invocation_id) gid: vec3<u32>) {
    let j = gid.x;
    let h = gid.y;
    let b = gid.z;
    if (j >= p.tokens || h >= p.heads || b >= p.batch) {
        return;
    }
    for (var c = 0u; c < p.head_dim; c = c + 1u) {
        dqkv[at(b, j, 1u, h, c)] = 0.0;
        dqkv[at(b, j, 2u, h, c)] = 0.0;
    }
    for (var i = p.q_begin; i < p.tokens; i = i + 1u) {
        let a = exp(score(b, h, i, j) - stats[stat(b, h, i, 0u)]) / stats[stat(b, h, i, 1u)];
        let am = a * dropout_factor(b, h, i, j);
        let ds = (am * dov(b, h, i, j) - a * stats[stat(b, h, i, 2u)]) * p.scale;
        for (var c = 0u; c < p.head_dim; c = c + 1u) {
            dqkv[at(b, j, 1u, h, c)] = dqkv[at(b, j, 1u, h, c)] + ds * qkv[at(b, i, 0u, h, c)];
            dqkv[at(b, j, 2u, h, c)] = dqkv[at(b, j, 2u, h, c)] + am * dout[grad_at(b, i, h, c)];
        }
    }
}
