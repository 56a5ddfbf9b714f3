// sa_pool.wgsl — max_pool (see sa_common.wgsl).

@group(0) @binding(1) var<storage, read> h: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> out: array<vec4<f32>>;

@compute @workgroup_size(64)
fn max_pool(@builtin(global_invocation_id) gid: vec3<u32>) {
    let w4 = p.width / 4u;
    let e = gid.x;
    let local = gid.y;
    if (e >= p.k * w4 || local >= p.batch) {
        return;
    }
    let centre = local * p.k + e / w4;      // within the chunk's edge buffer
    let c4 = e % w4;
    var m = h[(centre * p.slots) * w4 + c4];
    for (var s = 1u; s < p.slots; s = s + 1u) {
        m = max(m, h[(centre * p.slots + s) * w4 + c4]);
    }
    out[(p.first * p.k + centre) * w4 + c4] = m;
}
