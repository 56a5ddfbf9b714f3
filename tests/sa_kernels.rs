//! The set-abstraction layer's own kernels (edge_hidden, max_pool) against their CPU twins, on a chunk that does not start at the
//! first example, with poisoned outputs and empty neighbour slots.

use avoid_everything::gpu::gemm::Activation;
use avoid_everything::gpu::{Dispatch, Recorder};
use avoid_everything::model::ball_query::EMPTY;
use avoid_everything::ops::sa::{self, cpu, EdgeChunk};
use avoid_everything::testing::{self, Tolerance};
use rand::Rng;

fn run(d: &Dispatch) {
    let gpu = testing::gpu();
    let mut rec = Recorder::new(gpu, "sa kernel");
    rec.dispatch(d);
    rec.run().unwrap();
}

#[test]
fn edge_hidden_and_max_pool_match_on_an_offset_chunk() {
    testing::each_device(|| {
        // f32 products of three terms against f64: 1e-6 abs on unit-scale values.
        let gpu = testing::gpu();
        let mut rng = testing::rng(122);
        let (batch, n, k, slots, width) = (4, 29, 9, 8, 12);
        let chunk = EdgeChunk {
            n,
            k,
            slots,
            first: 1,
            examples: 2,
            nbr_offset: 5,
        };
        let src_part = testing::uniform(&mut rng, batch * n * width, -1.0, 1.0);
        let pos = testing::uniform(&mut rng, batch * n * 4, -0.5, 0.5);
        let centres = testing::uniform(&mut rng, batch * k * 4, -0.5, 0.5);
        let w_pos = testing::uniform(&mut rng, 3 * width, -1.0, 1.0);
        // Each centre keeps 1..=slots neighbours, the rest of its slots empty; the
        // lists start at nbr_offset (garbage before it).
        let mut nbr = vec![7u32; chunk.nbr_offset];
        nbr.extend(vec![EMPTY; batch * k * slots]);
        for c in 0..batch * k {
            for s in 0..rng.random_range(1..=slots) {
                nbr[chunk.nbr_offset + c * slots + s] = rng.random_range(0..n as u32);
            }
        }
        let t = |name: &str, v: &[f32]| gpu.tensor(name, &[v.len()], v).unwrap();
        let (gsrc, gpos, gcen, gw) = (
            t("src", &src_part),
            t("pos", &pos),
            t("centres", &centres),
            t("w_pos", &w_pos),
        );
        let gnbr = gpu.tensor("nbr", &[nbr.len()], &nbr).unwrap();
        let h = testing::poisoned(gpu, "h", &[chunk.examples * k * slots * width]);
        for act in [Activation::LeakyRelu, Activation::Relu, Activation::None] {
            run(&sa::edge_hidden(gpu, &gsrc, &gpos, &gcen, &gw, &gnbr, chunk, act, &h).unwrap());
            let want_h = cpu::edge_hidden(&src_part, &pos, &centres, &w_pos, &nbr, chunk, act);
            let got_h = gpu.read(&h).unwrap();
            testing::assert_close(
                &format!("edge_hidden {act:?}"),
                &got_h,
                &want_h,
                Tolerance::abs(1e-6),
            );
        }
        let got_h = gpu.read(&h).unwrap();

        // Pool the chunk into rows first.. of a whole-batch output; other rows untouched.
        let out = gpu.filled("pooled", &[batch * k * width], 5.0f32).unwrap();
        run(&sa::max_pool(gpu, &h, chunk, width, &out).unwrap());
        let got = gpu.read(&out).unwrap();
        let mut want = vec![5.0f32; batch * k * width];
        let rows = chunk.first * k * width..(chunk.first + chunk.examples) * k * width;
        want[rows].copy_from_slice(&cpu::max_pool(&got_h, chunk, width));
        testing::assert_close("max_pool", &got, &want, Tolerance::EXACT);

        // Shapes that do not fit are refused.
        assert!(sa::max_pool(gpu, &h, chunk, 10, &out).is_err());
        assert!(sa::edge_hidden(
            gpu,
            &gsrc,
            &gpos,
            &gcen,
            &gw,
            &gnbr,
            EdgeChunk {
                examples: 4,
                ..chunk
            },
            Activation::Relu,
            &h
        )
        .is_err());
    });
}
