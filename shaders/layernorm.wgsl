// layernorm.wgsl — LayerNorm over rows: out = (x − mean)/√(var + eps)·γ + β.
//
// One invocation per row r of a strided view: row r's elements are
// x[offset + r·row_stride + c], c < width (so the action-token rows of a
// [B, L, d] token buffer are a view too). Mean and variance in f32, two passes
// (biased variance, as torch: layernorm_common.wgsl, prepended). Output rows
// are written contiguously [rows, width].
//
// Bindings: 0 x     storage read       f32
//           1 gamma storage read       f32 [width]
//           2 beta  storage read       f32 [width]
//           3 out   storage read_write f32 [rows, width]
//           4 p     uniform            LnParams (mirrors src/ops/layernorm/mod.rs)

struct LnParams {
    rows: u32,
    width: u32,
    offset: u32,
    row_stride: u32,
    eps: f32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> gamma: array<f32>;
@group(0) @binding(2) var<storage, read> beta: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;
@group(0) @binding(4) var<uniform> p: LnParams;

@compute @workgroup_size(64)
fn layernorm(@builtin(global_invocation_id) gid: vec3<u32>) {
    let r = gid.x;
    if (r >= p.rows) {
        return;
    }
    let base = p.offset + r * p.row_stride;
    let stats = row_stats(base, p.width);
    let mean = stats.x;
    let inv = stats.y;
    for (var c = 0u; c < p.width; c = c + 1u) {
        out[r * p.width + c] = (x[base + c] - mean) * inv * gamma[c] + beta[c];
    }
}
