// fps_subgroup.wgsl — FPS with the arg-max by subgroup operations: two
// barriers per iteration instead of the tree's log2 WG + 2. Follows
// fps_common.wgsl; needs the SUBGROUP feature (naga 30 takes the builtins
// without an `enable` directive).
//
// Each subgroup reduces its lanes (subgroupMax of the distance, subgroupMin
// of the indices holding it), its first lane then folds that into the
// workgroup's best by atomics on the distance's bits (non-negative floats
// order as their bits) and, after a barrier, on the index among the
// subgroups that hold the best distance. Ties go to the lowest index, as in
// the tree. The atomics are double-buffered by iteration parity, and the
// slot of the next iteration is reset between this iteration's barriers,
// when no invocation can still read it or write it yet. Nothing assumes how
// invocations are grouped into subgroups.

const NONE: u32 = 0xffffffffu;

var<workgroup> best_bits: array<atomic<u32>, 2>;
var<workgroup> best_i: array<atomic<u32>, 2>;

@compute @workgroup_size(256)
fn fps_subgroup(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(subgroup_invocation_id) lane: u32,
) {
    let b = wid.x;
    let t = lid.x;
    var n = p.n0;
    for (var level = 0u; level < p.levels; level = level + 1u) {
        let k = p.k[level];
        let src = b * n;
        let scratch = b * p.n0;
        let out = p.idx_offset[level] + b * k;
        let dst = b * k;
        if (t == 0u) {
            for (var q = 0u; q < 2u; q = q + 1u) {
                atomicStore(&best_bits[q], 0u);
                atomicStore(&best_i[q], NONE);
            }
        }
        load_sources(level, src, scratch, n, t);
        workgroupBarrier();
        var last = starts[level * p.batch + b];
        record_pick(t, level, out, dst, src, 0u, last);
        var c = work[scratch + last].xyz;
        for (var s = 1u; s < k; s = s + 1u) {
            let mine = furthest_of_share(scratch, n, t, c, NONE);
            let bv = mine.d;
            let bi = mine.i;
            let q = s & 1u;
            let top = subgroupMax(bv);
            let at = subgroupMin(select(NONE, bi, bv == top));
            if (lane == 0u && top >= 0.0) {
                atomicMax(&best_bits[q], bitcast<u32>(top));
            }
            workgroupBarrier();
            if (lane == 0u && top >= 0.0 && bitcast<u32>(top) == atomicLoad(&best_bits[q])) {
                atomicMin(&best_i[q], at);
            }
            if (t == 0u) {
                atomicStore(&best_bits[1u - q], 0u);
                atomicStore(&best_i[1u - q], NONE);
            }
            workgroupBarrier();
            last = atomicLoad(&best_i[q]);
            if (last == NONE) {
                last = 0u; // no source left to pick: the tree's choice, index 0
            }
            c = work[scratch + last].xyz;
            record_pick(t, level, out, dst, src, s, last);
        }
        // The next level's sources are this level's centres, written by invocation 0.
        storageBarrier();
        workgroupBarrier();
        n = k;
    }
}
