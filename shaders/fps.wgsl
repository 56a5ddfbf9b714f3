// fps.wgsl — furthest point sampling, one workgroup per example.
//
// For example b (workgroup b): start at starts[b]; keep each point's running
// minimum squared distance to the selected set (initialised to 5e4, as the
// official kernel); k − 1 times pick the point with the largest running
// minimum. Ties go to the lowest index (the official CUDA kernel breaks ties
// by thread, its CPU kernel by lowest index; with float positions ties are
// rare). Output: indices local to the example, in selection order.
//
// Each iteration: every invocation scans points t, t+WG, … (update + local
// arg-max), then a tree reduction in workgroup memory; k − 1 iterations are
// the sequential latency floor of the encoder.
//
// Bindings: 0 pos    storage read       vec4 [B·n] (xyz, w unused), example-major
//           1 dist   storage read_write f32 [B·n] scratch
//           2 out    storage read_write u32 [B·k]
//           3 starts storage read       u32 [B]
//           4 p      uniform            FpsParams (mirrors src/model/fps.rs)

struct FpsParams {
    n: u32,
    k: u32,
    batch: u32,
    _pad: u32,
}

const WG: u32 = 256u;

@group(0) @binding(0) var<storage, read> pos: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> dist: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<u32>;
@group(0) @binding(3) var<storage, read> starts: array<u32>;
@group(0) @binding(4) var<uniform> p: FpsParams;

var<workgroup> best_val: array<f32, WG>;
var<workgroup> best_idx: array<u32, WG>;

@compute @workgroup_size(256)
fn fps(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let b = wid.x;
    let t = lid.x;
    let base = b * p.n;
    for (var i = t; i < p.n; i = i + WG) {
        dist[base + i] = 5e4;
    }
    var last = starts[b];
    if (t == 0u) {
        out[b * p.k] = last;
    }
    for (var s = 1u; s < p.k; s = s + 1u) {
        let c = pos[base + last].xyz;
        var bv = -1.0;
        var bi = 0u;
        for (var i = t; i < p.n; i = i + WG) {
            let e = pos[base + i].xyz - c;
            let d = min(dist[base + i], dot(e, e));
            dist[base + i] = d;
            if (d > bv) {
                bv = d;
                bi = i;
            }
        }
        best_val[t] = bv;
        best_idx[t] = bi;
        workgroupBarrier();
        for (var stride = WG / 2u; stride > 0u; stride = stride / 2u) {
            if (t < stride) {
                let ov = best_val[t + stride];
                let oi = best_idx[t + stride];
                let mv = best_val[t];
                if (ov > mv || (ov == mv && oi < best_idx[t])) {
                    best_val[t] = ov;
                    best_idx[t] = oi;
                }
            }
            workgroupBarrier();
        }
        last = best_idx[0];
        if (t == 0u) {
            out[b * p.k + s] = last;
        }
        workgroupBarrier();
    }
}
