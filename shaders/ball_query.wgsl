// ball_query.wgsl — for every centre of every sampling level, the first
// `max_neighbours` sources within the level's radius, in one dispatch.
//
// Level l's sources are `pos` (l = 0, n0 per example) or level l − 1's centres
// (k_{l−1} per example); its centres are centres_l [B·k_l]. One invocation
// per (centre, example): gid.x runs over the levels' centres back to back
// (0 .. k0, then k1, then k2), gid.y = b. Scan the example's sources
// j = 0, 1, … in storage order and keep those with squared distance strictly
// below r_l², stopping after max_neighbours (spec-models §1.2.2: first by
// index, not nearest). Level l's lists are the block [B, k_l, max] of `nbr`
// at nbr_offset[l] (j local to the example, ascending; unused slots
// 0xffffffff), its counts the block [B, k_l] of `count` at count_offset[l].
//
// Bindings: 0 pos      storage read       vec4 [B·n0]
//           1 centres0, 2 centres1, 3 centres2  storage read vec4 [B·k_l]
//           4 nbr      storage read_write u32
//           5 count    storage read_write u32
//           6 p        uniform            BallParams (mirrors src/model/sampling.rs)

struct BallParams {
    batch: u32,
    levels: u32,
    n0: u32,
    max_neighbours: u32,
    k: vec4<u32>,
    r2: vec4<f32>,
    nbr_offset: vec4<u32>,
    count_offset: vec4<u32>,
}

@group(0) @binding(0) var<storage, read> pos: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> centres0: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> centres1: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> centres2: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> nbr: array<u32>;
@group(0) @binding(5) var<storage, read_write> count: array<u32>;
@group(0) @binding(6) var<uniform> p: BallParams;

fn source(level: u32, j: u32) -> vec3<f32> {
    switch level {
        case 0u: { return pos[j].xyz; }
        case 1u: { return centres0[j].xyz; }
        default: { return centres1[j].xyz; }
    }
}

fn centre(level: u32, i: u32) -> vec3<f32> {
    switch level {
        case 0u: { return centres0[i].xyz; }
        case 1u: { return centres1[i].xyz; }
        default: { return centres2[i].xyz; }
    }
}

@compute @workgroup_size(64)
fn ball_query(@builtin(global_invocation_id) gid: vec3<u32>) {
    let b = gid.y;
    if (b >= p.batch) {
        return;
    }
    // Which level gid.x falls in, and the sources that level reads.
    var i = gid.x;
    var level = 0u;
    var n = p.n0;
    loop {
        if (level >= p.levels) {
            return;
        }
        if (i < p.k[level]) {
            break;
        }
        i = i - p.k[level];
        n = p.k[level];
        level = level + 1u;
    }
    let k = p.k[level];
    let c = centre(level, b * k + i);
    let slot0 = p.nbr_offset[level] + (b * k + i) * p.max_neighbours;
    let r2 = p.r2[level];
    var kept = 0u;
    for (var j = 0u; j < n && kept < p.max_neighbours; j = j + 1u) {
        let e = source(level, b * n + j) - c;
        if (dot(e, e) < r2) {
            nbr[slot0 + kept] = j;
            kept = kept + 1u;
        }
    }
    count[p.count_offset[level] + b * k + i] = kept;
    for (var s = kept; s < p.max_neighbours; s = s + 1u) {
        nbr[slot0 + s] = 0xffffffffu;
    }
}
