// train_loss_grad.wgsl — train_loss_grad (see train_loss.wgsl; Primitive from sdf_common.wgsl).

@group(0) @binding(0) var<storage, read> frames_pred: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> frames_expert: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> points: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> info: array<vec4<u32>>;
@group(0) @binding(4) var<storage, read> prims: array<Primitive>;
@group(0) @binding(5) var<storage, read> q: array<f32>;
@group(0) @binding(6) var<storage, read> delta: array<f32>;
@group(0) @binding(7) var<storage, read_write> terms: array<f32>;
@group(0) @binding(8) var<storage, read_write> grad: array<f32>;
@group(0) @binding(9) var<uniform> p: LossParams;

const THREADS: u32 = 64u;
const SLOTS: u32 = 10u; // point match, collision, MAX_DOF (8) joint gradients
var<workgroup> red: array<f32, 640>; // THREADS × SLOTS

fn place(b: u32, f: u32, x: vec3<f32>, expert: bool) -> vec3<f32> {
    let k = (b * p.n_frames + f) * 3u;
    var r0 = frames_pred[k];
    var r1 = frames_pred[k + 1u];
    var r2 = frames_pred[k + 2u];
    if (expert) {
        r0 = frames_expert[k];
        r1 = frames_expert[k + 1u];
        r2 = frames_expert[k + 2u];
    }
    return vec3<f32>(dot(r0.xyz, x) + r0.w, dot(r1.xyz, x) + r1.w, dot(r2.xyz, x) + r2.w);
}

fn sgn(v: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(sign(v.x), sign(v.y), sign(v.z));
}

@compute @workgroup_size(64)
fn train_loss_grad(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let b = wid.x;
    let t = lid.x;
    var acc = array<f32, 10>(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    if (b < p.batch) {
        for (var i = t; i < p.n_points; i = i + THREADS) {
            let f = info[i].x;
            let mask = info[i].y;
            let x_hat = place(b, f, points[i].xyz, false);
            let d = x_hat - place(b, f, points[i].xyz, true);
            acc[0] = acc[0] + dot(d, d) + abs(d.x) + abs(d.y) + abs(d.z);
            var g = p.w_pm * (2.0 * d + sgn(d));
            var best = FAR;
            var normal = vec3<f32>(0.0);
            for (var m = 0u; m < p.max_prims; m = m + 1u) {
                let pr = prims[b * p.max_prims + m];
                if (pr.info.x != 0u) {
                    let gd = primitive_sdf_grad(pr, x_hat);
                    if (gd.w < best) {
                        best = gd.w;
                        normal = gd.xyz;
                    }
                }
            }
            if (best < FAR && p.margin - best > 0.0) {
                acc[1] = acc[1] + (p.margin - best);
                g = g - p.w_col * normal;
            }
            for (var j = 0u; j < p.dof; j = j + 1u) {
                if ((mask & (1u << j)) == 0u) {
                    continue;
                }
                let child = p.children[j / 4u][j % 4u];
                let k = (b * p.n_frames + child) * 3u;
                let q0 = frames_pred[k];
                let q1 = frames_pred[k + 1u];
                let q2 = frames_pred[k + 2u];
                let a = p.axes[j];
                let axis = vec3<f32>(dot(q0.xyz, a.xyz), dot(q1.xyz, a.xyz), dot(q2.xyz, a.xyz));
                let origin = vec3<f32>(q0.w, q1.w, q2.w);
                acc[2u + j] = acc[2u + j] + a.w * dot(g, cross(axis, x_hat - origin));
            }
        }
    }
    for (var k = 0u; k < SLOTS; k = k + 1u) {
        red[t * SLOTS + k] = acc[k];
    }
    workgroupBarrier();
    for (var stride = THREADS / 2u; stride > 0u; stride = stride / 2u) {
        if (t < stride) {
            for (var k = 0u; k < SLOTS; k = k + 1u) {
                red[t * SLOTS + k] = red[t * SLOTS + k] + red[(t + stride) * SLOTS + k];
            }
        }
        workgroupBarrier();
    }
    if (t == 0u && b < p.batch) {
        terms[b * 2u] = red[0];
        terms[b * 2u + 1u] = red[1];
        let n = p.dof;
        for (var j = 0u; j < n; j = j + 1u) {
            let s = q[b * n + j] + delta[b * n + j];
            let inside = (s >= -1.0 && s <= 1.0) || p.straight_through != 0u;
            grad[b * n + j] = select(0.0, red[2u + j] * (upper(j) - lower(j)) / 2.0, inside);
        }
    }
}
