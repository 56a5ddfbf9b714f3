// layernorm_common.wgsl — shared by layernorm.wgsl and layernorm_backward.wgsl
// (prepended): the mean and 1/√(var + eps) of the `width` elements of the
// including file's `x` from `base` (two passes, biased variance, as
// torch.nn.LayerNorm), eps from its uniform `p`.

fn row_stats(base: u32, width: u32) -> vec2<f32> {
    var mean = 0.0;
    for (var c = 0u; c < width; c = c + 1u) {
        mean = mean + x[base + c];
    }
    mean = mean / f32(width);
    var var_sum = 0.0;
    for (var c = 0u; c < width; c = c + 1u) {
        let d = x[base + c] - mean;
        var_sum = var_sum + d * d;
    }
    return vec2<f32>(mean, 1.0 / sqrt(var_sum / f32(width) + p.eps));
}
