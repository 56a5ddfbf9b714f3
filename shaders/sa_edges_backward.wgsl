// sa_edges_backward.wgsl — the backward of edge_hidden's first Linear
// (sa_edges_packed.wgsl, activation none for training: pre[e] = src_part[j] +
// (pos_j − pos_i)·W_pos), given dpre [E, C] over the chunk's packed edges
// (see sa_packed_rows.wgsl): row e of centre r = local·k + i of examples
// first … first + batch − 1 is its slot s = e − offsets[r]; E = offsets[batch·k].
//
// edge_scatter: one invocation per (edge, channel): dsrc[b·n + j, c] += dpre[e, c]
//   (sources are shared by many edges: a compare-and-swap float add, so the
//   order of the additions, and the last bits, vary from run to run).
// edge_pos_grad: one workgroup per (axis a, channel c):
//   dW_pos[a, c] += Σ_e (pos_j − pos_i)_a · dpre[e, c].
// Bindings: 0 pos vec4 [B·n] · 1 centres vec4 [B·k] · 2 nbr u32 · 3 dpre f32 [E, C]
//   · 4 dsrc atomic f32 bits [B·n, C] · 5 dwpos f32 [3, C] · 6 p EdgeBackParams
//   · 7 offsets u32 [batch·k + 1]

struct EdgeBackParams {
    n: u32,
    k: u32,
    batch: u32,
    width: u32,
    slots: u32,
    first: u32,
    nbr_offset: u32,
    _pad: u32,
}

@group(0) @binding(0) var<storage, read> pos: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> centres: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> nbr: array<u32>;
@group(0) @binding(3) var<storage, read> dpre: array<f32>;
@group(0) @binding(4) var<storage, read_write> dsrc: array<atomic<u32>>;
@group(0) @binding(5) var<storage, read_write> dwpos: array<f32>;
@group(0) @binding(6) var<uniform> p: EdgeBackParams;
@group(0) @binding(7) var<storage, read> offsets: array<u32>;

fn atomic_add_f32(i: u32, v: f32) {
    var old = atomicLoad(&dsrc[i]);
    loop {
        let r = atomicCompareExchangeWeak(&dsrc[i], old, bitcast<u32>(bitcast<f32>(old) + v));
        if (r.exchanged) {
            break;
        }
        old = r.old_value;
    }
}

// Packed row e's example b, centre row (in the whole batch) and source index j.
fn edge_source(e: u32) -> vec3<u32> {
    let r = centre_of(e, p.batch * p.k);
    let centre = p.first * p.k + r;
    let s = e - offsets[r];
    return vec3<u32>(p.first + r / p.k, centre, nbr[p.nbr_offset + centre * p.slots + s]);
}

@compute @workgroup_size(64)
fn edge_scatter(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    let e = gid.y + gid.z * 65535u;
    if (c >= p.width || e >= offsets[p.batch * p.k]) {
        return;
    }
    let src = edge_source(e);
    let g = dpre[e * p.width + c];
    if (g == 0.0) {
        return;
    }
    atomic_add_f32((src.x * p.n + src.z) * p.width + c, g);
}

const T: u32 = 256u;
var<workgroup> red: array<f32, 256>;

@compute @workgroup_size(256)
fn edge_pos_grad(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let c = wid.x;
    let a = wid.y;
    let t = lid.x;
    var acc = 0.0;
    let edges = offsets[p.batch * p.k];
    for (var e = t; e < edges; e = e + T) {
        let src = edge_source(e);
        let d = pos[src.x * p.n + src.z].xyz - centres[src.y].xyz;
        acc = acc + d[a] * dpre[e * p.width + c];
    }
    red[t] = acc;
    workgroupBarrier();
    for (var s = T / 2u; s > 0u; s = s / 2u) {
        if (t < s) {
            red[t] = red[t] + red[t + s];
        }
        workgroupBarrier();
    }
    if (t == 0u) {
        dwpos[a * p.width + c] = dwpos[a * p.width + c] + red[0];
    }
}
