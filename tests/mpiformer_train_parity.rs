//! The whole MπFormer training backward against PyTorch autograd: the
//! reference (tools/reference/mpiformer_reference.py --config tiny --train)
//! runs one training-mode forward (BatchNorm with batch statistics over the
//! real edges, dropout off) and the backward of L = Σ C ⊙ Δq̃; every
//! parameter's gradient here must match it. (The loss's own gradient to Δq̃
//! is checked in tests/train_loss.rs.)

use avoid_everything::gpu::Recorder;
use avoid_everything::testing::{self, Fixture};
use avoid_everything::train::mpiformer::MpiFormerTrain;

fn fixture() -> Fixture {
    Fixture::read(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("assets/fixtures/mpiformer_train_tiny.safetensors"),
    )
}

#[test]
fn every_parameter_gradient_matches_pytorch() {
    let gpu = testing::gpu();
    let f = fixture();
    let w = f.weights();
    let (shape, cloud) = f.f32("point_cloud");
    let (_, labels) = f.f32("point_cloud_labels");
    let (_, q) = f.f32("q");
    let (batch, n) = (shape[0], shape[1]);
    let model = MpiFormerTrain::new(gpu, &w, batch).unwrap();
    let cloud4: Vec<f32> = (0..batch * n)
        .flat_map(|i| [cloud[3 * i], cloud[3 * i + 1], cloud[3 * i + 2], labels[i]])
        .collect();
    gpu.write(&model.cloud, &cloud4).unwrap();
    gpu.write(&model.q, &q).unwrap();
    gpu.write(&model.ddelta, &f.f32("train.C").1).unwrap();
    model.zero_grads(gpu).unwrap();
    let mut rec = Recorder::new(gpu, "train step");
    model.record_forward(&mut rec);
    model.record_backward(&mut rec);
    rec.run().unwrap();

    let (_, want_delta) = f.f32("train.delta_q");
    testing::assert_close(
        "Δq̃ (training mode)",
        &gpu.read(&model.delta).unwrap(),
        &want_delta,
        testing::Tolerance::rel(1e-4),
    );
    let grads = model.gradients(gpu).unwrap();
    let names: Vec<String> = f
        .st()
        .names()
        .iter()
        .filter_map(|n| n.strip_prefix("grad.").map(String::from))
        .collect();
    assert!(names.len() > 50, "{} gradients in the fixture", names.len());
    for name in &names {
        let (_, want) = f.f32(&format!("grad.{name}"));
        let got = grads
            .get(name)
            .unwrap_or_else(|| panic!("no gradient for {name}"));
        assert_eq!(got.len(), want.len(), "{name}");
        let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-6);
        for (i, (a, b)) in got.iter().zip(&want).enumerate() {
            assert!(
                (a - b).abs() <= 2e-3 * scale + 1e-6,
                "{name}[{i}]: ours {a}, PyTorch {b} (scale {scale})"
            );
        }
    }
    // Nothing we compute is missing from the reference (the running statistics take none).
    for name in grads.keys() {
        assert!(names.contains(name), "{name} has no reference gradient");
    }
}
