// sa_edges_packed.wgsl — edge_hidden_packed (see sa_common.wgsl): slot
// s < min(count, S) of centre i (example b = first + local) goes to row
// offsets[local·k + i] + s of h; the empty slots are skipped.
// grid (⌈k·S·width/4/64⌉, batch); bindings 1 src_part vec4, 2 pos vec4,
// 3 centres vec4, 4 W_pos vec4, 5 nbr u32, 6 count u32, 7 offsets u32, 8 h vec4.

@group(0) @binding(1) var<storage, read> src_part: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> pos: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> centres: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> w_pos: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> nbr: array<u32>;
@group(0) @binding(6) var<storage, read> count: array<u32>;
@group(0) @binding(7) var<storage, read> offsets: array<u32>;
@group(0) @binding(8) var<storage, read_write> h: array<vec4<f32>>;

@compute @workgroup_size(64)
fn edge_hidden_packed(@builtin(global_invocation_id) gid: vec3<u32>) {
    let w4 = p.width / 4u;
    let e = gid.x;
    let local = gid.y;
    if (e >= p.k * p.slots * w4 || local >= p.batch) {
        return;
    }
    let b = p.first + local;
    let c4 = e % w4;
    let slot = e / w4;          // centre i · S + s within the example
    let i = slot / p.slots;
    let s = slot % p.slots;
    let centre = b * p.k + i;
    if (s >= min(count[p.count_offset + centre], p.slots)) {
        return;
    }
    let j = nbr[p.nbr_offset + b * p.k * p.slots + slot];
    let row = b * p.n + j;
    let d = pos[row].xyz - centres[centre].xyz;
    let pos_part = d.x * w_pos[c4] + d.y * w_pos[w4 + c4] + d.z * w_pos[2u * w4 + c4];
    let v = src_part[row * w4 + c4] + pos_part;
    var out = max(v, vec4<f32>(0.0));
    if (p.act == 1u) {
        out = select(v * 0.01, v, v > vec4<f32>(0.0));
    } else if (p.act == 2u) {
        out = v;
    }
    h[(offsets[local * p.k + i] + s) * w4 + c4] = out;
}
