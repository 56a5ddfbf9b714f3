// gemm_vec4.wgsl — the fast GEMM variant for row-major, 16-byte-aligned operands.
//
// Requires (checked on the host): A and B row-major (a_cs = b_cs = 1), K and N
// multiples of 4, and every offset and stride a multiple of 4, so that rows of
// A, B and C are read and written as vec4<f32>.
//
// One invocation computes a 4×8 block of C: rows 4·gid.y .. +3, columns
// 8·gid.x .. +7, batch gid.z; K is stepped by 4, so each step does 128 FMAs
// for 12 vec4 loads. No workgroup memory (it is slower on lavapipe, see
// wgpu-notes §4). Grid: (⌈N/(8·WG_X)⌉, ⌈M/(4·WG_Y)⌉, batch).

@group(0) @binding(0) var<storage, read> a: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> b: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> c: array<vec4<f32>>;

fn store4(row: u32, col4: u32, batch: u32, acc: vec4<f32>, colsum: vec4<f32>, stats: vec2<f32>) {
    if (row >= p.m || col4 * 4u >= p.n) {
        return;
    }
    var v = activate(normalise(acc, colsum, stats) + bias4(col4 * 4u));
    let index = (p.c_off + batch * p.c_bs + row * p.c_rs) / 4u + col4;
    if ((p.flags & ACCUMULATE) != 0u) {
        v = v + c[index];
    }
    c[index] = v;
}

@compute @workgroup_size(WG_X, WG_Y, 1)
fn gemm_vec4(@builtin(global_invocation_id) gid: vec3<u32>) {
    let col4 = gid.x * 2u;
    let row0 = gid.y * 4u;
    let batch = gid.z;
    let n4 = p.n / 4u;
    if (row0 >= p.m || col4 >= n4) {
        return;
    }
    let rows = clamped4(row0, p.m);
    let a_base = (vec4<u32>(p.a_off + batch * p.a_bs) + rows * p.a_rs) / 4u;
    let b_rs4 = p.b_rs / 4u;
    let b_base = (p.b_off + batch * p.b_bs) / 4u;
    let c0 = col4;
    let c1 = min(col4 + 1u, n4 - 1u);

    var acc00 = vec4<f32>(0.0);
    var acc01 = vec4<f32>(0.0);
    var acc10 = vec4<f32>(0.0);
    var acc11 = vec4<f32>(0.0);
    var acc20 = vec4<f32>(0.0);
    var acc21 = vec4<f32>(0.0);
    var acc30 = vec4<f32>(0.0);
    var acc31 = vec4<f32>(0.0);
    // Row sums and sums of squares of A, column sums of B (for ROW_NORM).
    var sums = vec4<f32>(0.0);
    var squares = vec4<f32>(0.0);
    var cs0 = vec4<f32>(0.0);
    var cs1 = vec4<f32>(0.0);
    let norm = row_norm_on();
    let ones = vec4<f32>(1.0);
    let k4 = p.k / 4u;
    for (var kk = 0u; kk < k4; kk = kk + 1u) {
        let a0 = a[a_base.x + kk];
        let a1 = a[a_base.y + kk];
        let a2 = a[a_base.z + kk];
        let a3 = a[a_base.w + kk];
        let r0 = b_base + 4u * kk * b_rs4;
        let r1 = r0 + b_rs4;
        let r2 = r1 + b_rs4;
        let r3 = r2 + b_rs4;
        let b00 = b[r0 + c0];
        let b01 = b[r0 + c1];
        let b10 = b[r1 + c0];
        let b11 = b[r1 + c1];
        let b20 = b[r2 + c0];
        let b21 = b[r2 + c1];
        let b30 = b[r3 + c0];
        let b31 = b[r3 + c1];
        acc00 = fma(vec4<f32>(a0.w), b30, fma(vec4<f32>(a0.z), b20, fma(vec4<f32>(a0.y), b10, fma(vec4<f32>(a0.x), b00, acc00))));
        acc01 = fma(vec4<f32>(a0.w), b31, fma(vec4<f32>(a0.z), b21, fma(vec4<f32>(a0.y), b11, fma(vec4<f32>(a0.x), b01, acc01))));
        acc10 = fma(vec4<f32>(a1.w), b30, fma(vec4<f32>(a1.z), b20, fma(vec4<f32>(a1.y), b10, fma(vec4<f32>(a1.x), b00, acc10))));
        acc11 = fma(vec4<f32>(a1.w), b31, fma(vec4<f32>(a1.z), b21, fma(vec4<f32>(a1.y), b11, fma(vec4<f32>(a1.x), b01, acc11))));
        acc20 = fma(vec4<f32>(a2.w), b30, fma(vec4<f32>(a2.z), b20, fma(vec4<f32>(a2.y), b10, fma(vec4<f32>(a2.x), b00, acc20))));
        acc21 = fma(vec4<f32>(a2.w), b31, fma(vec4<f32>(a2.z), b21, fma(vec4<f32>(a2.y), b11, fma(vec4<f32>(a2.x), b01, acc21))));
        acc30 = fma(vec4<f32>(a3.w), b30, fma(vec4<f32>(a3.z), b20, fma(vec4<f32>(a3.y), b10, fma(vec4<f32>(a3.x), b00, acc30))));
        acc31 = fma(vec4<f32>(a3.w), b31, fma(vec4<f32>(a3.z), b21, fma(vec4<f32>(a3.y), b11, fma(vec4<f32>(a3.x), b01, acc31))));
        if (norm) {
            sums = sums + vec4<f32>(dot(a0, ones), dot(a1, ones), dot(a2, ones), dot(a3, ones));
            squares = squares + vec4<f32>(dot(a0, a0), dot(a1, a1), dot(a2, a2), dot(a3, a3));
            cs0 = cs0 + b00 + b10 + b20 + b30;
            cs1 = cs1 + b01 + b11 + b21 + b31;
        }
    }
    let st0 = vec2<f32>(sums.x, squares.x);
    let st1 = vec2<f32>(sums.y, squares.y);
    let st2 = vec2<f32>(sums.z, squares.z);
    let st3 = vec2<f32>(sums.w, squares.w);
    store4(row0, col4, batch, acc00, cs0, st0);
    store4(row0, col4 + 1u, batch, acc01, cs1, st0);
    store4(row0 + 1u, col4, batch, acc10, cs0, st1);
    store4(row0 + 1u, col4 + 1u, batch, acc11, cs1, st1);
    store4(row0 + 2u, col4, batch, acc20, cs0, st2);
    store4(row0 + 2u, col4 + 1u, batch, acc21, cs1, st2);
    store4(row0 + 3u, col4, batch, acc30, cs0, st3);
    store4(row0 + 3u, col4 + 1u, batch, acc31, cs1, st3);
}
