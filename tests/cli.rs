//! The `avoid` binary end to end: `info`, `bench gemm`, and bad arguments.

use std::process::Command;

fn avoid() -> Command {
    Command::new(env!("CARGO_BIN_EXE_avoid"))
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
    let dir = std::env::temp_dir().join(format!("avoid-cli-{}", std::process::id()));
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
    std::fs::remove_dir_all(&dir).unwrap();
}
