// adamw.wgsl — the optimiser step over a group of parameter tensors (spec-models §5.1).
//
// grad_sumsq: per tensor, 64 workgroups of 256 striding over its gradient:
//   partial sums of g² into partial[partial_offset + wg].
//   Bindings: 0 grad f32 [N] · 1 partial f32 [G + 1] · 2 p AdamWParams
// grad_norm_finish: one workgroup: the global norm over all G partials, and
//   the clipping factor min(1, max_norm / (norm + 1e-6)) (1 without clipping)
//   into partial[G], as torch's clip_grad_norm_.
//   Bindings: 0 partial f32 [G + 1] · 1 p AdamWParams (n_partials = G)
// adamw_step: per tensor, one invocation per parameter i, torch's AdamW on
//   the clipped gradient g·partial[G]: w ← w · (1 − lr·wd);
//   m ← β₁m + (1 − β₁)g; v ← β₂v + (1 − β₂)g²;
//   w ← w − lr · (m / (1 − β₁ᵗ)) / (sqrt(v / (1 − β₂ᵗ)) + eps).
//   lr, t and the bias corrections come in the uniform (set per step).
//   Bindings: 0 partial f32 [G + 1] · 1 grad f32 [N] · 2 w f32 [N] · 3 m f32 [N]
//             · 4 v f32 [N] · 5 p AdamWParams

struct AdamWParams {
    n: u32,
    n_partials: u32,     // G: all tensors' partial sums
    partial_offset: u32, // this tensor's first partial
    _pad1: u32,
    lr: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
    weight_decay: f32,
    max_norm: f32,      // ≤ 0: no clipping
    correction1: f32,   // 1 − β₁ᵗ
    correction2: f32,   // 1 − β₂ᵗ
}
