// tokens_backward.wgsl — the backward of tokens.wgsl's embeddings (parameter
// gradients are accumulated: zero them at the start of a step).
//
// point_features_backward: one invocation per (row r, channel c) of the
//   stacked gradient [3 + R, F]: r < 3 → d label_embedding[r, c] = Σ over
//   points with label r of dx[b, i, c]; r ≥ 3 → d point_id[r − 3, c] = Σ_b dx[b, r − 3, c].
//   Bindings: 0 cloud vec4 [B, N] · 1 dx f32 [B, N, F] · 2 dlabel f32 [3, F]
//             · 3 dpoint_id f32 [R, F] · 4 p TokBackParams (width = F, points = N)
//
// point_tokens_backward: one invocation per (row r, channel c) of d consts
//   [3 + dof, d] (rows type0, action, joint_bias, joint_wt[0..dof], as tokens.wgsl):
//   type0 Σ_{b, t < T} dtok[b, t, c]; action Σ_b dtok[b, T + 1, c];
//   joint_bias Σ_b dtok[b, T, c]; joint_wt[k] Σ_b q[b, k]·dtok[b, T, c].
//   (The point tokens' own gradient is dtok[b, t < T], read in place.)
//   Bindings: 0 dtok f32 [B, T + 2, d] · 1 q f32 [B, dof] · 2 dconsts f32 [3 + dof, d]
//             · 3 p TokBackParams (width = d, points = T, joints = dof)

struct TokBackParams {
    batch: u32,
    points: u32,
    width: u32,
    robot_points: u32,
    joints: u32,      // point_tokens_backward: dof (point_features_backward: 0)
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}
