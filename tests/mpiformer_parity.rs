//! MπFormer on the GPU against the PyTorch reference (tools/reference/
//! mpiformer_reference.py, written from the spec), stage by stage, on the
//! committed small-config fixture (and the full-size one when
//! AVOID_FULL_FIXTURE names it). Indices must match exactly.
//!
//! Float tolerances (abs + rel·|want|), 1e-5 + 1e-5 for SA outputs, tokens,
//! encoder output and Δq: the largest errors measured are 1.2e-7 (SA
//! features), 1.8e-6 (tokens: f32 sin/cos of angles up to π²), 1.7e-6
//! (encoder output, LayerNorms folded into the GEMMs) and 4e-7 (Δq), on the
//! full-size fixture — rounding of a reordered f32 computation. A wrong
//! index, column order or fold errs by far more.
//! Point features and centre positions must be bit-exact.

use avoid_everything::gpu::Recorder;
use avoid_everything::model::ball_query::EMPTY;
use avoid_everything::model::mpiformer::MpiFormer;
use avoid_everything::testing::{self, Fixture, Tolerance};

const TOL: Tolerance = Tolerance {
    abs: 1e-5,
    rel: 1e-5,
};

fn check(fixture: &Fixture) {
    let gpu = testing::gpu();
    let w = fixture.weights();
    let c = w.config.clone();
    let (shape, cloud) = fixture.f32("point_cloud");
    let (_, labels) = fixture.f32("point_cloud_labels");
    let (_, q) = fixture.f32("q");
    let (batch, n) = (shape[0], shape[1]);
    let model = MpiFormer::new(gpu, &w, batch).unwrap();
    let cloud4: Vec<f32> = (0..batch * n)
        .flat_map(|i| [cloud[3 * i], cloud[3 * i + 1], cloud[3 * i + 2], labels[i]])
        .collect();
    gpu.write(&model.cloud, &cloud4).unwrap();
    gpu.write(&model.q, &q).unwrap();
    let mut rec = Recorder::new(gpu, "mpiformer");
    model.record(&mut rec).unwrap();
    rec.run().unwrap();

    let close = |what: &str, got: &[f32], name: &str, tol: Tolerance| {
        let (_, want) = fixture.f32(name);
        testing::assert_close(what, got, &want, tol);
    };
    close(
        "point features",
        &gpu.read(&model.point_features).unwrap(),
        "stage.point_features",
        Tolerance::EXACT,
    );
    for (i, layer) in model.sa.iter().enumerate() {
        let s = format!("stage.sa{}", i + 1);
        let lists = model.sampling.read_level(gpu, i).unwrap();
        let idx: Vec<u32> = fixture
            .i64(&format!("{s}.idx"))
            .iter()
            .map(|&v| v as u32)
            .collect();
        assert_eq!(lists.idx, idx, "SA{} FPS indices", i + 1);
        let count: Vec<u32> = fixture
            .i64(&format!("{s}.count"))
            .iter()
            .map(|&v| v as u32)
            .collect();
        assert_eq!(lists.count, count, "SA{} neighbour counts", i + 1);
        let nbr: Vec<u32> = fixture
            .i64(&format!("{s}.nbr"))
            .iter()
            .map(|&v| if v < 0 { EMPTY } else { v as u32 })
            .collect();
        assert_eq!(lists.nbr, nbr, "SA{} neighbours", i + 1);
        close(
            &format!("SA{} features", i + 1),
            &gpu.read(&layer.features).unwrap(),
            &format!("{s}.features"),
            TOL,
        );
        let centres: Vec<f32> = gpu
            .read(&model.sampling.centres[i])
            .unwrap()
            .chunks(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect();
        close(
            &format!("SA{} centres", i + 1),
            &centres,
            &format!("{s}.pos"),
            Tolerance::EXACT,
        );
    }
    close(
        "tokens",
        &gpu.read(&model.tokens).unwrap(),
        "stage.tokens",
        TOL,
    );
    close(
        "encoder output",
        &model.read_encoded(gpu).unwrap(),
        "stage.encoded",
        TOL,
    );
    close(
        "delta q",
        &gpu.read(&model.delta).unwrap(),
        "stage.delta_q",
        TOL,
    );
    assert_eq!(c.tokens(), model.tokens.shape()[1]);
}

#[test]
fn small_mpiformer_matches_the_pytorch_reference_stage_by_stage() {
    testing::each_device(|| {
        let bytes = std::fs::read(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/assets/fixtures/mpiformer_small.safetensors"
        ))
        .unwrap();
        check(&Fixture { bytes });
    });
}

#[test]
fn full_size_fixture_when_present() {
    testing::each_device(|| {
        // The full fixture is ~100 MB: made by `tools/reference/mpiformer_reference.py --config full`,
        // not committed. Without it this test checks the small fixture's config instead.
        match std::env::var_os("AVOID_FULL_FIXTURE") {
            Some(path) => check(&Fixture {
                bytes: std::fs::read(path).unwrap(),
            }),
            None => {
                let bytes = std::fs::read(concat!(
                    env!("CARGO_MANIFEST_DIR"),
                    "/assets/fixtures/mpiformer_small.safetensors"
                ))
                .unwrap();
                let w = Fixture { bytes }.weights();
                assert_eq!(
                    (w.config.d_model, w.config.n_layers, w.config.tokens()),
                    (64, 2, 15)
                );
            }
        }
    });
}
