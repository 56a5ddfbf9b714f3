//! The `avoid` binary end to end: info, robot, scene, demo, the benchmarks, and bad arguments.

mod common;

use std::process::Command;

fn avoid() -> Command {
    Command::new(env!("CARGO_BIN_EXE_avoid"))
}

/// A finished command's stdout then stderr.
fn text(out: &std::process::Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

#[test]
fn info_names_the_adapter_the_library_opens() {
    let expected = avoid_everything::testing::gpu().adapter_info().name;
    let out = avoid().arg("info").output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains(&expected), "{stdout}");
    assert!(
        stdout.contains("max_storage_buffer_binding_size"),
        "{stdout}"
    );

    let out = avoid().args(["info", "--json"]).output().unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["name"], expected.as_str());
}

#[test]
fn a_bad_adapter_choice_is_refused_clearly() {
    let out = avoid()
        .args(["--adapter", "quantum", "info"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("quantum") && stderr.contains("auto, gpu, software"),
        "{stderr}"
    );
    let out = avoid()
        .arg("info")
        .env("AVOID_ADAPTER", "nope")
        .output()
        .unwrap();
    assert!(!out.status.success());
}

#[test]
fn bench_gemm_prints_a_table_and_writes_json() {
    let dir_tmp = common::TempDir::unmade("cli");
    let dir = dir_tmp.path().to_path_buf();
    let json = dir.join("gemm.json");
    let out = avoid()
        .args(["bench", "gemm", "--quick", "--reps", "1", "-q", "--json"])
        .arg(&json)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("| FF up | 100×512×2048 | Vec4 |"),
        "{stdout}"
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let rows = v["rows"].as_array().unwrap();
    // Three shapes; FF up is benchmarked with both variants.
    assert_eq!(rows.len(), 4);
    for r in rows {
        assert!(r["gpu_gflops"].as_f64().unwrap() > 0.0);
        assert!(r["max_rel_err"].as_f64().unwrap() < 1e-4, "{r}");
    }
}

#[test]
fn robot_fk_prints_the_target_pose_and_spheres() {
    let out = avoid()
        .args(["robot", "fk", "--q", "0,0,0,0,0,0,0", "--spheres"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let p: Vec<f64> = v["target"]["position"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert!(
        (p[0] - 0.088).abs() < 1e-6 && p[1].abs() < 1e-6 && (p[2] - 0.826).abs() < 1e-6,
        "{p:?}"
    );
    assert_eq!(v["frames"].as_array().unwrap().len(), 14);
    assert_eq!(v["spheres"].as_array().unwrap().len(), 58);
    let out = avoid()
        .args(["robot", "fk", "--q", "0,0,0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("7 joints"));
}

#[test]
fn the_robot_flag_takes_another_arm_and_robot_spheres_fits_one() {
    // UR5e at zero: tool0 at (a2 + a3, −(d4 + d6), d1 − d5) by its published DH table.
    let out = avoid()
        .args([
            "--robot",
            "assets/ur5e",
            "robot",
            "fk",
            "--q",
            "0,0,0,0,0,0",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let p: Vec<f64> = (0..3)
        .map(|i| v["target"]["position"][i].as_f64().unwrap())
        .collect();
    let expected = [-0.425 - 0.3922, -(0.1333 + 0.0996), 0.1625 - 0.0997];
    for (a, b) in p.iter().zip(expected) {
        assert!((a - b).abs() < 1e-9, "{p:?} against {expected:?}");
    }
    assert_eq!(v["target_frame"], "tool0");
    // AVOID_ROBOT names it too; seven angles are refused for six joints.
    let out = avoid()
        .args(["robot", "fk", "--q", "0,0,0,0,0,0,0"])
        .env("AVOID_ROBOT", "assets/ur5e")
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(text(&out).contains("6 joints"), "{}", text(&out));
    let out = avoid()
        .args(["--robot", "/no/such/robot", "robot", "fk"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(text(&out).contains("/no/such/robot"), "{}", text(&out));

    let dir = common::TempDir::new("cli-spheres");
    let yml = dir.join("spheres.yml");
    let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/ur5e/ur5e.urdf");
    let out = avoid()
        .args([
            "robot",
            "spheres",
            "--urdf",
            urdf,
            "--max-error",
            "0.04",
            "--out",
        ])
        .arg(&yml)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("protrusion"), "{}", text(&out));
    let fitted = std::fs::read_to_string(&yml).unwrap();
    let spheres = avoid_everything::robot::spheres::parse_sphere_file(&fitted, "fitted").unwrap();
    assert!(spheres
        .iter()
        .any(|(link, s)| link == "forearm_link" && !s.is_empty()));
    let out = avoid()
        .args([
            "robot",
            "spheres",
            "--urdf",
            urdf,
            "--max-error",
            "0",
            "--out",
        ])
        .arg(dir.join("zero.yml"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(!dir.join("zero.yml").exists());
}

#[test]
fn scene_writes_problems_and_pictures() {
    let dir_tmp = common::TempDir::unmade("scene");
    let dir = dir_tmp.path().to_path_buf();
    let out = avoid()
        .args([
            "scene",
            "--env",
            "tabletop",
            "--seed",
            "4",
            "--count",
            "2",
            "--ik-retries",
            "100",
            "-q",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let set = avoid_everything::scene::ProblemSet::load(&dir.join("problems.json"), 7).unwrap();
    assert_eq!(set.problems.len(), 2);
    for i in 0..2 {
        let img = image::open(dir.join(format!("problem_{i:04}.png"))).unwrap();
        assert_eq!((img.width(), img.height()), (1280, 480));
    }
    let out = avoid()
        .args(["scene", "--env", "kitchen", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        !out.status.success() && String::from_utf8_lossy(&out.stderr).contains("cubby or tabletop")
    );
}

#[test]
fn bench_kinematics_prints_a_table() {
    let dir_tmp = common::TempDir::unmade("kin");
    let dir = dir_tmp.path().to_path_buf();
    let out = avoid()
        .args([
            "bench",
            "kinematics",
            "--batches",
            "1,64",
            "--reps",
            "1",
            "-q",
            "--json",
        ])
        .arg(dir.join("k.json"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("| FK + 58 spheres + 2048 robot points | 64 |"),
        "{stdout}"
    );
    assert!(
        stdout.contains("| collision check (scene + self), upload to flags | 64 |"),
        "{stdout}"
    );
}

#[test]
fn bench_policy_reports_latency_counts_and_a_breakdown() {
    let dir_tmp = common::TempDir::unmade("pol");
    let dir = dir_tmp.path().to_path_buf();
    let out = avoid()
        .args([
            "bench",
            "policy",
            "--small",
            "--batches",
            "1",
            "--reps",
            "2",
            "-q",
            "--json",
        ])
        .arg(dir.join("p.json"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("p.json")).unwrap()).unwrap();
    let row = &v["rows"][0];
    assert_eq!(row["submits"], 1);
    assert!(row["p50_ms"].as_f64().unwrap() > 0.0 && row["dispatches"].as_u64().unwrap() > 30);
    assert!(String::from_utf8_lossy(&out.stdout).contains("| attention |"));
}

#[test]
fn bench_train_reports_a_rate_and_with_profile_where_the_step_goes() {
    let dir_tmp = common::TempDir::unmade("bench-train");
    let dir = dir_tmp.path().to_path_buf();
    let out = avoid()
        .args([
            "bench",
            "train",
            "--adapter",
            "cpu",
            "--batches",
            "2",
            "--steps",
            "1",
            "--profile",
            "-q",
            "--json",
        ])
        .arg(dir.join("t.json"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("t.json")).unwrap()).unwrap();
    assert!(v["rows"][0]["samples_per_s"].as_f64().unwrap() > 0.0);
    // MπFormer's training pieces copy each stage's output into the next's input.
    assert!(
        v["rows"][0]["copied_mib"].as_f64().unwrap() > 0.0,
        "{stdout}"
    );
    let entries = v["breakdown"][1]["entries"].as_array().unwrap();
    assert!(entries.len() > 5, "{stdout}");
    let times: Vec<f64> = entries[..entries.len() - 1]
        .iter()
        .map(|e| e["total_ns"].as_f64().unwrap())
        .collect();
    assert!(
        times.windows(2).all(|w| w[0] >= w[1]),
        "slowest first: {times:?}"
    );
    assert!(
        stdout.contains("slowest first") && stdout.contains("| total |"),
        "{stdout}"
    );
}

#[test]
fn the_demo_runs_the_default_model_and_draws_each_problem() {
    let dir_tmp = common::TempDir::unmade("demo");
    let dir = dir_tmp.path().to_path_buf();
    let out = avoid()
        .args(["demo", "-q", "--per-env", "1", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("trained MπFormer") && stdout.contains("the default model"),
        "{stdout}"
    );
    assert!(!stdout.contains("UNTRAINED"), "{stdout}");
    assert!(
        stdout.contains("RSR — reaching within 1 cm and 15°"),
        "{stdout}"
    );
    assert!(
        stdout.contains("batched policy steps per second"),
        "{stdout}"
    );
    for i in 0..2 {
        let png = dir.join(format!("demo_{i:02}.png"));
        let img = image::open(&png).unwrap_or_else(|e| panic!("{}: {e}", png.display()));
        assert_eq!((img.width(), img.height()), (960, 360));
    }
}

#[test]
fn the_untrained_demo_says_so() {
    let dir_tmp = common::TempDir::unmade("demo-untrained");
    let dir = dir_tmp.path().to_path_buf();
    let out = avoid()
        .args([
            "demo",
            "-q",
            "--per-env",
            "1",
            "--untrained",
            "--no-pictures",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && stdout.contains("UNTRAINED"),
        "{stdout}"
    );
    // --model sizes only the untrained stand-in.
    let out = avoid()
        .args(["demo", "-q", "--model", "small"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("--untrained"),
        "{err}"
    );
}

#[test]
fn scene_depth_writes_what_the_camera_saw() {
    let dir_tmp = common::TempDir::unmade("scene-depth");
    let dir = dir_tmp.path().to_path_buf();
    let out = avoid()
        .args([
            "scene",
            "-q",
            "--env",
            "cubby",
            "--seed",
            "2",
            "--count",
            "1",
            "--no-pictures",
            "--depth",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let depth = image::open(dir.join("problem_0000_depth.png")).unwrap();
    assert!(
        matches!(depth, image::DynamicImage::ImageLuma16(_)),
        "16-bit millimetres"
    );
    assert_eq!((depth.width(), depth.height()), (640, 480));
    let mm = depth.into_luma16();
    assert!(
        mm.pixels().any(|p| p.0[0] > 500),
        "the camera sees something beyond 0.5 m"
    );
    let seg = image::open(dir.join("problem_0000_seg.png")).unwrap();
    assert_eq!((seg.width(), seg.height()), (640, 480));
    let cloud = image::open(dir.join("problem_0000_cloud.png")).unwrap();
    assert_eq!((cloud.width(), cloud.height()), (960, 360));
}

/// Runs `avoid bench <which> -q <args> --json <tmp>`, asserts it succeeded, and
/// returns its stdout and the JSON it wrote.
fn bench(which: &str, args: &[&str]) -> (String, serde_json::Value) {
    let dir = common::TempDir::new(&format!("bench-{which}"));
    let json = dir.join("report.json");
    let out = avoid()
        .args(["bench", which, "-q"])
        .args(args)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    (stdout, report)
}

#[test]
fn bench_rollout_prints_rollout_and_correction_tables() {
    let (stdout, report) = bench(
        "rollout",
        &[
            "--small",
            "--batches",
            "1",
            "--steps",
            "2",
            "--corrections",
            "1",
        ],
    );
    assert!(
        stdout.contains("| batch | steps | ms per step | problem-steps/s |"),
        "{stdout}"
    );
    let row = &report["rollouts"][0];
    assert_eq!(
        (row["batch"].as_u64(), row["steps"].as_u64()),
        (Some(1), Some(2))
    );
    assert!(row["ms_per_step"].as_f64().unwrap() > 0.0);
    assert_eq!(report["corrections"][0]["configs"].as_u64(), Some(1));
}

#[test]
fn bench_hz_puts_both_models_and_the_paper_side_by_side() {
    let (stdout, report) = bench("hz", &["--small", "--batches", "1", "--reps", "2"]);
    assert!(
        stdout.contains("| MπFormer / MπNets time at B = 1 |"),
        "{stdout}"
    );
    assert!(stdout.contains("| paper, RTX 4090 (App. G) |"), "{stdout}");
    let models = report["models"].as_array().unwrap();
    assert_eq!(models.len(), 2);
    for m in models {
        let row = &m["rows"][0];
        assert!(row["p50_ms"].as_f64().unwrap() > 0.0, "{m}");
        assert!(row["workspace_bytes"].as_u64().unwrap() > 1 << 20, "{m}");
        // The breakdown carries each label's FLOPs and bytes and the peaks
        // (measured here: no --peak-* flags) its fractions are of.
        let b = &m["breakdown"];
        assert!(b["peaks"]["gflops"].as_f64().unwrap() > 0.0, "{b}");
        assert!(b["peaks"]["gbs"].as_f64().unwrap() > 0.0, "{b}");
        let gemm_flops: u64 = b["entries"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|e| e["label"].as_str().unwrap().starts_with("gemm"))
            .map(|e| e["flops"].as_u64().unwrap())
            .sum();
        assert!(gemm_flops > 1_000_000, "{b}");
    }
    assert!(stdout.contains("| of peak |"), "{stdout}");
}

#[test]
fn bench_perception_prints_the_pipeline_table() {
    let (stdout, report) = bench("perception", &["--reps", "1", "--batches", "1"]);
    assert!(
        stdout.contains("| stage | frames per batch | ms per frame | points |"),
        "{stdout}"
    );
    let rows = report["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 3);
    assert!(rows
        .iter()
        .all(|r| r["ms_per_frame"].as_f64().unwrap() > 0.0));
}

#[test]
fn bench_plan_reports_success_and_times_per_environment() {
    let (stdout, report) = bench("plan", &["--problems", "2", "--gen-scenes", "0"]);
    assert!(
        stdout.contains("| env | planner | problems | planned | accepted | median ms |"),
        "{stdout}"
    );
    let rows = report["rows"].as_array().unwrap();
    // Two environments × two planners.
    assert_eq!(rows.len(), 4);
    assert!(rows
        .iter()
        .all(|r| r["checks_per_s"].as_f64().unwrap() > 0.0));
    assert!(report["gen"].as_array().unwrap().is_empty());
}

#[test]
fn gen_writes_merges_and_splits_official_files() {
    let dir_tmp = common::TempDir::unmade("gen-cli");
    let dir = dir_tmp.path().to_path_buf();
    let run = |args: &[&str]| {
        let out = avoid().arg("gen").args(args).arg("-q").output().unwrap();
        let text = text(&out);
        (out.status.success(), text)
    };
    let d = dir.join("run");
    let d = d.to_str().unwrap();
    let (ok, text) = run(&[
        "--env",
        "tabletop",
        "--scenes",
        "1",
        "--set-size",
        "2",
        "--plan-iterations",
        "500",
        "--jobs",
        "2",
        "--out",
        d,
    ]);
    assert!(ok, "{text}");
    assert!(
        text.contains("1 scenes (0 resumed") && text.contains("all_data.hdf5"),
        "{text}"
    );
    let all = dir.join("run/all_data.hdf5");
    let merged = dir.join("merged.hdf5");
    let (ok, text) = run(&[
        "merge",
        "--out",
        merged.to_str().unwrap(),
        all.to_str().unwrap(),
    ]);
    assert!(ok && text.contains("from 1 files"), "{text}");
    assert_eq!(
        std::fs::read(&merged).unwrap(),
        std::fs::read(&all).unwrap()
    );
    let data = dir.join("data");
    let (ok, text) = run(&[
        "split",
        all.to_str().unwrap(),
        "--out",
        data.to_str().unwrap(),
    ]);
    assert!(ok && text.contains("1 scenes"), "{text}");
    for f in [
        "train/train.hdf5",
        "val/val.hdf5",
        "val/mini_train.hdf5",
        "val/val_pretrain.hdf5",
        "test/test.hdf5",
    ] {
        assert!(data.join(f).exists(), "{f}");
    }
    // Bad arguments: named, typed, nothing written.
    let (ok, text) = run(&["--shard", "3/2", "--out", dir.join("bad").to_str().unwrap()]);
    assert!(
        !ok && text.contains("--shard") && text.contains("3/2"),
        "{text}"
    );
    assert!(!dir.join("bad").exists());
    let (ok, text) = run(&[
        "merge",
        "--out",
        merged.to_str().unwrap(),
        dir.join("nope.hdf5").to_str().unwrap(),
    ]);
    assert!(!ok && text.contains("nope.hdf5"), "{text}");
}

/// A small expert file for the training commands, in `dir` (the synthetic
/// set, generated once per test binary).
fn training_data(dir: &std::path::Path) -> std::path::PathBuf {
    let data = dir.join("data.hdf5");
    common::synthetic_data().write(&data).unwrap();
    data
}

/// The tiny MπFormer as `avoid train` flags: d 32, one layer (8 heads of 4),
/// FF 64, every 4th robot point (512) and 256 obstacle points, as
/// `testing::tiny_weights_file`. The training tests test the command (its
/// logs, checkpoints, resume, validation, lock and stop), not the model's
/// size. `small = true` is still read and written back by
/// `train_reads_a_toml_config_logs_json_and_validates`, and MπNets' `--small`
/// is trained by `train_trains_mpinets_into_a_model_file_eval_loads`.
const TINY_MODEL: [&str; 10] = [
    "--d-model",
    "32",
    "--layers",
    "1",
    "--ff-width",
    "64",
    "--robot-points",
    "512",
    "--obstacle-points",
    "256",
];

/// The same tiny MπFormer as the keys of a `--config` file.
const TINY_MODEL_TOML: &str =
    "d_model = 32\nlayers = 1\nff_width = 64\nrobot_points = 512\nobstacle_points = 256\n";

/// `avoid train` on the tiny MπFormer ([`TINY_MODEL`]); the caller adds the rest.
fn train_tiny() -> Command {
    let mut c = avoid();
    c.arg("train").args(TINY_MODEL);
    c
}

#[test]
fn train_logs_checkpoints_and_resumes() {
    let dir_tmp = common::TempDir::unmade("train-cli");
    let dir = dir_tmp.path().to_path_buf();
    let data = training_data(&dir);
    let run = dir.join("run");
    let train = |steps: &str, extra: &[&str]| {
        let out = train_tiny()
            .args(["--batch", "2", "--steps", steps, "-q", "--data"])
            .arg(&data)
            .arg("--out")
            .arg(&run)
            .args(extra)
            .output()
            .unwrap();
        (out.status.success(), text(&out))
    };
    let (ok, text) = train("2", &[]);
    assert!(ok && text.contains("2 steps"), "{text}");
    let log = std::fs::read_to_string(run.join("log.csv")).unwrap();
    assert_eq!(log.lines().count(), 3, "{log}");
    assert!(log.starts_with("step,lr,point_match,collision,total,seconds"));
    // The checkpoint is a model file the rest of the tools load.
    let bytes = std::fs::read(run.join("weights.safetensors")).unwrap();
    avoid_everything::model::weights::MpiFormerWeights::from_safetensors(&bytes, None).unwrap();
    // An existing run is not overwritten; --resume continues it.
    let (ok, text) = train("3", &[]);
    assert!(!ok && text.contains("--resume"), "{text}");
    // What a run killed after step 3, between checkpoints, leaves behind: a
    // row past its last checkpoint and a torn line, in both logs.
    let append = |name: &str, extra: &str| {
        use std::io::Write;
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(run.join(name))
            .unwrap();
        f.write_all(extra.as_bytes()).unwrap();
    };
    append("log.csv", "3,1e-3,9e9,0e0,9e9,999.000\n4,1e-3,9e");
    append(
        "log.jsonl",
        "{\"kind\":\"step\",\"step\":3,\"total\":9e9}\n{\"kind\":\"st",
    );
    let (ok, text) = train("3", &["--resume"]);
    assert!(ok && text.contains("resumed at 2"), "{text}");
    let log = std::fs::read_to_string(run.join("log.csv")).unwrap();
    assert!(log.lines().last().unwrap().starts_with("3,"), "{log}");
    // Each step is logged once, and the seconds count on across the resume.
    let steps: Vec<&str> = log.lines().skip(1).map(|l| &l[..2]).collect();
    assert_eq!(steps, ["1,", "2,", "3,"], "{log}");
    let seconds: Vec<f64> = log
        .lines()
        .skip(1)
        .map(|l| l.rsplit(',').next().unwrap().parse().unwrap())
        .collect();
    assert!(seconds.windows(2).all(|w| w[0] <= w[1]), "{log}");
    let json = std::fs::read_to_string(run.join("log.jsonl")).unwrap();
    let json_steps = json
        .lines()
        .filter(|l| l.contains("\"kind\":\"step\""))
        .count();
    assert_eq!(json_steps, 3, "{json}");
    assert!(!json.contains("9e9") && !log.contains("9e9"), "{json}{log}");
    // Resuming a finished run trains nothing and says so; the log stays.
    let (ok, text) = train("3", &["--resume"]);
    assert!(ok && text.contains("nothing to train"), "{text}");
    assert_eq!(std::fs::read_to_string(run.join("log.csv")).unwrap(), log);

    // The resume is exact: an uninterrupted 3-step run logs the same losses
    // (up to the last bits of the GPU's scatter adds).
    let straight = dir.join("straight");
    let out = train_tiny()
        .args(["--batch", "2", "--steps", "3", "-q", "--data"])
        .arg(&data)
        .arg("--out")
        .arg(&straight)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let losses = |p: &std::path::Path| -> Vec<f64> {
        std::fs::read_to_string(p.join("log.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.split(',').nth(4).unwrap().parse().unwrap())
            .collect()
    };
    let (a, b) = (losses(&run), losses(&straight));
    assert_eq!(a.len(), 3);
    for (x, y) in a.iter().zip(&b) {
        assert!(
            (x - y).abs() <= 1e-4 * y.abs(),
            "resumed {a:?} vs straight {b:?}"
        );
    }
}

#[test]
fn an_interrupted_training_writes_a_checkpoint() {
    let dir_tmp = common::TempDir::unmade("train-int");
    let dir = dir_tmp.path().to_path_buf();
    let data = training_data(&dir);
    let run = dir.join("run");
    // Far more steps than can run before the signal, even on a fast GPU.
    let child = train_tiny()
        .args([
            "--batch",
            "2",
            "--steps",
            "1000000",
            "--checkpoint-every",
            "1000000",
            "-q",
            "--data",
        ])
        .arg(&data)
        .arg("--out")
        .arg(&run)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait for the first logged step, then ask it to stop as Ctrl-C does.
    let log = run.join("log.csv");
    let began = std::time::Instant::now();
    while std::fs::read_to_string(&log).map_or(0, |l| l.lines().count()) < 2 {
        assert!(began.elapsed().as_secs() < 300, "no step logged");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && stdout.contains("interrupted"),
        "{stdout}"
    );
    assert!(run.join("weights.safetensors").exists() && run.join("optimizer.safetensors").exists());
    let steps = std::fs::read_to_string(&log).unwrap().lines().count() - 1;
    assert!((1..1000000).contains(&steps), "{steps} steps");
}

#[test]
fn train_reads_a_toml_config_logs_json_and_validates() {
    use avoid_everything::scene::env::{generate_set, EnvKind, EnvOptions};
    let dir_tmp = common::TempDir::unmade("train-cfg");
    let dir = dir_tmp.path().to_path_buf();
    let data = training_data(&dir);
    assert_eq!(data, dir.join("data.hdf5"));
    let robot = avoid_everything::robot::Robot::panda().unwrap();
    let problems = generate_set(
        &robot,
        EnvKind::Tabletop,
        31,
        1,
        &EnvOptions::default(),
        &|| {},
    )
    .unwrap();
    avoid_everything::scene::ProblemSet::new(problems)
        .save(&dir.join("val.json"))
        .unwrap();
    // Paths relative to the file; steps from the file are overridden by the flag.
    // `small = true` is read and written back (asserted below); the tiny
    // model's keys override its sizes, as the flags do.
    let config = dir.join("train.toml");
    std::fs::write(
        &config,
        format!(
            "data = \"data.hdf5\"\nout = \"run\"\nsmall = true\nbatch = 2\nsteps = 5\n\
             dropout = 0.1\nval_problems = \"val.json\"\nval_every = 0\nval_count = 1\n\
             {TINY_MODEL_TOML}"
        ),
    )
    .unwrap();
    let out = avoid()
        .args(["train", "-q", "--steps", "2", "--config"])
        .arg(&config)
        .output()
        .unwrap();
    let text = text(&out);
    assert!(out.status.success() && text.contains("2 steps"), "{text}");
    assert!(
        text.contains("validation at step 0") && text.contains("validation at step 2"),
        "{text}"
    );
    let run = dir.join("run");
    // Validation before the first step and at the end (val_every 0).
    let val = std::fs::read_to_string(run.join("val.csv")).unwrap();
    let rows: Vec<&str> = val.lines().skip(1).collect();
    assert_eq!(rows.len(), 2, "{val}");
    assert!(
        rows[0].starts_with("0,1,") && rows[1].starts_with("2,1,"),
        "{val}"
    );
    // One JSON line per step and per validation.
    let jsonl = std::fs::read_to_string(run.join("log.jsonl")).unwrap();
    let kinds: Vec<String> = jsonl
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["kind"].as_str().unwrap().to_string()
        })
        .collect();
    assert_eq!(
        kinds,
        ["validation", "step", "step", "validation"],
        "{jsonl}"
    );
    // The resolved settings are written back and read again.
    let resolved =
        avoid_everything::train::config::TrainSettings::load(&run.join("train.toml")).unwrap();
    assert_eq!(resolved.steps, Some(2));
    assert_eq!(resolved.batch, Some(2));
    assert!(resolved.small);

    // A misspelt key is named.
    std::fs::write(&config, "bach = 2\n").unwrap();
    let out = avoid()
        .args(["train", "-q", "--config"])
        .arg(&config)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("bach"), "{err}");
}

#[test]
fn train_trains_mpinets_into_a_model_file_eval_loads() {
    let dir_tmp = common::TempDir::unmade("train-mpinets");
    let dir = dir_tmp.path().to_path_buf();
    let data = training_data(&dir);
    let run = dir.join("run");
    let out = avoid()
        // --small picks MπNets' small widths (its only size flag); the point
        // flags shrink its clouds to the tiny MπFormer's.
        .args([
            "train",
            "--model",
            "mpinets",
            "--small",
            "--robot-points",
            "512",
            "--obstacle-points",
            "256",
            "--batch",
            "2",
            "--steps",
            "2",
            "-q",
            "--data",
        ])
        .arg(&data)
        .arg("--out")
        .arg(&run)
        .output()
        .unwrap();
    let text = text(&out);
    assert!(out.status.success() && text.contains("2 steps"), "{text}");
    let bytes = std::fs::read(run.join("weights.safetensors")).unwrap();
    let w = avoid_everything::model::any::ModelWeights::from_safetensors(&bytes, None).unwrap();
    assert!(matches!(
        w,
        avoid_everything::model::any::ModelWeights::MpiNets(_)
    ));
    // The released MπNets optimiser: constant 1e-4.
    let log = std::fs::read_to_string(run.join("log.csv")).unwrap();
    assert!(log.lines().nth(1).unwrap().starts_with("1,1e-4,"), "{log}");
    let settings = std::fs::read_to_string(run.join("train.toml")).unwrap();
    assert!(settings.contains("model = \"mpinets\""), "{settings}");
}

#[test]
fn a_run_directory_in_use_is_refused_and_a_dead_runs_lock_is_not() {
    let dir_tmp = common::TempDir::unmade("train-lock");
    let dir = dir_tmp.path().to_path_buf();
    let data = training_data(&dir);
    let run = dir.join("run");
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(run.join(".lock"), "12345\n").unwrap();
    let train = || {
        train_tiny()
            .args(["--batch", "2", "--steps", "1", "-q", "--data"])
            .arg(&data)
            .arg("--out")
            .arg(&run)
            .output()
            .unwrap()
    };
    // Another live process holds the OS lock (this test, standing in for it).
    let held = std::fs::File::open(run.join(".lock")).unwrap();
    held.lock().unwrap();
    let out = train();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("12345") && err.contains(".lock"),
        "{err}"
    );
    // The other run's lock is left alone, and nothing was written.
    assert!(run.join(".lock").exists() && !run.join("log.csv").exists());
    // The holder dies (its lock with it); the file it leaves blocks nothing.
    drop(held);
    let out = train();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(run.join("weights.safetensors").exists());
}

#[test]
fn numbers_out_of_range_are_refused_by_the_flag_before_any_work() {
    for (args, flag, why) in [
        (&["train", "--steps", "0"][..], "--steps", "at least 1"),
        (&["train", "--steps", "-3"][..], "--steps", "whole number"),
        (&["train", "--dropout", "1.5"][..], "--dropout", "below 1"),
        (
            &["eval", "--batch", "0", "--weights", "w", "--problems", "p"][..],
            "--batch",
            "at least 1",
        ),
        (
            &["bench", "hz", "--batches", "1,0"][..],
            "--batches",
            "at least 1",
        ),
        (&["demo", "--per-env", "0"][..], "--per-env", "at least 1"),
        (
            &["bench", "soak", "--minutes", "-1"][..],
            "--minutes",
            "greater than 0",
        ),
    ] {
        let out = avoid().args(args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(flag) && err.contains(why),
            "{args:?}: {err}"
        );
    }
}

#[test]
fn an_output_that_cannot_be_written_is_refused_before_the_rollouts() {
    let dir_tmp = common::TempDir::new("out-check");
    let dir = dir_tmp.path().to_path_buf();
    let taken = dir.join("taken");
    std::fs::write(&taken, "a file, not a folder").unwrap();
    // The weights and problems do not exist either: the output is checked first.
    let out = avoid()
        .args([
            "eval",
            "-q",
            "--weights",
            "missing.safetensors",
            "--problems",
            "missing.json",
            "--out",
        ])
        .arg(&taken)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("not a folder"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(&taken).unwrap(),
        "a file, not a folder"
    );
    let out = avoid()
        .args(["bench", "gemm", "--quick", "--json"])
        .arg(&dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("is a folder"),
        "{err}"
    );
}

#[test]
fn without_a_terminal_progress_is_a_plain_line_every_few_seconds() {
    let dir_tmp = common::TempDir::unmade("progress");
    let dir = dir_tmp.path().to_path_buf();
    let out = avoid()
        .env("AVOID_PROGRESS_EVERY", "0.05")
        .args(["scene", "--env", "cubby", "--count", "2", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    // stderr is a pipe here: lines such as "problems: 1/2 (0.9/s, ETA 1 s)".
    assert!(
        err.lines().any(|l| l.contains("/2 (") && l.contains("ETA")),
        "{err}"
    );
    let quiet = avoid()
        .env("AVOID_PROGRESS_EVERY", "0.05")
        .args([
            "scene",
            "-q",
            "--env",
            "cubby",
            "--count",
            "2",
            "--no-pictures",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        quiet.status.success() && quiet.stderr.is_empty(),
        "{}",
        text(&quiet)
    );
}

#[test]
fn bench_estimate_labels_itself_and_counts_what_the_step_records() {
    let dir_tmp = common::TempDir::unmade("estimate");
    let dir = dir_tmp.path().to_path_buf();
    let json = dir.join("estimate.json");
    let out = avoid()
        .args(["--adapter", "cpu", "bench", "estimate", "-q", "--json"])
        .arg(&json)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.starts_with("ESTIMATE (not a measurement)"),
        "{stdout}"
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let models = v["models"].as_array().unwrap();
    assert_eq!(models.len(), 2);
    for m in models {
        let labels = m["labels"].as_array().unwrap();
        let calls: u64 = labels.iter().map(|l| l["calls"].as_u64().unwrap()).sum();
        assert_eq!(calls, m["dispatches"].as_u64().unwrap());
        // FPS carries its chain of picks: 1568 + 392 + 98 (MπFormer), 512 + 128 (MπNets).
        let serial: u64 = labels.iter().map(|l| l["serial"].as_u64().unwrap()).sum();
        assert!([2058, 640].contains(&serial), "{serial}");
        assert!(labels.iter().any(|l| l["gflop"].as_f64().unwrap() > 0.1));
    }
}
