// layernorm_backward.wgsl — LayerNorm backward over contiguous rows [R, W]
// (the forward: y = x̂·γ + β, x̂ = (x − μ)·s, s = 1/√(var + eps), biased var).
//
// layernorm_backward_input: one invocation per row r: with ĝ = dy·γ,
//   dx = s·(ĝ − mean(ĝ) − x̂·mean(ĝ·x̂)); added to dx when accumulate = 1.
//   Leaves (μ, s) of the row in stats for the next pass.
// layernorm_backward_params: one invocation per column c (after the input
//   pass): dγ_c += Σ_r dy_rc·x̂_rc, dβ_c += Σ_r dy_rc (always accumulated:
//   parameter gradients sum over uses; zero them at the start of a step).
// Bindings (both): 0 x f32 [R, W] · 1 gamma f32 [W] · 2 dy f32 [R, W]
//   · 3 dx f32 [R, W] · 4 dgamma f32 [W] · 5 dbeta f32 [W] · 6 stats f32 [R, 2]
//   · 7 p LnBackParams (row_stats: layernorm_common.wgsl, prepended)

struct LnBackParams {
    rows: u32,
    width: u32,
    accumulate: u32,
    _pad0: u32,
    eps: f32,
    _pad1: u32,
    _pad2: u32,
    _pad3: u32,
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> gamma: array<f32>;
@group(0) @binding(2) var<storage, read> dy: array<f32>;
@group(0) @binding(3) var<storage, read_write> dx: array<f32>;
@group(0) @binding(4) var<storage, read_write> dgamma: array<f32>;
@group(0) @binding(5) var<storage, read_write> dbeta: array<f32>;
@group(0) @binding(6) var<storage, read_write> stats: array<f32>;
@group(0) @binding(7) var<uniform> p: LnBackParams;

@compute @workgroup_size(64)
fn layernorm_backward_input(@builtin(global_invocation_id) gid: vec3<u32>) {
    let r = gid.x;
    if (r >= p.rows) {
        return;
    }
    let st = row_stats(r * p.width, p.width);
    stats[r * 2u] = st.x;
    stats[r * 2u + 1u] = st.y;
    let base = r * p.width;
    var mean_g = 0.0;
    var mean_gx = 0.0;
    for (var c = 0u; c < p.width; c = c + 1u) {
        let g = dy[base + c] * gamma[c];
        mean_g = mean_g + g;
        mean_gx = mean_gx + g * (x[base + c] - st.x) * st.y;
    }
    mean_g = mean_g / f32(p.width);
    mean_gx = mean_gx / f32(p.width);
    for (var c = 0u; c < p.width; c = c + 1u) {
        let xh = (x[base + c] - st.x) * st.y;
        let v = st.y * (dy[base + c] * gamma[c] - mean_g - xh * mean_gx);
        if (p.accumulate == 1u) {
            dx[base + c] = dx[base + c] + v;
        } else {
            dx[base + c] = v;
        }
    }
}

@compute @workgroup_size(64)
fn layernorm_backward_params(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    if (c >= p.width) {
        return;
    }
    var dg = 0.0;
    var db = 0.0;
    for (var r = 0u; r < p.rows; r = r + 1u) {
        let g = dy[r * p.width + c];
        dg = dg + g * (x[r * p.width + c] - stats[r * 2u]) * stats[r * 2u + 1u];
        db = db + g;
    }
    dgamma[c] = dgamma[c] + dg;
    dbeta[c] = dbeta[c] + db;
}
