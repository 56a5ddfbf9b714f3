// ball_query.wgsl — the first `max_neighbours` sources within a radius of each centre.
//
// One invocation per centre i of example b (gid.x = i, gid.y = b): scan the
// example's sources j = 0, 1, … in storage order and keep those with squared
// distance strictly below r², stopping after max_neighbours (spec-models
// §1.2.2: first by index, not nearest). The centre is source idx[i].
//   nbr[(b·k + i)·max + c] = j (local to the example, ascending), count[b·k + i] = kept;
//   unused slots are set to 0xffffffff.
//
// Bindings: 0 pos    storage read       vec4 [B·n] sources (xyz)
//           1 idx    storage read       u32 [B·k] centre indices (local, from fps)
//           2 nbr    storage read_write u32 [B·k·max]
//           3 count  storage read_write u32 [B·k]
//           4 p      uniform            BallParams (mirrors src/model/ball_query.rs)

struct BallParams {
    n: u32,
    k: u32,
    batch: u32,
    max_neighbours: u32,
    r2: f32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<storage, read> pos: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> idx: array<u32>;
@group(0) @binding(2) var<storage, read_write> nbr: array<u32>;
@group(0) @binding(3) var<storage, read_write> count: array<u32>;
@group(0) @binding(4) var<uniform> p: BallParams;

@compute @workgroup_size(64)
fn ball_query(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    let b = gid.y;
    if (i >= p.k || b >= p.batch) {
        return;
    }
    let base = b * p.n;
    let c = pos[base + idx[b * p.k + i]].xyz;
    let slot0 = (b * p.k + i) * p.max_neighbours;
    var kept = 0u;
    for (var j = 0u; j < p.n && kept < p.max_neighbours; j = j + 1u) {
        let e = pos[base + j].xyz - c;
        if (dot(e, e) < p.r2) {
            nbr[slot0 + kept] = j;
            kept = kept + 1u;
        }
    }
    count[b * p.k + i] = kept;
    for (var s = kept; s < p.max_neighbours; s = s + 1u) {
        nbr[slot0 + s] = 0xffffffffu;
    }
}
