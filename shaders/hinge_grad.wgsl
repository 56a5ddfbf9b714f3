// hinge_grad.wgsl — hinge_grad (see hinge.wgsl; Primitive from sdf_common.wgsl).

@group(0) @binding(0) var<storage, read> frames: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> spheres: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> info: array<vec4<u32>>;
@group(0) @binding(3) var<storage, read> prims: array<Primitive>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;
@group(0) @binding(5) var<uniform> p: HingeParams;

fn frame_row(b: u32, f: u32, r: u32) -> vec4<f32> {
    return frames[(b * p.n_frames + f) * 3u + r];
}

@compute @workgroup_size(64)
fn hinge_grad(@builtin(global_invocation_id) gid: vec3<u32>) {
    let b = gid.x;
    if (b >= p.batch) {
        return;
    }
    var loss = 0.0;
    var grad = array<f32, 8>(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0); // MAX_DOF
    for (var i = 0u; i < p.n_spheres; i = i + 1u) {
        let s = spheres[i];
        let f = info[i].x;
        let mask = info[i].y;
        let r0 = frame_row(b, f, 0u);
        let r1 = frame_row(b, f, 1u);
        let r2 = frame_row(b, f, 2u);
        let c = vec3<f32>(dot(r0.xyz, s.xyz) + r0.w, dot(r1.xyz, s.xyz) + r1.w, dot(r2.xyz, s.xyz) + r2.w);
        var best = FAR;
        var normal = vec3<f32>(0.0);
        for (var m = 0u; m < p.max_prims; m = m + 1u) {
            let q = prims[b * p.max_prims + m];
            if (q.info.x != 0u) {
                let gd = primitive_sdf_grad(q, c);
                if (gd.w < best) {
                    best = gd.w;
                    normal = gd.xyz;
                }
            }
        }
        if (best >= FAR) {
            continue;
        }
        let violation = p.margin - (best - s.w);
        if (violation <= 0.0) {
            continue;
        }
        loss = loss + violation;
        for (var j = 0u; j < p.dof; j = j + 1u) {
            if ((mask & (1u << j)) == 0u) {
                continue;
            }
            let child = p.children[j / 4u][j % 4u];
            let q0 = frame_row(b, child, 0u);
            let q1 = frame_row(b, child, 1u);
            let q2 = frame_row(b, child, 2u);
            let k = p.axes[j];
            let axis = vec3<f32>(dot(q0.xyz, k.xyz), dot(q1.xyz, k.xyz), dot(q2.xyz, k.xyz));
            let origin = vec3<f32>(q0.w, q1.w, q2.w);
            let dp = k.w * cross(axis, c - origin);
            grad[j] = grad[j] - dot(normal, dp);
        }
    }
    let w = 1u + p.dof;
    out[b * w] = loss;
    for (var j = 0u; j < p.dof; j = j + 1u) {
        out[b * w + 1u + j] = grad[j];
    }
}
