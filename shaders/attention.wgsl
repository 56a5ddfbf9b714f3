// attention.wgsl — multi-head scaled dot-product attention, no mask.
//
// qkv is [B, L, 3·d] (Q, K, V side by side per token; head h uses features
// h·dk … h·dk + dk − 1 of each). One invocation per (query i, head h, example
// b) for queries i in [q_begin, L): gid.x = i − q_begin, gid.y = h, gid.z = b.
//   a_j = softmax_j( Σ_c Q[i, c]·K[j, c] · scale ),  out[b, i, h·dk + c] = Σ_j a_j V[j, c]
// Softmax subtracts the row maximum first. Scores are recomputed rather than
// stored (L is small: 100 tokens). Training drops probabilities: a_j becomes
// a_j·keep_j/(1 − p) with keep_j = hash(seed, ((b·H + h)·L + i)·L + j) ≥
// threshold (hash.wgsl, prepended); threshold 0 is inference (no dropout).
// AttnParams and dropout_factor are attention_common.wgsl (prepended).
//
// Bindings: 0 qkv storage read       f32 [B, L, 3d]
//           1 out storage read_write f32 [B, L, d] (rows < q_begin untouched)
//           2 p   uniform            AttnParams

@group(0) @binding(0) var<storage, read> qkv: array<f32>;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<uniform> p: AttnParams;

@compute @workgroup_size(32)
fn attention(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = p.q_begin + gid.x;
    let h = gid.y;
    let b = gid.z;
    if (i >= p.tokens || h >= p.heads || b >= p.batch) {
        return;
    }
    let d = p.heads * p.head_dim;
    let row = 3u * d;
    let q0 = (b * p.tokens + i) * row + h * p.head_dim;
    var m = -3.4e38;
    for (var j = 0u; j < p.tokens; j = j + 1u) {
        let k0 = (b * p.tokens + j) * row + d + h * p.head_dim;
        var s = 0.0;
        for (var c = 0u; c < p.head_dim; c = c + 1u) {
            s = s + qkv[q0 + c] * qkv[k0 + c];
        }
        m = max(m, s * p.scale);
    }
    var total = 0.0;
    let o0 = (b * p.tokens + i) * d + h * p.head_dim;
    for (var c = 0u; c < p.head_dim; c = c + 1u) {
        out[o0 + c] = 0.0;
    }
    for (var j = 0u; j < p.tokens; j = j + 1u) {
        let k0 = (b * p.tokens + j) * row + d + h * p.head_dim;
        var s = 0.0;
        for (var c = 0u; c < p.head_dim; c = c + 1u) {
            s = s + qkv[q0 + c] * qkv[k0 + c];
        }
        let w = exp(s * p.scale - m);
        total = total + w;
        let wk = w * dropout_factor(b, h, i, j);
        let v0 = k0 + d;
        for (var c = 0u; c < p.head_dim; c = c + 1u) {
            out[o0 + c] = out[o0 + c] + wk * qkv[v0 + c];
        }
    }
    for (var c = 0u; c < p.head_dim; c = c + 1u) {
        out[o0 + c] = out[o0 + c] / total;
    }
}
