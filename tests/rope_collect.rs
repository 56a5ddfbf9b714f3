//! `avoid rope-collect` end to end on the official-layout fixture with a tiny
//! untrained policy: the counts add up, and every corrected next state is
//! clear of its scene by the 1 mm margin.

mod common;

use std::process::Command;

use avoid_everything::data::official;
use avoid_everything::robot::Robot;
use avoid_everything::rollout::collect::expert_states;
use avoid_everything::scene::collision::{self, CollisionRule};
use avoid_everything::testing;
use safetensors::SafeTensors;

const DATA: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/assets/fixtures/official_train.hdf5"
);

#[test]
fn expert_states_cover_rows_with_a_next_row_once() {
    let rows = vec![vec![vec![0.0; 7]; 4], vec![vec![1.0; 7]; 2]];
    let all = expert_states(&rows, 100, 3);
    assert_eq!(all.len(), 3 + 1);
    let mut seen: Vec<(usize, usize)> = all.iter().map(|s| (s.problem, s.t)).collect();
    seen.sort();
    assert_eq!(seen, vec![(0, 0), (0, 1), (0, 2), (1, 0)]);
    assert_eq!(expert_states(&rows, 2, 3).len(), 2);
    assert_eq!(expert_states(&rows, 100, 3), all, "seeded");
}

#[test]
fn rope_collect_writes_corrected_examples_clear_of_their_scenes() {
    let dir_tmp = common::TempDir::new("rope");
    let dir = dir_tmp.path().to_path_buf();
    // A tiny untrained model on every 4th robot point (512), as the demo's.
    let weights = testing::tiny_weights_file(&dir, 171);
    let out_file = dir.join("corrections.safetensors");
    let out = Command::new(env!("CARGO_BIN_EXE_avoid"))
        .args([
            "rope-collect",
            "-q",
            "--batch",
            "5",
            "--max-states",
            "10",
            "--weights",
        ])
        .arg(&weights)
        .args(["--data", DATA, "--out"])
        .arg(&out_file)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let bytes = std::fs::read(&out_file).unwrap();
    let (_, header) = SafeTensors::read_metadata(&bytes).unwrap();
    let meta = header.metadata().as_ref().unwrap();
    assert_eq!(meta["format"], "avoid-rope-corrections/1");
    let stats: serde_json::Value = serde_json::from_str(&meta["stats"]).unwrap();
    let n = |k: &str| stats[k].as_u64().unwrap() as usize;
    assert_eq!(n("expert_states"), 10);
    assert!(
        n("collisions") > 0,
        "an untrained policy collides in these scenes: {stats}"
    );
    assert_eq!(n("rollouts") + n("skipped_reaching"), 10);
    assert_eq!(
        n("corrections_succeeded") + n("corrections_given_up") + n("corrections_exhausted"),
        n("collisions")
    );
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let f32s = |name: &str| -> (Vec<usize>, Vec<f32>) {
        let t = st.tensor(name).unwrap();
        (t.shape().to_vec(), bytemuck::pod_collect_to_vec(t.data()))
    };
    let (shape, sup) = f32s("supervision");
    let m = n("corrections_succeeded");
    assert_eq!(shape, vec![m, 7]);
    assert_eq!(f32s("configuration").0, vec![m, 7]);
    assert_eq!(f32s("target_pose").0, vec![m, 4, 4]);
    let index: Vec<i64> = bytemuck::pod_collect_to_vec(st.tensor("problem_index").unwrap().data());
    let robot = Robot::panda().unwrap();
    let problems = official::problems(&std::fs::read(DATA).unwrap(), &robot).unwrap();
    for (i, &p) in index.iter().enumerate() {
        let q: Vec<f64> = sup[i * 7..i * 7 + 7].iter().map(|&v| v as f64).collect();
        let c = collision::cpu::check(
            &robot,
            &problems[p as usize].obstacles,
            &q,
            CollisionRule::EVALUATION,
        )
        .unwrap();
        // f32 storage of the configuration moves spheres by < 1 µm.
        assert!(
            c.scene_clearance >= 0.001 - 5e-6,
            "example {i}: clearance {}",
            c.scene_clearance
        );
        assert!(robot.real_limits.contains(&q));
    }
    // A file without expert trajectories is refused with the reason.
    let out = Command::new(env!("CARGO_BIN_EXE_avoid"))
        .args(["rope-collect", "-q", "--weights"])
        .arg(&weights)
        .args([
            "--data",
            concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/assets/fixtures/official_inference.hdf5"
            ),
            "--out",
        ])
        .arg(dir.join("none.safetensors"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("expert trajectories"));
}
