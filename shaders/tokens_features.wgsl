// tokens_features.wgsl — point_features (see tokens.wgsl).

@group(0) @binding(1) var<storage, read> cloud: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> label_embedding: array<f32>;
@group(0) @binding(3) var<storage, read> point_id: array<f32>;
@group(0) @binding(4) var<storage, read_write> x: array<f32>;

@compute @workgroup_size(64)
fn point_features(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    let b = gid.y;
    if (i >= p.points || b >= p.batch) {
        return;
    }
    let label = u32(clamp(round(cloud[b * p.points + i].w), 0.0, 2.0));
    let out0 = (b * p.points + i) * p.width;
    for (var c = 0u; c < p.width; c = c + 1u) {
        var v = label_embedding[label * p.width + c];
        if (i < p.robot_points) {
            v = v + point_id[i * p.width + c];
        }
        x[out0 + c] = v;
    }
}
