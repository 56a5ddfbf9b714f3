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

/// The fixture's weights, and the training model holding its batch and upstream gradient C.
fn loaded(
    gpu: &avoid_everything::gpu::Gpu,
    f: &Fixture,
) -> (
    avoid_everything::model::weights::MpiFormerWeights,
    MpiFormerTrain,
) {
    let w = f.weights();
    let model = model_with(gpu, f, &w);
    (w, model)
}

/// A training model of weights `w` holding the fixture's batch and upstream gradient C.
fn model_with(
    gpu: &avoid_everything::gpu::Gpu,
    f: &Fixture,
    w: &avoid_everything::model::weights::MpiFormerWeights,
) -> MpiFormerTrain {
    let (shape, cloud) = f.f32("point_cloud");
    let (_, labels) = f.f32("point_cloud_labels");
    let (_, q) = f.f32("q");
    let (batch, n) = (shape[0], shape[1]);
    let model = MpiFormerTrain::new(gpu, w, batch, 0.0).unwrap();
    let cloud4: Vec<f32> = (0..batch * n)
        .flat_map(|i| [cloud[3 * i], cloud[3 * i + 1], cloud[3 * i + 2], labels[i]])
        .collect();
    gpu.write(&model.cloud, &cloud4).unwrap();
    gpu.write(&model.q, &q).unwrap();
    gpu.write(&model.ddelta, &f.f32("train.C").1).unwrap();
    model
}

#[test]
fn every_parameter_gradient_matches_pytorch() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let f = fixture();
        let (_, model) = loaded(gpu, &f);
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
    });
}

#[test]
fn two_optimiser_steps_update_the_weights_as_pytorch() {
    testing::each_device(|| {
        use avoid_everything::train::adamw::{AdamW, AdamWOptions};
        use avoid_everything::train::mpiformer::Which;
        let gpu = testing::gpu();
        let f = fixture();
        let (w, model) = loaded(gpu, &f);
        // Loading and exporting is the identity (transposes, splits and packing undone).
        assert_eq!(model.weights(gpu).unwrap(), w);
        let before = model.export(gpu, Which::Params).unwrap();
        let lr = f.f32("train.lr").1[0] as f64;
        let opts = AdamWOptions {
            min_lr: lr,
            max_lr: lr,
            warmup_steps: 0,
            ..AdamWOptions::default()
        };
        let mut opt = AdamW::group(gpu, &model.parameters(), opts).unwrap();
        for step in 1..=2 {
            model.zero_grads(gpu).unwrap();
            let mut rec = Recorder::new(gpu, "train step");
            model.record_forward(&mut rec);
            model.record_backward(&mut rec);
            opt.record_step(gpu, &mut rec);
            rec.run().unwrap();
            let after = model.export(gpu, Which::Params).unwrap();
            let (mut compared, mut total, mut worst) = (0usize, 0usize, 0.0f64);
            let mut off = Vec::new();
            for (name, w0) in &before {
                let (_, want) = f.f32(&format!("step{step}.{name}"));
                let (_, g) = f.f32(&format!("grad.{name}"));
                let got = &after[name];
                let scale = g.iter().fold(0.0f32, |m, v| m.max(v.abs()));
                for i in 0..w0.len() {
                    total += 1;
                    let (ours, theirs) = ((got[i] - w0[i]) as f64, (want[i] - w0[i]) as f64);
                    // An AdamW update moves a weight at most ~lr per step.
                    assert!(
                        ours.abs() <= 1.05 * lr * step as f64,
                        "step {step} {name}[{i}]: update {ours}"
                    );
                    // Where the gradient's sign is well determined, the updates agree.
                    if g[i].abs() > (1e-2 * scale).max(1e-6) {
                        compared += 1;
                        let e = (ours - theirs).abs() / lr;
                        worst = worst.max(e);
                        if e > 0.02 {
                            off.push(format!("{name}[{i}]: {e:.3}·lr"));
                        }
                    }
                }
            }
            assert!(
                compared * 2 > total,
                "step {step}: only {compared} of {total} updates compared"
            );
            eprintln!("step {step}: {compared} of {total} updates compared, {} off by > 2 % of lr, worst {worst:.4}·lr", off.len());
            if step == 1 {
                // One step is Adam's first: the updates agree within 2 % of lr everywhere.
                assert!(
                    off.is_empty(),
                    "step 1: {} updates off by more than 2 % of lr: {:?}",
                    off.len(),
                    &off[..off.len().min(5)]
                );
            } else {
                // The second step's gradients are at the first step's weights,
                // which differ from PyTorch's where Adam amplified rounding: a
                // gradient near its eps (1e-8) gets an update of any size up to
                // lr (an SA3 weight whose gradient is 7e-9 of a 0.1 scale moved
                // 0.26·lr apart on the host, 0.03·lr on lavapipe), enough to
                // move a max-pool's winner or a ReLU's side and with them the
                // gradients of the weights behind it. Most updates still agree
                // (2 % of them off by more than 2 % of lr on the host in
                // 2026-12-21's run, none on lavapipe; 0.1 % on lavapipe before
                // the edges were packed); the gradients themselves are checked
                // at fixed weights in `both_devices_agree_at_pytorchs_step_1_weights`.
                assert!(
                    off.len() * 100 < 3 * compared,
                    "step 2: {} of {compared} updates off by more than 2 % of lr: {:?}",
                    off.len(),
                    &off[..off.len().min(5)]
                );
                assert!(worst < 1.5, "step 2: an update off by {worst}·lr");
            }
        }
        assert_eq!(opt.steps, 2);
    });
}

/// The gradients at PyTorch's weights after its first step (where the
/// second-step comparison above is chaotic), on the WGSL device and on the
/// host: the two must agree closely, weight by weight.
#[test]
fn both_devices_agree_at_pytorchs_step_1_weights() {
    use std::collections::BTreeMap;
    use std::sync::Mutex;
    let per_device: Mutex<Vec<BTreeMap<String, Vec<f32>>>> = Mutex::new(Vec::new());
    testing::each_device(|| {
        let gpu = testing::gpu();
        let f = fixture();
        let mut w = f.weights();
        for (name, t) in w.tensors.iter_mut() {
            let key = format!("step1.{name}");
            if f.st().names().contains(&key.as_str()) {
                t.data = f.f32(&key).1;
            }
        }
        let model = model_with(gpu, &f, &w);
        model.zero_grads(gpu).unwrap();
        let mut rec = Recorder::new(gpu, "train step");
        model.record_forward(&mut rec);
        model.record_backward(&mut rec);
        rec.run().unwrap();
        per_device
            .lock()
            .unwrap()
            .push(model.gradients(gpu).unwrap());
    });
    let devices = per_device.into_inner().unwrap();
    let (wgsl, host) = (&devices[0], &devices[1]);
    let mut checked = 0;
    for (name, a) in wgsl {
        // Biases before a normalisation (and the attention keys') have a zero
        // gradient in exact arithmetic: both sides hold rounding only.
        let zero_in_exact = name.ends_with("lins.0.bias")
            || name.ends_with("lins.1.bias")
            || (name.ends_with("lins.2.bias") && !name.contains("sa3"))
            || name.contains("key.linear.bias");
        if zero_in_exact {
            continue;
        }
        let b = &host[name];
        let scale = a.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-12);
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!(
                (x - y).abs() <= 1e-4 * scale,
                "{name}[{i}]: WGSL {x}, host {y} (scale {scale})"
            );
        }
        checked += 1;
    }
    assert!(checked > 50, "{checked} gradients compared");
}
