// gemm_rowvec.wgsl — the variant for M ≤ 4 rows (the joint token, the
// decoders, batch-1 heads): any strides, every epilogue of the family.
//
// A tile-per-invocation kernel gives such a product only N/4 invocations, a
// few workgroups for a whole GPU. Here a workgroup of RV_COLS × RV_LANES
// invocations owns RV_COLS columns and splits K across RV_LANES lanes: lane l
// sums k = l, l + RV_LANES, … for its column and all (up to four) rows, then
// the lanes are reduced in workgroup memory. Neighbouring invocations read
// neighbouring columns of B, so row-major B is read in contiguous runs.
// Grid: (⌈N/RV_COLS⌉, 1, batch).

const RV_COLS: u32 = 16u;
const RV_LANES: u32 = 16u;

@group(0) @binding(0) var<storage, read> a: array<f32>;
@group(0) @binding(1) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> c: array<f32>;

// Per lane: the four rows' partial products, and for ROW_NORM the rows'
// partial Σa and Σa² and the column's partial Σb.
var<workgroup> part_acc: array<vec4<f32>, 256>;
var<workgroup> part_sum: array<vec4<f32>, 256>;
var<workgroup> part_sq: array<vec4<f32>, 256>;
var<workgroup> part_col: array<f32, 256>;

@compute @workgroup_size(16, 16, 1)
fn gemm_rowvec(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let col = wg.x * RV_COLS + lid.x;
    let lane = lid.y;
    let slot = lane * RV_COLS + lid.x;
    let batch = wg.z;
    let rows = clamped4(0u, p.m);
    let a_base = vec4<u32>(p.a_off + batch * p.a_bs) + rows * p.a_rs;
    let safe_col = min(col, p.n - 1u);
    let b_base = p.b_off + batch * p.b_bs + safe_col * p.b_cs;

    var acc = vec4<f32>(0.0);
    var sums = vec4<f32>(0.0);
    var squares = vec4<f32>(0.0);
    var colsum = 0.0;
    for (var k = lane; k < p.k; k = k + RV_LANES) {
        let ak = a_base + vec4<u32>(k * p.a_cs);
        let av = vec4<f32>(a[ak.x], a[ak.y], a[ak.z], a[ak.w]);
        let bv = b[b_base + k * p.b_rs];
        acc = fma(av, vec4<f32>(bv), acc);
        sums = sums + av;
        squares = fma(av, av, squares);
        colsum = colsum + bv;
    }
    part_acc[slot] = acc;
    part_sum[slot] = sums;
    part_sq[slot] = squares;
    part_col[slot] = colsum;
    workgroupBarrier();
    for (var step = RV_LANES / 2u; step > 0u; step = step / 2u) {
        if (lane < step) {
            let other = slot + step * RV_COLS;
            part_acc[slot] = part_acc[slot] + part_acc[other];
            part_sum[slot] = part_sum[slot] + part_sum[other];
            part_sq[slot] = part_sq[slot] + part_sq[other];
            part_col[slot] = part_col[slot] + part_col[other];
        }
        workgroupBarrier();
    }
    if (lane != 0u || col >= p.n) {
        return;
    }
    let total = part_acc[slot];
    let s = part_sum[slot];
    let q = part_sq[slot];
    let cs = vec4<f32>(part_col[slot]);
    let bias = vec4<f32>(bias_at(col));
    let accumulate = (p.flags & ACCUMULATE) != 0u;
    for (var r = 0u; r < min(p.m, 4u); r = r + 1u) {
        // normalise() works on four columns of one row; here one column of a row.
        let v = activate(normalise(vec4<f32>(total[r]), cs, vec2<f32>(s[r], q[r])) + bias).x;
        let at = p.c_off + batch * p.c_bs + r * p.c_rs + col;
        var out = v;
        if (accumulate) {
            out = out + c[at];
        }
        c[at] = out;
    }
}
