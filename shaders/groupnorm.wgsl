// groupnorm.wgsl — GroupNorm over the channels of each row, then an activation.
//
// group_norm: one invocation per (group g, row b): gid.x = g, gid.y = b. Over
//   the C/G channels c of the group: μ, σ² (two passes, biased variance, as
//   torch.nn.GroupNorm), then
//   out[b, c] = act((x[b, c] − μ) / √(σ² + eps) · γ[c] + β[c]),
//   act = identity (0) or LeakyReLU with slope 0.01 (1).
// Bindings: 0 x f32 [B, C] · 1 gamma f32 [C] · 2 beta f32 [C] · 3 out f32 [B, C]
//           · 4 p GroupNormParams (mirrors src/ops/groupnorm/mod.rs)

// GroupNormParams and group_stats come from groupnorm_common.wgsl.

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> gamma: array<f32>;
@group(0) @binding(2) var<storage, read> beta: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;
@group(0) @binding(4) var<uniform> p: GroupNormParams;

@compute @workgroup_size(64)
fn group_norm(@builtin(global_invocation_id) gid: vec3<u32>) {
    let g = gid.x;
    let b = gid.y;
    if (g >= p.groups || b >= p.rows) {
        return;
    }
    let width = p.channels / p.groups;
    let first = b * p.channels + g * width;
    let stats = group_stats(first, width);
    let mean = stats.x;
    let inv = stats.y;
    for (var i = 0u; i < width; i = i + 1u) {
        let c = g * width + i;
        var v = (x[first + i] - mean) * inv * gamma[c] + beta[c];
        if (p.act == 1u && v < 0.0) {
            v = v * 0.01;
        }
        out[first + i] = v;
    }
}
