// tokens_features_backward.wgsl — point_features_backward (see tokens_backward.wgsl).

@group(0) @binding(0) var<storage, read> cloud: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> dx: array<f32>;
@group(0) @binding(2) var<storage, read_write> dlabel: array<f32>;
@group(0) @binding(3) var<storage, read_write> dpoint_id: array<f32>;
@group(0) @binding(4) var<uniform> p: TokBackParams;

@compute @workgroup_size(64)
fn point_features_backward(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    let r = gid.y;
    if (c >= p.width || r >= 3u + p.robot_points) {
        return;
    }
    var acc = 0.0;
    if (r < 3u) {
        for (var b = 0u; b < p.batch; b = b + 1u) {
            for (var i = 0u; i < p.points; i = i + 1u) {
                if (u32(round(cloud[b * p.points + i].w)) == r) {
                    acc = acc + dx[(b * p.points + i) * p.width + c];
                }
            }
        }
        dlabel[r * p.width + c] = dlabel[r * p.width + c] + acc;
        return;
    }
    let i = r - 3u;
    for (var b = 0u; b < p.batch; b = b + 1u) {
        acc = acc + dx[(b * p.points + i) * p.width + c];
    }
    dpoint_id[i * p.width + c] = dpoint_id[i * p.width + c] + acc;
}
