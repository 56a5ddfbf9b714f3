// rollout_advance.wgsl — advance (see rollout.wgsl).

@group(0) @binding(0) var<storage, read> delta: array<f32>;
@group(0) @binding(1) var<storage, read_write> qn: array<f32>;
@group(0) @binding(2) var<storage, read_write> cand: array<f32>;
@group(0) @binding(3) var<storage, read_write> vars: array<f32>;
@group(0) @binding(4) var<storage, read_write> traj: array<f32>;
@group(0) @binding(5) var<storage, read_write> status: array<Status>;
@group(0) @binding(6) var<uniform> p: Params;

@compute @workgroup_size(64)
fn rollout_advance(@builtin(global_invocation_id) gid: vec3<u32>) {
    let b = gid.x;
    if (b >= p.batch) {
        return;
    }
    let st = status[b];
    if (p.mode == 1u && st.running == 0u) {
        return;
    }
    let slot = min(st.steps + 1u, p.traj_len - 1u);
    let n = p.dof;
    for (var j = 0u; j < n; j = j + 1u) {
        let s = clamp(qn[b * n + j] + delta[b * n + j], -1.0, 1.0);
        cand[b * n + j] = s;
        let lo = limit(p.lo0, p.lo1, j);
        let hi = limit(p.hi0, p.hi1, j);
        let rad = (s + 1.0) / 2.0 * (hi - lo) + lo;
        vars[b * p.n_vars + j] = rad;
        traj[(b * p.traj_len + slot) * n + j] = rad;
    }
}
