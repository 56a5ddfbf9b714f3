// dropout.wgsl — inverted dropout for training (the transformer's p = 0.1),
// with a mask that is a pure function of (seed, element), so the backward
// recomputes it instead of storing it, and the CPU twin reproduces it bit
// for bit. keep(i) = hash(seed, i) ≥ p·2³² (hash.wgsl).
// dropout_apply: out[i] = keep(i) ? x[i] / (1 − p) : 0 — forward (x the
//   activation) and backward (x the output's gradient) alike; with
//   `accumulate`, out[i] += that (a dropped residual branch).
// Bindings: 0 x f32 [N] · 1 out f32 [N] · 2 p DropParams

struct DropParams {
    n: u32,
    seed: u32,
    threshold: u32, // p · 2³², rounded
    accumulate: u32,
    scale: f32,     // 1 / (1 − p)
    _pad1: u32,
    _pad2: u32,
    _pad3: u32,
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<uniform> p: DropParams;

// hash(seed, i) comes from hash.wgsl (prepended by the host).

@compute @workgroup_size(256)
fn dropout_apply(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    if (i >= p.n) {
        return;
    }
    let v = select(0.0, x[i] * p.scale, hash(p.seed, i) >= p.threshold);
    if (p.accumulate != 0u) {
        out[i] = out[i] + v;
    } else {
        out[i] = v;
    }
}
