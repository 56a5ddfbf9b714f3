// train_loss_prepare.wgsl — train_loss_prepare (see train_loss.wgsl).

@group(0) @binding(0) var<storage, read> q: array<f32>;
@group(0) @binding(1) var<storage, read> delta: array<f32>;
@group(0) @binding(2) var<storage, read> supervision: array<f32>;
@group(0) @binding(3) var<storage, read_write> vars_pred: array<f32>;
@group(0) @binding(4) var<storage, read_write> vars_expert: array<f32>;
@group(0) @binding(5) var<uniform> p: LossParams;

@compute @workgroup_size(64)
fn train_loss_prepare(@builtin(global_invocation_id) gid: vec3<u32>) {
    let b = gid.x;
    if (b >= p.batch) {
        return;
    }
    let n = p.dof;
    for (var j = 0u; j < n; j = j + 1u) {
        let half_range = (upper(j) - lower(j)) / 2.0;
        let s = clamp(q[b * n + j] + delta[b * n + j], -1.0, 1.0);
        vars_pred[b * p.n_vars + j] = (s + 1.0) * half_range + lower(j);
        let t = clamp(supervision[b * n + j], -1.0, 1.0);
        vars_expert[b * p.n_vars + j] = (t + 1.0) * half_range + lower(j);
    }
}
