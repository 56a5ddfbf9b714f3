// rollout.wgsl — the per-step bookkeeping of batched closed-loop rollouts
// (spec-models §6.1, §7.1), one invocation per problem b (workgroup 64).
//
// advance: the policy's output Δq̃ becomes the candidate next state
//   cand[b] = clamp(qn[b] + delta[b], −1, 1), whose radians
//   lo + (cand + 1)/2 · (hi − lo) go to the FK variables and to trajectory
//   slot status[b].steps + 1. In ROPE mode an inactive problem is left alone.
//   Bindings: 0 delta f32 [B, dof] · 1 qn f32 [B, dof] · 2 cand f32 [B, dof]
//             · 3 vars f32 [B, n_vars] · 4 traj f32 [B, T, dof] · 5 status Status [B]
//             · 6 p Params
//
// status: judges the state just checked (status[b].steps, or 0 on the initial
//   dispatch): reached ⇔ ‖p_e − p_t‖ < pos_tol and deg(arccos(clamp((tr(R_e R_tᵀ) − 1)/2)))
//   < ang_tol_deg (both strict; R_e, p_e the FK frame `target_frame`, R_t, p_t
//   the target pose); scene/self collision from the collision flags.
//   Evaluation (mode 0): the state always becomes current (qn ← cand); until
//   the first reaching state, collisions are recorded (the trajectory is cut
//   there, so that state counts and later ones do not).
//   ROPE (mode 1): an active problem that collides with the scene stops with
//   needs-correction (qn keeps the preceding state, cand the colliding one);
//   one that reaches stops; otherwise qn ← cand. A step that both reaches and
//   collides counts as a collision.
//   Bindings: 0 frames vec4 [B, n_frames, 3] · 1 targets vec4 [B, 3]
//             · 2 flags u32 [2, B] (scene, then self) · 3 cand f32 [B, dof]
//             · 4 qn f32 [B, dof] · 5 status Status [B] · 6 p Params

struct Status {
    steps: u32,          // index of the newest state in the trajectory
    first_reach: u32,    // index of the first reaching state, or NONE
    scene_hit: u32,      // 1 if a counted state collided with the scene
    self_hit: u32,       // 1 if a counted state collided with itself
    first_scene: u32,    // index of the first counted scene collision, or NONE
    running: u32,        // ROPE: still rolling out
    _pad0: u32,
    _pad1: u32,
}

struct Params {
    batch: u32,
    mode: u32,           // 0 evaluation, 1 ROPE
    initial: u32,        // status: 1 for the start state (no step taken)
    n_vars: u32,
    n_frames: u32,
    target_frame: u32,
    traj_len: u32,       // T, states per trajectory
    dof: u32,            // the arm's joints, at most 8 (MAX_DOF: lo0..hi1)
    pos_tol: f32,
    ang_tol_deg: f32,
    _pad1: u32,
    _pad2: u32,
    lo0: vec4<f32>,      // joint limits (Real): joints 0–3 and 4–7
    lo1: vec4<f32>,
    hi0: vec4<f32>,
    hi1: vec4<f32>,
}

const NONE: u32 = 0xffffffffu;

fn limit(a: vec4<f32>, b: vec4<f32>, j: u32) -> f32 {
    if (j < 4u) {
        return a[j];
    }
    return b[j - 4u];
}
