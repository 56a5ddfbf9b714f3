//! Fuzz-style robustness of every file loader (`bench::fuzz`): seeded
//! truncations, byte flips, header corruptions, cut and repeated spans, and
//! hostile numbers in text formats. Every outcome must be a value or a
//! typed error — never a panic, never an accepted input that yields NaN or
//! infinity. `avoid bench fuzz --minutes N` runs the same targets longer.

use avoid_everything::bench::fuzz::{self, Target, TargetReport};
use avoid_everything::testing;

/// A fixed, short round of every target whose name starts with one of `names`.
fn fuzz_targets(names: &[&str], rounds: usize, seed: u64) -> Vec<TargetReport> {
    let targets: Vec<Target<'_>> = fuzz::targets(testing::gpu())
        .unwrap()
        .into_iter()
        .filter(|t| names.iter().any(|n| t.name.starts_with(n)))
        .collect();
    assert_eq!(targets.len(), names.len(), "one target per name");
    fuzz::run(&targets, rounds, None, seed)
}

fn assert_robust(reports: &[TargetReport], rounds: usize) {
    for r in reports {
        assert_eq!(r.cases, rounds, "{}", r.name);
        assert_eq!(r.failures, 0, "{}: {:?}", r.name, r.examples);
        // The corruptions must bite: most of them are refused.
        assert!(
            r.refused > rounds / 2,
            "{}: {} of {rounds} refused",
            r.name,
            r.refused
        );
    }
}

#[test]
fn corrupted_weight_files_and_observations_never_panic_or_give_nan() {
    let reports = fuzz_targets(
        &["weights (MπFormer)", "weights (MπNets)", "observation"],
        60,
        111,
    );
    assert_robust(&reports, 60);
}

#[test]
fn corrupted_robot_files_never_panic_or_give_nan() {
    let reports = fuzz_targets(
        &["point sets", "URDF", "robot.toml", "spheres.yml"],
        150,
        112,
    );
    assert_robust(&reports, 150);
}

#[test]
fn corrupted_problem_data_and_settings_never_panic_or_give_nan() {
    let names = [
        "problems.json",
        "official HDF5 (inference)",
        "official HDF5 (training)",
        "TOML settings",
    ];
    let reports = fuzz_targets(&names, 150, 113);
    assert_robust(&reports, 150);
}

#[test]
fn corrupted_depth_frames_and_calibrations_never_panic_or_give_nan() {
    let names = ["depth PNG", "depth safetensors", "camera JSON"];
    let reports = fuzz_targets(&names, 150, 114);
    assert_robust(&reports, 150);
}

#[test]
fn the_fuzzer_reports_panics_and_non_finite_results() {
    let panics = Target::new(
        "panics on a short input",
        vec![7u8; 64],
        false,
        Box::new(|b| {
            assert!(b.len() == 64, "short input");
            Ok(vec![1.0])
        }),
    );
    let nan = Target::new(
        "accepts and gives NaN",
        b"{\"x\": 1.5}".to_vec(),
        true,
        Box::new(|_| Ok(vec![f64::NAN])),
    );
    let reports = fuzz::run(&[panics, nan], 40, None, 1);
    assert!(
        reports[0].failures > 0 && reports[0].examples[0].contains("panicked"),
        "{:?}",
        reports[0]
    );
    assert_eq!(reports[1].failures, 40, "{:?}", reports[1]);
    assert!(reports[1].examples[0].contains("NaN"));
}
