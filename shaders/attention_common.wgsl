// attention_common.wgsl — what attention.wgsl and attention_backward.wgsl
// share: the parameters (mirrors AttnParams in src/ops/attention/mod.rs) and
// the dropout factor of a probability, which reads the kernel's uniform `p`
// (hash.wgsl is prepended before this file).

struct AttnParams {
    batch: u32,
    tokens: u32,
    heads: u32,
    head_dim: u32,
    q_begin: u32,
    scale: f32,
    dropout_seed: u32,
    dropout_threshold: u32, // p · 2³²; 0 = off
}

// The kept probability's factor for score (i, j) of head h of example b.
fn dropout_factor(b: u32, h: u32, i: u32, j: u32) -> f32 {
    if (p.dropout_threshold == 0u) {
        return 1.0;
    }
    let e = ((b * p.heads + h) * p.tokens + i) * p.tokens + j;
    let rate = f32(p.dropout_threshold) * 2.3283064e-10;
    return select(0.0, 1.0 / (1.0 - rate), hash(p.dropout_seed, e) >= p.dropout_threshold);
}
