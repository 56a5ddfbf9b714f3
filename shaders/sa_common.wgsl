// sa_common.wgsl — prelude of the set-abstraction edge kernels (sa_offsets,
// sa_edges_packed, sa_pool_packed.wgsl): the edge and pooling steps of a layer
// (the Linear layers between them are GEMMs), over packed edges.
//
// The ball query keeps up to S neighbours of centre i (example b) in slots
// nbr[(b·k + i)·S + s], s < count[b·k + i]. Packed, only those are rows:
// centre c of the chunk (c = local example · k + i) owns the rows
// offsets[c] .. offsets[c] + min(count, S) of h, in slot order, and
// offsets[batch·k] is the chunk's edge count E (edge_offsets writes them), so
// the GEMMs between the kernels run over E rows instead of k·S per example.
//
// edge_hidden_packed: for the edge of slot s of centre i, source j = nbr[…]:
//   h[offsets[c] + s, ch] = act(src_part[b·n + j, ch] + ((pos_j − pos_i) · W_pos)[ch]),
//   act ReLU, LeakyReLU(0.01) or none (training, before an unfolded BatchNorm;
//   W_pos may carry a scale: MπNets' 1/r). This is the first Linear (BatchNorm
//   folded at inference) applied to [x_j, pos_j − pos_i], split into a
//   per-source product over x_j (a GEMM) and the position part, done here.
// max_pool_packed: out[b·k + i, ch] = the max over the centre's rows.
//
// Binding 0 of each is the uniform Params below. The kernels run on a chunk
// of examples first .. first + batch: h and offsets hold only the chunk's
// edges, while sources, centres, neighbours, counts and outputs are indexed by
// the example's place in the whole batch (the layer's lists at nbr_offset and
// count_offset of the shared tensors).

struct Params {
    n: u32,
    k: u32,
    batch: u32,
    width: u32,
    slots: u32,
    first: u32,      // the chunk's first example (b below counts from it)
    nbr_offset: u32, // the layer's block in the neighbour tensor
    act: u32,        // edge_hidden_packed: 0 ReLU, 1 LeakyReLU(0.01), 2 none
    count_offset: u32, // the layer's block in the count tensor
    part_rows: u32,  // edge_offsets: the rows of one GEMM dispatch
    _pad0: u32,
    _pad1: u32,
}

// One uniform block for all the kernels (mirrors SaParams in src/ops/sa/mod.rs).
@group(0) @binding(0) var<uniform> p: Params;
