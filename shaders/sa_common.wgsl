// sa_common.wgsl — prelude of the sa_edges / sa_offsets / sa_*_packed.wgsl kernels: the edge and pooling steps of a set-abstraction layer (the
// Linear layers between them are GEMMs).
//
// edge_hidden: for edge slot s of centre i (example b), with source
//   j = nbr[(b·k + i)·S + s] (an empty slot reuses slot 0, which always holds a
//   neighbour, so the max over slots equals the max over real edges):
//   h[(b·k + i)·S + s, c] = act(src_part[b·n + j, c] + ((pos_j − pos_i) · W_pos)[c]),
//   act ReLU, LeakyReLU(0.01) or none (training, before an unfolded BatchNorm;
//   W_pos may carry a scale: MπNets' 1/r)
//   This is the first Linear (BatchNorm folded) applied to [x_j, pos_j − pos_i],
//   split into a per-source product over x_j (a GEMM) and the position part, done here.
//   The layer's lists start at nbr_offset in the shared neighbour tensor.
//   vec4 over c (width % 4 = 0). grid (⌈k·S·width/4/64⌉, B); bindings
//   1 src_part vec4, 2 pos vec4 [B·n] (sources), 3 centres vec4 [B·k],
//   4 W_pos vec4 [3, width/4], 5 nbr u32, 6 h vec4.
//
// The packed forms (sa_offsets / sa_edges_packed / sa_pool_packed.wgsl) keep
// only the real edges: centre c of the chunk (c = local example · k + i) owns
// the rows offsets[c] .. offsets[c] + min(count, S) of h, in slot order, so the
// GEMMs between them run over Σ count rows instead of k·S per example.
//
// Binding 0 of each is the uniform Params below. The edge kernels run
// on a chunk of examples first .. first + batch: their h buffer holds only the
// chunk's edges, while sources, centres, neighbours and outputs are indexed by
// the example's place in the whole batch.

struct Params {
    n: u32,
    k: u32,
    batch: u32,
    width: u32,
    slots: u32,
    first: u32,      // the chunk's first example (b below counts from it)
    nbr_offset: u32, // edge_hidden: the layer's block in the neighbour tensor
    act: u32,        // edge_hidden: 0 ReLU, 1 LeakyReLU(0.01), 2 none
    count_offset: u32, // the packed kernels: the layer's block in the count tensor
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

// One uniform block for all the kernels (mirrors SaParams in src/ops/sa/mod.rs).
@group(0) @binding(0) var<uniform> p: Params;
