// sa_pool_train.wgsl — the set-abstraction max-pool for training, and its
// backward, over packed edges (see sa_packed_rows.wgsl): centre r owns the
// rows offsets[r] .. offsets[r + 1] of h; E = offsets[R] rows are real.
// max_pool_argmax: one invocation per (centre r, channel c):
//   out[r, c] = the max over its rows, arg[r, c] = the first row attaining it
//   (a centre without edges: 0 and 0xffffffff, which no row matches).
// max_pool_backward: one invocation per (row e < R·S, channel c):
//   dh[e, c] = dout[r, c] if e = arg[r, c] (r = e's centre), else 0 — also
//   for the rows past E (the max routes its gradient to one edge, as torch's
//   max / scatter-max backward).
// Bindings: 0 h f32 [R·S, C] · 1 out f32 [R, C] · 2 arg u32 [R, C]
//   · 3 dout f32 [R, C] · 4 dh f32 [R·S, C] · 5 p PoolParams · 6 offsets u32 [R + 1]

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
@group(0) @binding(6) var<storage, read> offsets: array<u32>;

@compute @workgroup_size(64)
fn max_pool_argmax(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    let r = gid.y + gid.z * 65535u;
    if (c >= p.width || r >= p.rows) {
        return;
    }
    let begin = offsets[r];
    let end = offsets[r + 1u];
    var best = 0.0;
    var at = 0xffffffffu;
    if (end > begin) {
        best = h[begin * p.width + c];
        at = begin;
        for (var e = begin + 1u; e < end; e = e + 1u) {
            let v = h[e * p.width + c];
            if (v > best) {
                best = v;
                at = e;
            }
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
    var g = 0.0;
    if (e < offsets[p.rows]) {
        let r = centre_of(e, p.rows);
        g = select(0.0, dout[r * p.width + c], arg[r * p.width + c] == e);
    }
    dh[e * p.width + c] = g;
}
