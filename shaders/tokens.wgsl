// tokens.wgsl — MπFormer's input embeddings and token assembly (spec-models §1.2.1, 1.2.3, 1.2.5).
//
// point_features: one invocation per (point i, example b): gid.x = i, gid.y = b.
//   x[b, i, :] = label_embedding[label] + (i < robot_points ? point_id[i] : 0)
//   where label = round(cloud[b, i].w) (0 robot, 1 obstacle, 2 target).
//   Bindings: 0 p Params, 1 cloud vec4 [B, N], 2 label_embedding f32 [3, F],
//             3 point_id f32 [R, F], 4 x f32 [B, N, F]
//
// point_tokens: one invocation per (element e of tokens 0 … T+1, example b):
//   t = e / d, c = e % d;
//   t < T:      tok[b, t, c] = feat[b, t, c] + (PE(pos[b, t])[c] + type0[c])
//   t = T:      tok[b, t, c] = joint_bias[c] + Σ_k q[b, k] · joint_wt[k, c] (the joint
//               token: the joint embedding, its bias holding the type embedding)
//   t = T + 1:  tok[b, t, c] = action[c] (the action token with its type embedding, summed at load)
//   PE: u = 2π((pos − lo)/(hi − lo) − 0.5); F = ⌈d/6⌉ frequencies; a = u·π / 10000^(f/F);
//   channel c: coordinate c / 2F, frequency (c % 2F) / 2, sin for even c % 2F, cos for odd.
//   Bindings: 0 p Params, 1 feat f32 [B, T, d], 2 pos vec4 [B, T], 3 q f32 [B, dof],
//             4 consts f32 [3 + dof, d] (rows type0, action, joint_bias, joint_wt[0..dof]),
//             5 bounds f32 [6] (lo xyz, hi xyz), 6 tok f32 [B, T+2, d]

struct Params {
    batch: u32,
    points: u32,     // N for point_features, T for point_tokens
    width: u32,      // F for point_features, d for point_tokens
    robot_points: u32,
    frequencies: u32,
    joints: u32,     // point_tokens: dof, the joints in the joint token
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
