//! The set-abstraction layer's packed edge kernels (edge_offsets, edge_hidden_packed,
//! max_pool_packed) against their CPU twins, on a chunk that does not start at the
//! first example, with untouched-row sentinels, empty centres and clamped counts.

use avoid_everything::gpu::gemm::Activation;
use avoid_everything::gpu::{Dispatch, Recorder};
use avoid_everything::model::ball_query::EMPTY;
use avoid_everything::ops::sa::{packed, EdgeChunk};
use avoid_everything::testing::{self, Tolerance};
use rand::Rng;

fn run(d: &Dispatch) {
    let gpu = testing::gpu();
    let mut rec = Recorder::new(gpu, "sa kernel");
    rec.dispatch(d);
    rec.run().unwrap();
}

#[test]
fn packed_edge_kernels_match_their_twins() {
    // edge_offsets, edge_hidden_packed and max_pool_packed on a chunk that
    // starts at the second example, counts from 0 to past the slots (clamped),
    // and a chunk of 2 200 centres (more than the offsets kernel's 256 lanes).
    testing::each_device(|| {
        let gpu = testing::gpu();
        let mut rng = testing::rng(123);
        const UNTOUCHED: f32 = -7777.0;
        for (batch, n, k, slots, width) in [(4, 29, 9, 8, 12), (3, 40, 1100, 4, 4)] {
            let chunk = EdgeChunk {
                n,
                k,
                slots,
                first: 1,
                examples: 2,
                nbr_offset: 5,
            };
            let count_offset = 3;
            let src_part = testing::uniform(&mut rng, batch * n * width, -1.0, 1.0);
            let pos = testing::uniform(&mut rng, batch * n * 4, -0.5, 0.5);
            let centres = testing::uniform(&mut rng, batch * k * 4, -0.5, 0.5);
            let w_pos = testing::uniform(&mut rng, 3 * width, -1.0, 1.0);
            let mut nbr = vec![7u32; chunk.nbr_offset];
            nbr.extend(vec![EMPTY; batch * k * slots]);
            let mut count = vec![99u32; count_offset];
            for c in 0..batch * k {
                let kept = match c % 5 {
                    0 => 0,
                    1 => slots as u32 + 3,
                    _ => rng.random_range(1..=slots as u32),
                };
                count.push(kept);
                for s in 0..(kept as usize).min(slots) {
                    nbr[chunk.nbr_offset + c * slots + s] = rng.random_range(0..n as u32);
                }
            }
            let t = |name: &str, v: &[f32]| gpu.tensor(name, &[v.len()], v).unwrap();
            let u = |name: &str, v: &[u32]| gpu.tensor(name, &[v.len()], v).unwrap();
            let (gsrc, gpos, gcen, gw) = (
                t("src", &src_part),
                t("pos", &pos),
                t("centres", &centres),
                t("w_pos", &w_pos),
            );
            let (gnbr, gcount) = (u("nbr", &nbr), u("count", &count));
            let counts = packed::Counts {
                count: &gcount,
                offset: count_offset,
            };
            let centres_here = chunk.examples * k;
            // GEMM dispatches of 7 rows: E cut into many parts, the last ones empty.
            let layout = packed::OffsetsLayout::new(chunk, 7);
            let offsets = u("offsets", &vec![u32::MAX; layout.len()]);
            run(&packed::edge_offsets(gpu, counts, chunk, layout, &offsets).unwrap());
            let want_offsets = packed::cpu::edge_offsets(&count, count_offset, chunk, layout);
            assert_eq!(gpu.read(&offsets).unwrap(), want_offsets, "edge_offsets");
            let edges = want_offsets[layout.edges_at()] as usize;
            let parts = &want_offsets[layout.parts_at()..];
            assert_eq!(parts.iter().map(|&r| r as usize).sum::<usize>(), edges);
            assert_eq!(
                *parts.last().unwrap(),
                0,
                "{layout:?}: the last parts are past E"
            );

            let inputs = packed::EdgeInputs {
                src_part: &gsrc,
                pos: &gpos,
                centres: &gcen,
                w_pos: &gw,
                nbr: &gnbr,
            };
            let h = gpu
                .filled("h", &[centres_here * slots * width], UNTOUCHED)
                .unwrap();
            for act in [Activation::LeakyRelu, Activation::Relu, Activation::None] {
                run(
                    &packed::edge_hidden_packed(gpu, &inputs, counts, &offsets, chunk, act, &h)
                        .unwrap(),
                );
                let mut want = packed::cpu::edge_hidden_packed(
                    &src_part,
                    &pos,
                    &centres,
                    &w_pos,
                    &nbr,
                    &count,
                    count_offset,
                    chunk,
                    act,
                );
                assert_eq!(want.len(), edges * width);
                // The rows past the chunk's edges are not written.
                want.resize(centres_here * slots * width, UNTOUCHED);
                testing::assert_close(
                    &format!("edge_hidden_packed {act:?} (k {k})"),
                    &gpu.read(&h).unwrap(),
                    &want,
                    Tolerance::abs(1e-6),
                );
            }
            let got_h = gpu.read(&h).unwrap();

            let out = gpu.filled("pooled", &[batch * k * width], 5.0f32).unwrap();
            run(&packed::max_pool_packed(gpu, &h, counts, &offsets, chunk, width, &out).unwrap());
            let mut want = vec![5.0f32; batch * k * width];
            let rows = chunk.first * k * width..(chunk.first + chunk.examples) * k * width;
            want[rows].copy_from_slice(&packed::cpu::max_pool_packed(
                &got_h,
                &count,
                count_offset,
                chunk,
                width,
            ));
            testing::assert_close(
                &format!("max_pool_packed (k {k})"),
                &gpu.read(&out).unwrap(),
                &want,
                Tolerance::EXACT,
            );

            // Buffers that do not fit are refused.
            let short = u("short", &[0; 4]);
            let few = packed::Counts {
                count: &short,
                offset: 0,
            };
            assert!(packed::edge_offsets(gpu, few, chunk, layout, &offsets).is_err());
            assert!(packed::edge_offsets(gpu, counts, chunk, layout, &short).is_err());
            assert!(
                packed::max_pool_packed(gpu, &h, counts, &offsets, chunk, width + 2, &out).is_err()
            );
            assert!(packed::edge_hidden_packed(
                gpu,
                &inputs,
                counts,
                &offsets,
                EdgeChunk {
                    examples: 4,
                    ..chunk
                },
                Activation::Relu,
                &h
            )
            .is_err());
        }
    });
}
