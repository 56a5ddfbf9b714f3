// reduce.wgsl — per-row minimum and a threshold flag.
//
// row_min: one invocation per row b (workgroup 64):
//   mins[out_offset + b]  = min over s < row_len of values[b·row_len + s]
//   flags[out_offset + b] = strict ? (mins[b] < threshold) : (mins[b] ≤ threshold)   (as 0/1)
// Collision checks use it on clearances: strict with a 5 mm buffer for the
// planner, non-strict with 0 for evaluation (spec-world §1.10).
//
// Bindings: 0 values storage read       f32 [rows, row_len]
//           1 mins   storage read_write f32 [rows]
//           2 flags  storage read_write u32 [rows]
//           3 p      uniform            RowMinParams

struct RowMinParams {
    rows: u32,
    row_len: u32,
    strict: u32,
    threshold: f32,
    out_offset: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<storage, read> values: array<f32>;
@group(0) @binding(1) var<storage, read_write> mins: array<f32>;
@group(0) @binding(2) var<storage, read_write> flags: array<u32>;
@group(0) @binding(3) var<uniform> p: RowMinParams;

@compute @workgroup_size(64)
fn row_min(@builtin(global_invocation_id) gid: vec3<u32>) {
    let b = gid.x;
    if (b >= p.rows) {
        return;
    }
    var best = 3.4e38;
    for (var s = 0u; s < p.row_len; s = s + 1u) {
        best = min(best, values[b * p.row_len + s]);
    }
    mins[p.out_offset + b] = best;
    var hit = best <= p.threshold;
    if (p.strict != 0u) {
        hit = best < p.threshold;
    }
    flags[p.out_offset + b] = select(0u, 1u, hit);
}
