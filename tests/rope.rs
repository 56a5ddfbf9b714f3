//! ROPE end to end on a small problem set: a slow-moving random policy is
//! rolled out from noisy expert states, its collisions are corrected, and
//! mixed batches (K corrections + b − K expert examples) update it.

mod common;

use avoid_everything::model::weights::MpiFormerWeights;
use avoid_everything::robot::Robot;
use avoid_everything::rollout::correct::CorrectOptions;
use avoid_everything::testing;
use avoid_everything::train::rope::{rope, RopeOptions};

#[test]
fn rope_corrects_collisions_and_updates_on_mixed_batches() {
    let gpu = testing::gpu();
    let dir_tmp = common::TempDir::new("rope");
    let dir = dir_tmp.path().to_path_buf();
    let robot = Robot::panda().unwrap();
    let data = dir.join("data.hdf5");
    common::synthetic_data().write(&data).unwrap();
    let init = dir.join("init.safetensors");
    // The tiny model: what is tested is the loop (collide, correct, update
    // on mixed batches), not the network's size.
    let w0 = testing::tiny_slow_random_policy(&init, 11);
    let opts = RopeOptions {
        data,
        out: dir.join("run"),
        init,
        updates: 2,
        max_iterations: 12,
        batch: 4,
        ratio: 0.5,
        // ROPE's 50 would do too: this policy's collisions come sooner.
        rollout_steps: 20,
        correct: CorrectOptions::default(),
        adamw: RopeOptions::rope_adamw(),
        dropout: 0.1,
        seed: 3,
        checkpoint_every: 1,
        validation: None,
        resume: false,
    };
    let stop = std::sync::atomic::AtomicBool::new(false);
    let mut seen = Vec::new();
    let s = rope(gpu, &robot, &opts, &stop, |it| seen.push(it.clone())).unwrap();
    eprintln!("{s:?}");
    assert_eq!(seen.len() as u64, s.iterations);
    assert!(
        s.collided > 0,
        "the policy never collided: nothing was tested"
    );
    assert!(s.corrected > 0, "no collision was corrected");
    assert_eq!(s.updates, 2, "{seen:?}");
    // Every update took K = 2 corrections: the buffers account for every one.
    let corrected: usize = seen.iter().map(|i| i.corrected).sum();
    let last = seen.last().unwrap();
    assert_eq!(corrected, 2 * 2 + last.corrections_buffered, "{seen:?}");
    for it in &seen {
        assert!(it.corrected + it.correction_failed == it.collided, "{it:?}");
        assert!(it.collided <= it.rolled_out, "{it:?}");
    }
    // The updates changed the weights, and the checkpoint is a model file.
    let bytes = std::fs::read(dir.join("run/weights.safetensors")).unwrap();
    let w1 = MpiFormerWeights::from_safetensors(&bytes, None).unwrap();
    assert_ne!(w1, w0);
    let log = std::fs::read_to_string(dir.join("run/rope.csv")).unwrap();
    assert_eq!(log.lines().count() as u64, 1 + s.iterations, "{log}");
    // Another run in the same directory is refused without --resume.
    let again = rope(gpu, &robot, &opts, &stop, |_| {});
    assert!(again.is_err());
}
