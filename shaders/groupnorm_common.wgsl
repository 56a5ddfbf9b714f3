// groupnorm_common.wgsl — shared by groupnorm.wgsl and groupnorm_backward.wgsl
// (prepended by the host): the parameters (mirroring src/ops/groupnorm/mod.rs)
// and one group's statistics, μ and 1/√(σ² + eps) (two passes, biased
// variance, as torch.nn.GroupNorm), over x[first .. first + width] of the
// including file's `x` binding.

struct GroupNormParams {
    rows: u32,
    channels: u32,
    groups: u32,
    act: u32,
    eps: f32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

fn group_stats(first: u32, width: u32) -> vec2<f32> {
    var sum = 0.0;
    for (var i = 0u; i < width; i = i + 1u) {
        sum = sum + x[first + i];
    }
    let mean = sum / f32(width);
    var sq = 0.0;
    for (var i = 0u; i < width; i = i + 1u) {
        let d = x[first + i] - mean;
        sq = sq + d * d;
    }
    return vec2<f32>(mean, inverseSqrt(sq / f32(width) + p.eps));
}
