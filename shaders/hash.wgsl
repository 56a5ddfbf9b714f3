// hash.wgsl — a counter-based random u32: PCG's output permutation of one
// seeded LCG step, in u32 arithmetic (so the CPU twins reproduce it exactly).
// Shared by dropout.wgsl and surface_points.wgsl.

fn hash(seed: u32, i: u32) -> u32 {
    let state = (i ^ (seed * 0x9e3779b9u)) * 747796405u + 2891336453u;
    let word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

// Uniform in [0, 1) from the top 24 bits.
fn uniform01(seed: u32, i: u32) -> f32 {
    return f32(hash(seed, i) >> 8u) / 16777216.0;
}
