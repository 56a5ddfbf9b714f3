// depth_points.wgsl — depth_points (see depth.wgsl).

@group(0) @binding(0) var<storage, read> cams: array<Cam>;
@group(0) @binding(1) var<storage, read> depth: array<f32>;
@group(0) @binding(2) var<storage, read> seg: array<u32>;
@group(0) @binding(3) var<storage, read_write> points: array<vec4<f32>>;
@group(0) @binding(4) var<uniform> p: DepthParams;

@compute @workgroup_size(64)
fn depth_points(@builtin(global_invocation_id) gid: vec3<u32>) {
    let px = gid.x;
    let b = gid.y;
    let n = p.width * p.height;
    if (px >= n || b >= p.batch) {
        return;
    }
    let c = cams[b];
    let z = depth[b * n + px];
    var out = vec4<f32>(0.0);
    if (seg[b * n + px] == 1u && z > 0.0 && z <= p.max_depth) {
        let w = cam_origin(c) + z * pixel_ray(c, px % p.width, px / p.width);
        if (all(w >= p.lo.xyz) && all(w <= p.hi.xyz)) {
            out = vec4<f32>(w, 1.0);
        }
    }
    points[b * n + px] = out;
}
