// adamw.wgsl — the optimiser step over one flat parameter arena (spec-models §5.1).
//
// grad_sumsq: one workgroup of 256 per slice of the gradient, partial sums of
//   g² into partial[wg] (a second pass over the partials reads them all).
//   Bindings: 0 grad f32 [N] · 1 partial f32 [G] · 2 p AdamWParams
//
// adamw_step: one invocation per parameter i, torch's AdamW after global-norm
//   clipping: norm = sqrt(Σ partial); g ← g · min(1, max_norm / (norm + 1e-6));
//   w ← w · (1 − lr·wd); m ← β₁m + (1 − β₁)g; v ← β₂v + (1 − β₂)g²;
//   w ← w − lr · (m / (1 − β₁ᵗ)) / (sqrt(v / (1 − β₂ᵗ)) + eps).
//   lr, t and the bias corrections come in the uniform (set per step).
//   Bindings: 0 partial f32 [G] · 1 grad f32 [N] · 2 w f32 [N] · 3 m f32 [N]
//             · 4 v f32 [N] · 5 p AdamWParams

struct AdamWParams {
    n: u32,
    n_partials: u32,
    _pad0: u32,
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
