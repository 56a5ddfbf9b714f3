//! `avoid selftest`'s engine, the twin check: the selftest's workloads pass
//! on lavapipe (the same cases a user runs on a new GPU), a kernel whose
//! twin disagrees fails it, and the host device, which has nothing to
//! compare, refuses it.

use avoid_everything::gpu::{Access, Gpu, HostCall, KernelDesc, Recorder};
use avoid_everything::selftest::{self, SelftestOptions};
use avoid_everything::testing;

/// A device of the WGSL tests' kind (lavapipe here) of the test's own.
fn own_device() -> Gpu {
    Gpu::new(testing::wgsl().choice()).expect("the WGSL tests' adapter")
}

#[test]
fn every_kernel_of_the_workloads_matches_its_twin_on_lavapipe() {
    // A device of its own: a twin check is per device, and tests run in parallel.
    let gpu = &own_device();
    let report = selftest::run(gpu, &SelftestOptions::default(), &mut |_| {}).unwrap();
    assert!(report.passed(), "{report}");
    // The workloads reach the families that matter: point ops, GEMMs,
    // attention, FK, collision, the loss, backward, AdamW.
    let kernels = report.kernels();
    // FPS is `fps_subgroup` where the adapter has subgroups (lavapipe does), else `fps`.
    assert!(
        kernels.contains(&"fps") || kernels.contains(&"fps_subgroup"),
        "FPS not checked: {kernels:?}"
    );
    for family in [
        "ball_query",
        "gemm_strided",
        "attention",
        "attention_backward_queries",
        "self_clearance",
        "train_loss_grad",
        "bn_stats",
    ] {
        assert!(
            kernels.contains(&family),
            "{family} not checked: {kernels:?}"
        );
    }
    assert!(kernels.len() >= 40, "{kernels:?}");
}

/// out[i] = out[i] + 1 and idx[i] = i on the GPU; the twin adds 1.5 and
/// writes i + 1 from element 3 on: both kinds of disagreement.
const WRONG: &str = r#"
@group(0) @binding(0) var<storage, read_write> out: array<f32>;
@group(0) @binding(1) var<storage, read_write> idx: array<u32>;
@compute @workgroup_size(64)
fn wrong(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x < 8u) { out[gid.x] = out[gid.x] + 1.0; idx[gid.x] = gid.x; }
}
"#;

fn wrong_host(call: &HostCall) {
    let out = call.output::<f32>(0);
    for v in out.iter_mut().take(8) {
        *v += 1.5;
    }
    let idx = call.output::<u32>(1);
    for (i, v) in idx.iter_mut().enumerate().take(8) {
        *v = if i < 3 { i as u32 } else { i as u32 + 1 };
    }
}

#[test]
fn a_twin_that_disagrees_fails_the_check() {
    let gpu = &own_device();
    let kernel = gpu
        .kernel(&KernelDesc {
            label: "wrong",
            sources: &[WRONG],
            entry: "wrong",
            bindings: &[Access::ReadWrite, Access::ReadWrite],
            constants: vec![],
            host: wrong_host,
        })
        .unwrap();
    let out = gpu.tensor("out", &[8], &[1.0f32; 8]).unwrap();
    let idx = gpu.zeros::<u32>("idx", &[8]);
    let d = kernel
        .dispatch(gpu, "wrong twin", &[out.buffer(), idx.buffer()], [1, 1, 1])
        .unwrap();
    gpu.start_twin_check().unwrap();
    let mut rec = Recorder::new(gpu, "twin test");
    rec.dispatch(&d);
    rec.run().unwrap();
    let rows = gpu.finish_twin_check().unwrap().rows();
    assert_eq!(rows.len(), 1);
    let row = &rows[0];
    // 2.0 vs 2.5 at a scale of 2.5 (the output's largest magnitude).
    assert!((row.max_error - 0.2).abs() < 1e-6, "{row:?}");
    assert_eq!(row.exact_mismatches, 5, "{row:?}");
    assert!(!row.passes(0.1));
    // The dispatch ran on the GPU as recorded: the workload's results are the GPU's.
    assert_eq!(gpu.read(&out).unwrap(), vec![2.0; 8]);
    assert_eq!(gpu.read(&idx).unwrap(), (0..8).collect::<Vec<u32>>());
}

#[test]
fn the_host_device_refuses_a_twin_check() {
    let err = testing::host().start_twin_check().unwrap_err();
    assert!(err.to_string().contains("wgpu adapter"), "{err}");
}
