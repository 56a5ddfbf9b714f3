// sa_packed_rows.wgsl — prelude of the packed training kernels
// (sa_pool_train.wgsl, sa_edges_backward.wgsl): which centre a packed edge
// row belongs to. The including file binds `offsets` [R + 1] (edge_offsets'
// output): centre r owns rows offsets[r] .. offsets[r + 1], in slot order.

// The largest r < rows with offsets[r] ≤ e (e < offsets[rows]): the centre
// of row e (a centre without edges shares its start with the next one).
fn centre_of(e: u32, rows: u32) -> u32 {
    var lo = 0u;
    var hi = rows;
    loop {
        if (hi - lo <= 1u) {
            break;
        }
        let mid = (lo + hi) / 2u;
        if (offsets[mid] <= e) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    return lo;
}
