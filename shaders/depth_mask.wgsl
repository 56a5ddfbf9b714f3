// depth_mask.wgsl — depth_mask (see depth.wgsl).

@group(0) @binding(0) var<storage, read> spheres: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> points: array<vec4<f32>>;
@group(0) @binding(2) var<uniform> p: DepthParams;

@compute @workgroup_size(64)
fn depth_mask(@builtin(global_invocation_id) gid: vec3<u32>) {
    let px = gid.x;
    let b = gid.y;
    let n = p.width * p.height;
    if (px >= n || b >= p.batch) {
        return;
    }
    let q = points[b * n + px];
    if (q.w == 0.0) {
        return;
    }
    for (var i = 0u; i < p.n_spheres; i = i + 1u) {
        let s = spheres[b * p.n_spheres + i];
        if (distance(q.xyz, s.xyz) < s.w + p.robot_margin) {
            points[b * n + px] = vec4<f32>(0.0);
            return;
        }
    }
}
