// sa_offsets.wgsl — edge_offsets (see sa_common.wgsl): where each centre's
// packed edges start in the chunk's edge buffer.
//
// offsets[c] = Σ_{c' < c} min(count[c'], S) over the chunk's centres
// c = 0 .. batch·k (the counts of examples first .. first + batch, at
// count_offset + first·k), offsets[batch·k] = the chunk's edge count E, then
// E cut into GEMM dispatches of part_rows rows: offsets[batch·k + 1 + j] =
// clamp(E − j·part_rows, 0, part_rows) for the ⌈batch·k·S / part_rows⌉ parts
// (the row count each part of a per-edge GEMM reads). One workgroup: each
// lane sums a run of centres, a scan over the lanes, each lane writes its run.
// Bindings 1 count u32, 2 offsets u32 [batch·k + 1 + parts]; grid (1, 1, 1).

@group(0) @binding(1) var<storage, read> count: array<u32>;
@group(0) @binding(2) var<storage, read_write> offsets: array<u32>;

const LANES: u32 = 256u;
var<workgroup> partial: array<u32, 256>;

@compute @workgroup_size(256)
fn edge_offsets(@builtin(local_invocation_id) lid: vec3<u32>) {
    let t = lid.x;
    let total = p.batch * p.k;
    let base = p.count_offset + p.first * p.k;
    let per = (total + LANES - 1u) / LANES;
    let start = min(t * per, total);
    let end = min(start + per, total);
    var sum = 0u;
    for (var c = start; c < end; c = c + 1u) {
        sum = sum + min(count[base + c], p.slots);
    }
    partial[t] = sum;
    workgroupBarrier();
    // Inclusive scan over the lanes (Hillis–Steele).
    for (var off = 1u; off < LANES; off = off * 2u) {
        var v = 0u;
        if (t >= off) {
            v = partial[t - off];
        }
        workgroupBarrier();
        partial[t] = partial[t] + v;
        workgroupBarrier();
    }
    var run = 0u;
    if (t > 0u) {
        run = partial[t - 1u];
    }
    for (var c = start; c < end; c = c + 1u) {
        offsets[c] = run;
        run = run + min(count[base + c], p.slots);
    }
    if (t == LANES - 1u) {
        let edges = partial[t];
        offsets[total] = edges;
        let parts = (total * p.slots + p.part_rows - 1u) / p.part_rows;
        for (var j = 0u; j < parts; j = j + 1u) {
            let before = j * p.part_rows;
            offsets[total + 1u + j] = min(edges - min(edges, before), p.part_rows);
        }
    }
}
