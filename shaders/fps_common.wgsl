// fps_common.wgsl — furthest point sampling down a hierarchy of up to three
// levels, one workgroup per example: what both variants share. fps.wgsl
// reduces each iteration's arg-max by a tree in workgroup memory (any
// adapter); fps_subgroup.wgsl by subgroup operations (adapters with SUBGROUP).
//
// Level 0 samples k0 of the example's n0 points `pos`; level l > 0 samples k_l
// of level l − 1's centres. Each level writes its indices (local to its
// sources, in selection order) and its centres' positions, which the next
// level reads: the whole sampling hierarchy of the encoder is one dispatch,
// since it depends on positions only.
//
// One level: start at starts[l·B + b]; keep each source's running minimum
// squared distance to the selected set (initialised to init_dist: 5e4 as
// torch_cluster, 1e10 as pointnet2_ops); k − 1 times pick the source with the
// largest running minimum, never one with ‖p‖² ≤ skip_r2 (pointnet2_ops skips
// points within √1e-3 of the origin; −1 turns it off). Ties
// go to the lowest index (the official CUDA kernel breaks ties by thread, its
// CPU kernel by lowest index; with float positions ties are rare).
//
// Each iteration: every invocation scans sources t, t+WG, … (update + local
// arg-max), then the workgroup's arg-max; the Σ(k_l − 1) iterations are the
// sequential latency floor of the encoder, so the reduction's barriers count.
//
// Bindings: 0 pos     storage read       vec4 [B·n0] (xyz; w unused), example-major
//           1 work    storage read_write vec4 [B·n0] scratch: the level's sources
//                     (xyz) and their running minimum distance (w)
//           2 idx     storage read_write u32: level l is the block [B, k_l] at idx_offset[l]
//           3 starts  storage read       u32 [levels·B]
//           4 centres0, 5 centres1, 6 centres2  storage read_write vec4 [B·k_l]
//             (unused levels get a dummy buffer)
//           7 p       uniform            FpsParams (mirrors src/model/sampling.rs)

struct FpsParams {
    batch: u32,
    levels: u32,
    n0: u32,
    _pad: u32,
    k: vec4<u32>,
    idx_offset: vec4<u32>,
    init_dist: f32,      // running distances start here (torch_cluster 5e4, pointnet2_ops 1e10)
    skip_r2: f32,        // sources with ‖p‖² ≤ skip_r2 are never picked (pointnet2_ops: 1e-3; else −1)
    _pad1: u32,
    _pad2: u32,
}

const WG: u32 = 256u;

@group(0) @binding(0) var<storage, read> pos: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> work: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> idx: array<u32>;
@group(0) @binding(3) var<storage, read> starts: array<u32>;
@group(0) @binding(4) var<storage, read_write> centres0: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read_write> centres1: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> centres2: array<vec4<f32>>;
@group(0) @binding(7) var<uniform> p: FpsParams;

// Source i of `level` (global index: example-major).
fn source(level: u32, i: u32) -> vec4<f32> {
    switch level {
        case 0u: { return pos[i]; }
        case 1u: { return centres0[i]; }
        default: { return centres1[i]; }
    }
}

fn write_centre(level: u32, i: u32, v: vec4<f32>) {
    switch level {
        case 0u: { centres0[i] = v; }
        case 1u: { centres1[i] = v; }
        default: { centres2[i] = v; }
    }
}

// Copies level `level`'s n sources (example block `src`) into the example's
// scratch next to their running distances, so the hot loop reads one buffer
// without branching on the level. Invocation t copies t, t + WG, …
fn load_sources(level: u32, src: u32, scratch: u32, n: u32, t: u32) {
    for (var i = t; i < n; i = i + WG) {
        work[scratch + i] = vec4<f32>(source(level, src + i).xyz, p.init_dist);
    }
}

struct Candidate {
    d: f32,
    i: u32,
}

// Invocation t's share of one iteration: the running distances of sources
// t, t + WG, … updated to the newest centre c, and the furthest of them
// (ties to the lowest index; d = −1 and i = `none` when every one is skipped).
fn furthest_of_share(scratch: u32, n: u32, t: u32, c: vec3<f32>, none: u32) -> Candidate {
    var best = Candidate(-1.0, none);
    for (var i = t; i < n; i = i + WG) {
        let w = work[scratch + i];
        if (dot(w.xyz, w.xyz) <= p.skip_r2) {
            continue;
        }
        let e = w.xyz - c;
        let d = min(w.w, dot(e, e));
        work[scratch + i].w = d;
        if (d > best.d) {
            best = Candidate(d, i);
        }
    }
    return best;
}

// Invocation 0 records pick s of the level: its index (local to the level's
// sources) and its centre.
fn record_pick(t: u32, level: u32, out: u32, dst: u32, src: u32, s: u32, pick: u32) {
    if (t == 0u) {
        idx[out + s] = pick;
        write_centre(level, dst + s, source(level, src + pick));
    }
}
