// sa_pool_packed.wgsl — max_pool_packed (see sa_common.wgsl): the max over
// each centre's packed rows, offsets[c] .. offsets[c] + min(count, S); a
// centre without edges gets 0 (PyG's scatter-max of nothing; a ball always
// holds its own centre, so the layers never produce one).
// grid (⌈k·width/4/64⌉, batch); bindings 1 h vec4, 2 count u32, 3 offsets u32, 4 out vec4.

@group(0) @binding(1) var<storage, read> h: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> count: array<u32>;
@group(0) @binding(3) var<storage, read> offsets: array<u32>;
@group(0) @binding(4) var<storage, read_write> out: array<vec4<f32>>;

@compute @workgroup_size(64)
fn max_pool_packed(@builtin(global_invocation_id) gid: vec3<u32>) {
    let w4 = p.width / 4u;
    let e = gid.x;
    let local = gid.y;
    if (e >= p.k * w4 || local >= p.batch) {
        return;
    }
    let c = local * p.k + e / w4;           // the centre within the chunk
    let c4 = e % w4;
    let edges = min(count[p.count_offset + p.first * p.k + c], p.slots);
    let r0 = offsets[c];
    var m = vec4<f32>(0.0);
    if (edges > 0u) {
        m = h[r0 * w4 + c4];
        for (var s = 1u; s < edges; s = s + 1u) {
            m = max(m, h[(r0 + s) * w4 + c4]);
        }
    }
    out[(p.first * p.k + c) * w4 + c4] = m;
}
