// sa_pool_train.wgsl — the set-abstraction max-pool for training, and its backward.
//
// Edges are h[(b·k + i)·S + s, c] (S slots per centre; empty slots repeat
// slot 0, so the first maximum is always a real edge).
// max_pool_argmax: one invocation per (centre row r = b·k + i, channel c):
//   out[r, c] = max_s h[r·S + s, c], arg[r, c] = the first s attaining it.
// max_pool_backward: one invocation per (edge e = r·S + s, channel c):
//   dh[e, c] = dout[r, c] if s = arg[r, c], else 0 (the max routes its
//   gradient to one edge, as torch's max / scatter-max backward).
// Bindings: 0 h f32 [R·S, C] · 1 out f32 [R, C] · 2 arg u32 [R, C]
//   · 3 dout f32 [R, C] · 4 dh f32 [R·S, C] · 5 p PoolParams

struct PoolParams {
    rows: u32,
    slots: u32,
    width: u32,
    _pad: u32,
}

@group(0) @binding(0) var<storage, read> h: array<f32>;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read_write> arg: array<u32>;
@group(0) @binding(3) var<storage, read> dout: array<f32>;
@group(0) @binding(4) var<storage, read_write> dh: array<f32>;
@group(0) @binding(5) var<uniform> p: PoolParams;

@compute @workgroup_size(64)
fn max_pool_argmax(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    let r = gid.y + gid.z * 65535u;
    if (c >= p.width || r >= p.rows) {
        return;
    }
    var best = h[(r * p.slots) * p.width + c];
    var at = 0u;
    for (var s = 1u; s < p.slots; s = s + 1u) {
        let v = h[(r * p.slots + s) * p.width + c];
        if (v > best) {
            best = v;
            at = s;
        }
    }
    out[r * p.width + c] = best;
    arg[r * p.width + c] = at;
}

@compute @workgroup_size(64)
fn max_pool_backward(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    let e = gid.y + gid.z * 65535u;
    if (c >= p.width || e >= p.rows * p.slots) {
        return;
    }
    let r = e / p.slots;
    let s = e % p.slots;
    dh[e * p.width + c] = select(0.0, dout[r * p.width + c], arg[r * p.width + c] == s);
}
