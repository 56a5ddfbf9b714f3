// gemm_strided.wgsl — the general GEMM variant (any shape, any strides).
//
// One invocation computes a 4×4 block of C: rows 4·gid.y .. +3, columns
// 4·gid.x .. +3, batch gid.z. Scalar loads; register blocking gives 16 FMAs
// per 8 loads. Grid: (⌈N/(4·WG_X)⌉, ⌈M/(4·WG_Y)⌉, batch).

@group(0) @binding(0) var<storage, read> a: array<f32>;
@group(0) @binding(1) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> c: array<f32>;

fn store_row(row: u32, col0: u32, batch: u32, acc: vec4<f32>, colsum: vec4<f32>, stats: vec2<f32>) {
    if (row >= p.m) {
        return;
    }
    let v = activate(normalise(acc, colsum, stats) + bias4(col0));
    let base = p.c_off + batch * p.c_bs + row * p.c_rs + col0;
    let accumulate = (p.flags & ACCUMULATE) != 0u;
    for (var j = 0u; j < 4u; j = j + 1u) {
        if (col0 + j < p.n) {
            var out = v[j];
            if (accumulate) {
                out = out + c[base + j];
            }
            c[base + j] = out;
        }
    }
}

@compute @workgroup_size(WG_X, WG_Y, 1)
fn gemm_strided(@builtin(global_invocation_id) gid: vec3<u32>) {
    let col0 = gid.x * 4u;
    let row0 = gid.y * 4u;
    let batch = gid.z;
    if (row0 >= p.m || col0 >= p.n) {
        return;
    }
    let rows = clamped4(row0, p.m);
    let cols = clamped4(col0, p.n);
    let a_base = vec4<u32>(p.a_off + batch * p.a_bs) + rows * p.a_rs;
    let b_base = vec4<u32>(p.b_off + batch * p.b_bs) + cols * p.b_cs;

    var acc0 = vec4<f32>(0.0);
    var acc1 = vec4<f32>(0.0);
    var acc2 = vec4<f32>(0.0);
    var acc3 = vec4<f32>(0.0);
    // Row sums and sums of squares of A, column sums of B (for ROW_NORM).
    var sums = vec4<f32>(0.0);
    var squares = vec4<f32>(0.0);
    var colsum = vec4<f32>(0.0);
    let norm = row_norm_on();
    for (var k = 0u; k < p.k; k = k + 1u) {
        let ak = a_base + vec4<u32>(k * p.a_cs);
        let bk = b_base + vec4<u32>(k * p.b_rs);
        let bv = vec4<f32>(b[bk.x], b[bk.y], b[bk.z], b[bk.w]);
        let av = vec4<f32>(a[ak.x], a[ak.y], a[ak.z], a[ak.w]);
        acc0 = fma(vec4<f32>(av.x), bv, acc0);
        acc1 = fma(vec4<f32>(av.y), bv, acc1);
        acc2 = fma(vec4<f32>(av.z), bv, acc2);
        acc3 = fma(vec4<f32>(av.w), bv, acc3);
        if (norm) {
            sums = sums + av;
            squares = fma(av, av, squares);
            colsum = colsum + bv;
        }
    }
    store_row(row0, col0, batch, acc0, colsum, vec2<f32>(sums.x, squares.x));
    store_row(row0 + 1u, col0, batch, acc1, colsum, vec2<f32>(sums.y, squares.y));
    store_row(row0 + 2u, col0, batch, acc2, colsum, vec2<f32>(sums.z, squares.z));
    store_row(row0 + 3u, col0, batch, acc3, colsum, vec2<f32>(sums.w, squares.w));
}
