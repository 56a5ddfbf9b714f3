// token_params.wgsl — the token constants of tokens.wgsl from their own
// parameters, and the parameters' gradients back from the constants'.
// The constants sum parameters (the action token with its type embedding,
// the joint embedding's bias with its type embedding), so training keeps
// the parameters apart, as PyTorch does, and repacks them every step.
//
// pack_token_constants: one invocation per (channel c, row r < 3 + dof):
//   row 0 = type[0]; 1 = action + type[2]; 2 = joint_b + type[1]; 3 + k = joint_wt[k].
// unpack_token_grads: one invocation per (channel c, row r < 3 + dof):
//   dtype[0] = dc[0], dtype[1] = dc[2], dtype[2] = dc[1], daction = dc[1],
//   djoint_b = dc[2], djoint_wt[k] = dc[3 + k] (overwritten).
// Bindings (both): 0 type [3, d] · 1 action [d] · 2 joint_b [d] · 3 joint_wt [dof, d]
//   · 4 consts [3 + dof, d] · 5 dconsts [3 + dof, d] · 6 dtype · 7 daction · 8 djoint_b
//   · 9 djoint_wt · 10 p TokParams

struct TokParams {
    width: u32,
    rows: u32,       // 3 + dof
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<storage, read_write> types: array<f32>;
@group(0) @binding(1) var<storage, read_write> action: array<f32>;
@group(0) @binding(2) var<storage, read_write> joint_b: array<f32>;
@group(0) @binding(3) var<storage, read_write> joint_wt: array<f32>;
@group(0) @binding(4) var<storage, read_write> consts: array<f32>;
@group(0) @binding(5) var<storage, read_write> dconsts: array<f32>;
@group(0) @binding(6) var<storage, read_write> dtypes: array<f32>;
@group(0) @binding(7) var<storage, read_write> daction: array<f32>;
@group(0) @binding(8) var<storage, read_write> djoint_b: array<f32>;
@group(0) @binding(9) var<storage, read_write> djoint_wt: array<f32>;
@group(0) @binding(10) var<uniform> p: TokParams;

@compute @workgroup_size(64)
fn pack_token_constants(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    let r = gid.y;
    let d = p.width;
    if (c >= d || r >= p.rows) {
        return;
    }
    var v = 0.0;
    if (r == 0u) {
        v = types[c];
    } else if (r == 1u) {
        v = action[c] + types[2u * d + c];
    } else if (r == 2u) {
        v = joint_b[c] + types[d + c];
    } else {
        v = joint_wt[(r - 3u) * d + c];
    }
    consts[r * d + c] = v;
}

@compute @workgroup_size(64)
fn unpack_token_grads(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    let r = gid.y;
    let d = p.width;
    if (c >= d || r >= p.rows) {
        return;
    }
    let g = dconsts[r * d + c];
    if (r == 0u) {
        dtypes[c] = g;
    } else if (r == 1u) {
        dtypes[2u * d + c] = g;
        daction[c] = g;
    } else if (r == 2u) {
        dtypes[d + c] = g;
        djoint_b[c] = g;
    } else {
        djoint_wt[(r - 3u) * d + c] = g;
    }
}
