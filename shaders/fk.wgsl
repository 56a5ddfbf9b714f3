// fk.wgsl — batched forward kinematics: every frame of the chain for B configurations.
//
// Poses are 3×4 [R | t] matrices stored as three vec4 rows (row i = R_i0, R_i1,
// R_i2, t_i), world ← frame. The chain comes from the URDF as a joint table
// (no joint numbers here): joints in depth-first order, each with its parent
// and child frame, its origin pose, axis, kind and driving variable.
//
// fk_frames — one invocation per configuration b (workgroup 64):
//   frames[b, root] = roots[b] · root_offset; then for each joint j in
//   [joint_begin, joint_end): frames[b, child] = frames[b, parent] · origin_j · motion_j(v).
//   Bindings: 0 joints  storage read       Joint [n_joints]
//             1 vars    storage read       f32 [B, n_vars] (arm joints, then finger opening)
//             2 roots   storage read       vec4 [B, 3] (a pose per configuration)
//             3 frames  storage read_write vec4 [B, n_frames, 3]
//             4 p       uniform            FkParams (mirrors FkParams in src/robot/kinematics.rs)
//
// place_points.wgsl places points on the frames this kernel writes.
//
// A Jacobian or FK backward pass fits beside these: the per-joint world axes
// and origins it needs are the frames fk_frames already writes.

struct Joint {
    origin0: vec4<f32>,
    origin1: vec4<f32>,
    origin2: vec4<f32>,
    axis: vec4<f32>,      // xyz unit axis; w = drive multiplier
    info: vec4<u32>,      // parent frame, child frame, kind (0 fixed, 1 revolute, 2 prismatic), variable
    extra: vec4<f32>,     // x = drive offset
}

struct FkParams {
    batch: u32,
    n_frames: u32,
    n_vars: u32,
    root_frame: u32,
    joint_begin: u32,
    joint_end: u32,
    _pad0: u32,
    _pad1: u32,
    root_offset0: vec4<f32>,
    root_offset1: vec4<f32>,
    root_offset2: vec4<f32>,
}

struct Pose {
    r0: vec4<f32>,
    r1: vec4<f32>,
    r2: vec4<f32>,
}

// a · b: each row of the product is a combination of b's rows, plus a's translation.
fn compose(a: Pose, b: Pose) -> Pose {
    let t = vec4<f32>(0.0, 0.0, 0.0, 1.0);
    return Pose(
        a.r0.x * b.r0 + a.r0.y * b.r1 + a.r0.z * b.r2 + a.r0.w * t,
        a.r1.x * b.r0 + a.r1.y * b.r1 + a.r1.z * b.r2 + a.r1.w * t,
        a.r2.x * b.r0 + a.r2.y * b.r1 + a.r2.z * b.r2 + a.r2.w * t,
    );
}

// Rotation by angle v about unit axis k (Rodrigues), as a pose without translation.
fn rotation(k: vec3<f32>, v: f32) -> Pose {
    let c = cos(v);
    let s = sin(v);
    let u = 1.0 - c;
    return Pose(
        vec4<f32>(c + k.x * k.x * u, k.x * k.y * u - k.z * s, k.x * k.z * u + k.y * s, 0.0),
        vec4<f32>(k.y * k.x * u + k.z * s, c + k.y * k.y * u, k.y * k.z * u - k.x * s, 0.0),
        vec4<f32>(k.z * k.x * u - k.y * s, k.z * k.y * u + k.x * s, c + k.z * k.z * u, 0.0),
    );
}

fn translation(d: vec3<f32>) -> Pose {
    return Pose(vec4<f32>(1.0, 0.0, 0.0, d.x), vec4<f32>(0.0, 1.0, 0.0, d.y), vec4<f32>(0.0, 0.0, 1.0, d.z));
}

fn transform(t: Pose, p: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(dot(t.r0.xyz, p) + t.r0.w, dot(t.r1.xyz, p) + t.r1.w, dot(t.r2.xyz, p) + t.r2.w);
}

@group(0) @binding(0) var<storage, read> joints: array<Joint>;
@group(0) @binding(1) var<storage, read> vars: array<f32>;
@group(0) @binding(2) var<storage, read> roots: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> frames: array<vec4<f32>>;
@group(0) @binding(4) var<uniform> p: FkParams;

fn load_frame(b: u32, f: u32) -> Pose {
    let i = (b * p.n_frames + f) * 3u;
    return Pose(frames[i], frames[i + 1u], frames[i + 2u]);
}

fn store_frame(b: u32, f: u32, t: Pose) {
    let i = (b * p.n_frames + f) * 3u;
    frames[i] = t.r0;
    frames[i + 1u] = t.r1;
    frames[i + 2u] = t.r2;
}

@compute @workgroup_size(64)
fn fk_frames(@builtin(global_invocation_id) gid: vec3<u32>) {
    let b = gid.x;
    if (b >= p.batch) {
        return;
    }
    let root = Pose(roots[3u * b], roots[3u * b + 1u], roots[3u * b + 2u]);
    store_frame(b, p.root_frame, compose(root, Pose(p.root_offset0, p.root_offset1, p.root_offset2)));
    for (var j = p.joint_begin; j < p.joint_end; j = j + 1u) {
        let joint = joints[j];
        var local = Pose(joint.origin0, joint.origin1, joint.origin2);
        let kind = joint.info.z;
        if (kind != 0u) {
            let v = joint.axis.w * vars[b * p.n_vars + joint.info.w] + joint.extra.x;
            if (kind == 1u) {
                local = compose(local, rotation(joint.axis.xyz, v));
            } else {
                local = compose(local, translation(joint.axis.xyz * v));
            }
        }
        store_frame(b, joint.info.y, compose(load_frame(b, joint.info.x), local));
    }
}
