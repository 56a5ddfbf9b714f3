// train_loss.wgsl — the pretraining losses and their gradient (spec-models §4).
//
// train_loss_prepare: one invocation per example b: the predicted next state
//   ŝ = clamp(q̃ + Δq̃, −1, 1) and the supervision s̃ (clamped), both
//   unnormalised to radians into the FK variables of two FK passes.
//   Bindings: 0 q f32 [B, dof] · 1 delta f32 [B, dof] · 2 supervision f32 [B, dof]
//             · 3 vars_pred f32 [B, n_vars] · 4 vars_expert f32 [B, n_vars] · 5 p
//
// train_loss_grad: one workgroup of 64 per example b, the loss points split
//   over its threads. Point i on frame f: x̂ = F̂_f·p_i (predicted), x = F_f·p_i
//   (expert), d = x̂ − x. Point match: Σ d² + |d| over coordinates; collision:
//   max(0, margin − D(x̂)), D the scene SDF (min over primitives). The batch
//   means divide by B·P·3 and B·P: the gradient w.r.t. x̂ is
//   w_pm·(2d + sgn d) − w_col·∇D·[margin > D] with w_pm = weight/(B·P·3),
//   w_col = weight/(B·P); through the FK Jacobian to the radians of joint j
//   (k·a_j × (x̂ − o_j) for the joints above the point), through the
//   unnormalisation ((hi − lo)/2) and the clamp (zero outside [−1, 1], as
//   released; with straight_through ≠ 0 the clamp passes the gradient as if
//   it were the identity) to Δq̃.
//   terms[b] = (Σ point match, Σ collision) (raw sums), grad[b, j] = ∂L/∂Δq̃_bj.
//   Bindings: 0 frames_pred vec4 [B, F, 3] · 1 frames_expert vec4 [B, F, 3]
//             · 2 points vec4 [P] (local xyz) · 3 info vec4<u32> [P] (frame,
//             joint mask) · 4 prims Primitive [B, M] · 5 q f32 [B, dof]
//             · 6 delta f32 [B, dof] · 7 terms f32 [B, 2] · 8 grad f32 [B, dof] · 9 p
//   (dof ≤ 8, MAX_DOF: the arrays of LossParams and the reduction's slots.)

struct LossParams {
    batch: u32,
    n_points: u32,
    n_frames: u32,
    max_prims: u32,
    n_vars: u32,
    margin: f32,
    w_pm: f32,
    w_col: f32,
    straight_through: u32,
    dof: u32,                      // arm joints, at most 8 (MAX_DOF)
    _pad1: u32,
    _pad2: u32,
    lo: array<vec4<f32>, 2>,
    hi: array<vec4<f32>, 2>,
    axes: array<vec4<f32>, 8>,     // local axis xyz, drive multiplier w
    children: array<vec4<u32>, 2>, // child frame of joint j at [j / 4][j % 4]
}

fn lower(j: u32) -> f32 {
    return p.lo[j / 4u][j % 4u];
}

fn upper(j: u32) -> f32 {
    return p.hi[j / 4u][j % 4u];
}
