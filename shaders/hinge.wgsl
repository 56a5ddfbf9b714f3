// hinge.wgsl — ROPE's correction of colliding configurations (spec-models §6.5).
//
// hinge_grad: one invocation per configuration b. Over the robot's scene
//   spheres i (centre = frames[b, frame_i] · local_i, radius r_i) and the
//   primitives of scene b: clearance c_i = min_m sdf_m(centre) − r_i; the hinge
//   loss L_b = Σ_i max(0, margin − c_i) and its gradient w.r.t. the dof arm
//   joints (at most 8, MAX_DOF) through the FK: a sphere on a link below revolute joint j moves by
//   ∂p/∂q_j = k · a_j × (p − o_j), a_j the joint's world axis (its child frame's
//   rotation applied to the local axis), o_j the child frame's origin, k the
//   drive multiplier; ∂L/∂q_j = Σ_{active i below j} −∇sdf(p_i) · ∂p_i/∂q_j.
//   out[b, 0] = L_b, out[b, 1 + j] = ∂L_b/∂q_j (rows of W = 1 + dof).
//   Bindings: 0 frames vec4 [B, F, 3] · 1 spheres vec4 [S] (local xyz, radius)
//             · 2 info vec4<u32> [S] (frame, mask of the joints above it)
//             · 3 prims Primitive [B, M] · 4 out f32 [B, W] · 5 p HingeParams
//
// hinge_update: one invocation per configuration b: one optimiser step on the
//   radians s[b] from the gradient in out[b, 1..W], then clamp to the joint
//   limits and write the FK variables. Mode 0, the released code (a fresh
//   torch Adam every iteration): Δ = −lr · g / (|g| + eps). Mode 1, Adam with
//   persistent state (rows of 2·dof + 2: m[0..dof], step count [dof],
//   v[dof + 1..2·dof + 1]; the Panda's 16) and decoupled weight decay (AdamW).
//   Bindings: 0 out f32 [B, W] · 1 s f32 [B, dof] · 2 state f32 [B, 2·dof + 2]
//             · 3 vars f32 [B, n_vars] · 4 p UpdateParams

struct HingeParams {
    batch: u32,
    n_spheres: u32,
    n_frames: u32,
    max_prims: u32,
    margin: f32,
    dof: u32,                     // arm joints, at most 8 (MAX_DOF)
    _pad1: u32,
    _pad2: u32,
    axes: array<vec4<f32>, 8>,    // local axis xyz, drive multiplier w
    children: array<vec4<u32>, 2>, // child frame of joint j at [j / 4][j % 4]
}

struct UpdateParams {
    batch: u32,
    n_vars: u32,
    mode: u32,
    dof: u32,            // arm joints, at most 8 (MAX_DOF)
    lr: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
    weight_decay: f32,
    _pad1: u32,
    _pad2: u32,
    _pad3: u32,
    lo0: vec4<f32>,
    lo1: vec4<f32>,
    hi0: vec4<f32>,
    hi1: vec4<f32>,
}
