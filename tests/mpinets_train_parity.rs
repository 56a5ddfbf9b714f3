//! The whole MπNets training backward against PyTorch autograd, and two
//! steps of its optimiser (clip at 1.0, Adam without weight decay): the
//! reference (tools/reference/mpinets_reference.py --config small --train)
//! exports the gradients of L = Σ C ⊙ Δq̃ and the weights after each step.

use avoid_everything::gpu::{Gpu, Recorder};
use avoid_everything::model::mpinets::MpiNetsWeights;
use avoid_everything::testing::{self, Fixture};
use avoid_everything::train::adamw::{AdamW, AdamWOptions};
use avoid_everything::train::mpinets::{MpiNetsTrain, Which};

fn fixture() -> Fixture {
    Fixture::read(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("assets/fixtures/mpinets_train_small.safetensors"),
    )
}

fn loaded(gpu: &Gpu, f: &Fixture) -> (MpiNetsWeights, MpiNetsTrain) {
    let w = f.mpinets_weights();
    let (shape, xyz) = f.f32("xyz");
    let model = MpiNetsTrain::new(gpu, &w, shape[0]).unwrap();
    gpu.write(&model.cloud, &xyz).unwrap();
    gpu.write(&model.q, &f.f32("q").1).unwrap();
    gpu.write(&model.ddelta, &f.f32("train.C").1).unwrap();
    (w, model)
}

fn run_step(gpu: &Gpu, model: &MpiNetsTrain, opt: Option<&mut AdamW>) {
    model.zero_grads(gpu).unwrap();
    let mut rec = Recorder::new(gpu, "MπNets train step");
    model.record_forward(&mut rec);
    model.record_backward(&mut rec);
    if let Some(opt) = opt {
        opt.record_step(gpu, &mut rec);
    }
    rec.run().unwrap();
}

#[test]
fn every_mpinets_parameter_gradient_matches_pytorch() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let f = fixture();
        let (w, model) = loaded(gpu, &f);
        // Loading and exporting is the identity (transposes and splits undone).
        assert_eq!(model.weights(gpu).unwrap(), w);
        run_step(gpu, &model, None);
        testing::assert_close(
            "Δq̃",
            &gpu.read(&model.delta).unwrap(),
            &f.f32("stage.delta_q").1,
            testing::Tolerance::rel(1e-4),
        );
        let grads = model.export(gpu, Which::Grads).unwrap();
        assert_eq!(grads.len(), w.tensors.len());
        for (name, got) in &grads {
            let (_, want) = f.f32(&format!("grad.{name}"));
            assert_eq!(got.data.len(), want.len(), "{name}");
            let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            assert!(scale > 0.0, "{name}: the reference gradient vanishes");
            for (i, (a, b)) in got.data.iter().zip(&want).enumerate() {
                assert!(
                    (a - b).abs() <= 2e-3 * scale + 1e-7,
                    "{name}[{i}]: ours {a}, PyTorch {b} (scale {scale})"
                );
            }
        }
    });
}

#[test]
fn two_mpinets_optimiser_steps_update_the_weights_as_pytorch() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let f = fixture();
        let (w, model) = loaded(gpu, &f);
        let lr = f.f32("train.lr").1[0] as f64;
        // The released MπNets optimiser: Adam (0.9, 0.999), no decay, clip 1.0.
        let opts = AdamWOptions {
            min_lr: lr,
            max_lr: lr,
            warmup_steps: 0,
            beta2: 0.999,
            weight_decay: 0.0,
            ..AdamWOptions::default()
        };
        let mut opt = AdamW::group(gpu, &model.parameters(), opts).unwrap();
        for step in 1..=2 {
            run_step(gpu, &model, Some(&mut opt));
            let after = model.export(gpu, Which::Params).unwrap();
            let (mut compared, mut total, mut worst) = (0usize, 0usize, 0.0f64);
            let mut off = Vec::new();
            for (name, w0) in &w.tensors {
                let (_, want) = f.f32(&format!("step{step}.{name}"));
                let (_, g) = f.f32(&format!("grad.{name}"));
                let got = &after[name].data;
                let scale = g.iter().fold(0.0f32, |m, v| m.max(v.abs()));
                for i in 0..w0.data.len() {
                    total += 1;
                    let ours = (got[i] - w0.data[i]) as f64;
                    let theirs = (want[i] - w0.data[i]) as f64;
                    assert!(
                        ours.abs() <= 1.05 * lr * step as f64,
                        "step {step} {name}[{i}]: update {ours}"
                    );
                    // Where the gradient's sign is well determined, the updates agree.
                    if g[i].abs() > (1e-3 * scale).max(1e-6) {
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
                "step {step}: {compared} of {total} compared"
            );
            eprintln!(
            "step {step}: {compared} of {total} updates compared, {} off by > 2 % of lr, worst {worst:.4}·lr",
            off.len()
        );
            // Step 2's gradients are at the step-1 weights, where last-bit
            // differences can move a max-pool's winner: nearly all still agree.
            let allowed = if step == 1 { 0 } else { compared / 100 };
            assert!(
                off.len() <= allowed,
                "step {step}: {} updates off by more than 2 % of lr: {:?}",
                off.len(),
                &off[..off.len().min(5)]
            );
        }
    });
}
