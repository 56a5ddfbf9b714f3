// depth_render.wgsl — depth_render (see depth.wgsl).

@group(0) @binding(0) var<storage, read> cams: array<Cam>;
@group(0) @binding(1) var<storage, read> prims: array<Primitive>;
@group(0) @binding(2) var<storage, read> spheres: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> depth: array<f32>;
@group(0) @binding(4) var<storage, read_write> seg: array<u32>;
@group(0) @binding(5) var<uniform> p: DepthParams;

@compute @workgroup_size(64)
fn depth_render(@builtin(global_invocation_id) gid: vec3<u32>) {
    let px = gid.x;
    let b = gid.y;
    let n = p.width * p.height;
    if (px >= n || b >= p.batch) {
        return;
    }
    let c = cams[b];
    let o = cam_origin(c);
    let d = pixel_ray(c, px % p.width, px / p.width);
    var best = NO_HIT;
    var kind = 0u;
    for (var m = 0u; m < p.max_prims; m = m + 1u) {
        let q = prims[b * p.max_prims + m];
        if (q.info.x != 0u) {
            let t = primitive_hit(q, o, d);
            if (t < best) {
                best = t;
                kind = 1u;
            }
        }
    }
    let spheres_drawn = select(0u, p.n_spheres, c.opts.x == 1u);
    for (var i = 0u; i < spheres_drawn; i = i + 1u) {
        let s = spheres[b * p.n_spheres + i];
        let t = sphere_hit(s.xyz, s.w, o, d);
        if (t < best) {
            best = t;
            kind = 2u;
        }
    }
    if (best > p.max_depth) {
        best = 0.0;
        kind = 0u;
    }
    depth[b * n + px] = best;
    seg[b * n + px] = kind;
}
