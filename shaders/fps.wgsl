// fps.wgsl — FPS with the arg-max by a tree reduction in workgroup memory
// (log2 WG + 2 barriers per iteration). Follows fps_common.wgsl.

var<workgroup> best_val: array<f32, WG>;
var<workgroup> best_idx: array<u32, WG>;

@compute @workgroup_size(256)
fn fps(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let b = wid.x;
    let t = lid.x;
    var n = p.n0;
    for (var level = 0u; level < p.levels; level = level + 1u) {
        let k = p.k[level];
        let src = b * n;
        // Each example's scratch is its own n0 slots on every level (workgroups
        // run levels out of step with each other).
        let scratch = b * p.n0;
        let out = p.idx_offset[level] + b * k;
        let dst = b * k;
        load_sources(level, src, scratch, n, t);
        workgroupBarrier();
        var last = starts[level * p.batch + b];
        record_pick(t, level, out, dst, src, 0u, last);
        var c = work[scratch + last].xyz;
        for (var s = 1u; s < k; s = s + 1u) {
            let mine = furthest_of_share(scratch, n, t, c, 0u);
            let bv = mine.d;
            let bi = mine.i;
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
            c = work[scratch + last].xyz;
            record_pick(t, level, out, dst, src, s, last);
            workgroupBarrier();
        }
        // The next level's sources are this level's centres, written by invocation 0.
        storageBarrier();
        n = k;
    }
}
