// sa_gather.wgsl — gather_rows (see sa_common.wgsl).

@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read> idx: array<u32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;

@compute @workgroup_size(64)
fn gather_rows(@builtin(global_invocation_id) gid: vec3<u32>) {
    let e = gid.x;
    let b = gid.y;
    if (e >= p.k * p.width || b >= p.batch) {
        return;
    }
    let i = e / p.width;
    let c = e % p.width;
    let row = b * p.n + idx[b * p.k + i];
    out[(b * p.k + i) * p.width + c] = src[row * p.width + c];
}
