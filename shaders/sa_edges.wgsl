// sa_edges.wgsl — edge_hidden (see sa_common.wgsl).

@group(0) @binding(1) var<storage, read> src_part: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> centre_part: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> nbr: array<u32>;
@group(0) @binding(4) var<storage, read_write> h: array<vec4<f32>>;

@compute @workgroup_size(64)
fn edge_hidden(@builtin(global_invocation_id) gid: vec3<u32>) {
    let w4 = p.width / 4u;
    let e = gid.x;
    let b = gid.y;
    if (e >= p.k * p.slots * w4 || b >= p.batch) {
        return;
    }
    let c4 = e % w4;
    let slot = e / w4;          // centre i · S + s within the example
    let i = slot / p.slots;
    let centre = b * p.k + i;
    var j = nbr[b * p.k * p.slots + slot];
    if (j == 0xffffffffu) {
        j = nbr[centre * p.slots];
    }
    let v = src_part[(b * p.n + j) * w4 + c4] - centre_part[centre * w4 + c4];
    h[(b * p.k * p.slots + slot) * w4 + c4] = max(v, vec4<f32>(0.0));
}
