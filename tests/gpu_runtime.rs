//! The GPU runtime on whatever adapter `AVOID_ADAPTER` picks: tensors,
//! readback, kernels and their cache, error scopes, counters, the profiler.

use avoid_everything::gpu::{
    counters, Access, AdapterChoice, Gpu, HostCall, KernelDesc, Profiler, Readback, Recorder,
};
use avoid_everything::testing;
use avoid_everything::Error;

/// out[i] = in[i] * 2 + 1 for i < n; binding 2 is declared but never read,
/// to prove explicit layouts keep it.
const DOUBLE: &str = r#"
@group(0) @binding(0) var<storage, read> src: array<f32>;
@group(0) @binding(1) var<storage, read_write> dst: array<f32>;
@group(0) @binding(2) var<storage, read> unused: array<f32>;
@group(0) @binding(3) var<uniform> n: vec4<u32>;
@compute @workgroup_size(64)
fn double_plus_one(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x < n.x) { dst[gid.x] = src[gid.x] * 2.0 + 1.0; }
}
"#;
const DOUBLE_BINDINGS: &[Access] = &[
    Access::Read,
    Access::ReadWrite,
    Access::Read,
    Access::Uniform,
];

/// DOUBLE's host implementation (the same bindings).
fn double_host(call: &HostCall) {
    let n = call.params::<[u32; 4]>(3)[0] as usize;
    let src = call.input::<f32>(0);
    let dst = call.output::<f32>(1);
    for i in 0..n {
        dst[i] = src[i] * 2.0 + 1.0;
    }
}

fn double_desc() -> KernelDesc {
    KernelDesc {
        label: "double",
        sources: &[DOUBLE],
        entry: "double_plus_one",
        bindings: DOUBLE_BINDINGS,
        constants: vec![],
        host: double_host,
    }
}

#[test]
fn tensors_round_trip_at_odd_lengths() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let mut rng = testing::rng(1);
        for n in [1usize, 3, 4, 17, 1001] {
            let data = testing::uniform(&mut rng, n, -5.0, 5.0);
            let t = gpu.tensor("t", &[n], &data).unwrap();
            assert_eq!(gpu.read(&t).unwrap(), data);
            let ints: Vec<u32> = (0..n as u32).map(|i| i * 7 + 1).collect();
            let u = gpu.tensor("u", &[n, 1], &ints).unwrap();
            assert_eq!(gpu.read(&u).unwrap(), ints);
        }
        let empty = gpu.tensor::<f32>("empty", &[0, 3], &[]).unwrap();
        assert!(gpu.read(&empty).unwrap().is_empty());
    });
}

#[test]
fn writes_check_lengths_and_land() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let t = gpu.zeros::<f32>("t", &[2, 3]);
        assert_eq!(gpu.read(&t).unwrap(), vec![0.0; 6]);
        gpu.write(&t, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap();
        gpu.write_at(&t, 4, &[9.0, 8.0]).unwrap();
        assert_eq!(gpu.read(&t).unwrap(), vec![1.0, 2.0, 3.0, 4.0, 9.0, 8.0]);
        let err = gpu.write(&t, &[1.0; 5]).unwrap_err();
        assert!(
            matches!(err, Error::Shape { .. }) && err.to_string().contains("6 elements"),
            "{err}"
        );
        let err = gpu.write_at(&t, 5, &[1.0, 2.0]).unwrap_err();
        assert!(matches!(err, Error::Shape { .. }), "{err}");
        let err = gpu.tensor("bad", &[2, 2], &[1.0f32; 3]).err().unwrap();
        assert!(
            err.to_string().contains("bad") && err.to_string().contains("4 elements"),
            "{err}"
        );
        assert!(t.expect_shape("t", &[2, 3]).is_ok());
        assert!(t.expect_shape("t", &[3, 2]).is_err());
    });
}

#[test]
fn readback_reuses_its_staging_buffer() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let big = gpu.tensor("big", &[300], &vec![1.5f32; 300]).unwrap();
        let small = gpu.tensor("small", &[7], &[2.5f32; 7]).unwrap();
        let mut rb = Readback::new();
        assert_eq!(rb.capacity(), 0);
        assert_eq!(rb.read(gpu, &big).unwrap(), vec![1.5; 300]);
        // The host has no staging buffer (its reads are copies): capacity stays 0.
        let cap = rb.capacity();
        assert!(cap >= 1200 || gpu.is_host());
        let (out, used) = counters::count(|| {
            for _ in 0..5 {
                assert_eq!(rb.read(gpu, &small).unwrap(), vec![2.5; 7]);
            }
            rb.read(gpu, &big).unwrap()
        });
        assert_eq!(out, vec![1.5; 300]);
        assert_eq!(rb.capacity(), cap, "the staging buffer was replaced");
        assert_eq!((used.readbacks, used.submits), (6, 6));
    });
}

#[test]
fn copies_are_counted_with_their_bytes() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let a = gpu.tensor("a", &[10], &[3.0f32; 10]).unwrap();
        let b = gpu.zeros::<f32>("b", &[10]);
        let ((), used) = counters::count(|| {
            let mut rec = Recorder::new(gpu, "copies");
            rec.copy(&a, &b).unwrap();
            // Rounded up to whole words, as the copy itself.
            rec.copy_bytes(a.buffer(), 4, b.buffer(), 0, 6);
            rec.run().unwrap();
        });
        assert_eq!((used.copies, used.bytes_copied), (2, 48), "{used:?}");
        assert_eq!(gpu.read(&b).unwrap(), vec![3.0; 10]);
    });
}

#[test]
fn kernels_are_cached_and_keep_unused_bindings() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let k1 = gpu.kernel(&double_desc()).unwrap();
        let k2 = gpu.kernel(&double_desc()).unwrap();
        assert!(std::sync::Arc::ptr_eq(&k1, &k2));

        let n = 130usize;
        let src: Vec<f32> = (0..n).map(|i| i as f32).collect();
        let a = gpu.tensor("src", &[n], &src).unwrap();
        let out = testing::poisoned(gpu, "dst", &[n]);
        let unused = gpu.zeros::<f32>("unused", &[4]);
        let params = avoid_everything::gpu::uniform(gpu, "n", &[n as u32, 0, 0, 0]);
        let d = k1
            .dispatch(
                gpu,
                "double",
                &[a.buffer(), out.buffer(), unused.buffer(), &params],
                [avoid_everything::gpu::groups_for(n, 64), 1, 1],
            )
            .unwrap();
        let ((), used) = counters::count(|| {
            let mut rec = Recorder::new(gpu, "three doubles");
            rec.dispatch(&d);
            rec.dispatch(&d);
            rec.dispatch(&d);
            rec.run().unwrap();
        });
        assert_eq!(
            (used.dispatches, used.passes, used.submits),
            (3, 1, 1),
            "{used}"
        );
        let want: Vec<f32> = src.iter().map(|x| x * 2.0 + 1.0).collect();
        testing::assert_close(
            "double",
            &gpu.read(&out).unwrap(),
            &want,
            testing::Tolerance::EXACT,
        );

        let err = k1
            .dispatch(gpu, "short", &[a.buffer(), out.buffer()], [1, 1, 1])
            .err()
            .unwrap();
        assert!(err.to_string().contains("4 buffers"), "{err}");
        let err = k1
            .dispatch(
                gpu,
                "huge",
                &[a.buffer(), out.buffer(), unused.buffer(), &params],
                [1 << 20, 1, 1],
            )
            .err()
            .unwrap();
        assert!(err.to_string().contains("per dimension"), "{err}");
    });
}

#[test]
fn bad_wgsl_is_an_error_not_a_panic() {
    // WGSL is compiled on the wgpu device only (the host runs each kernel's host function).
    let gpu = testing::wgsl();
    let desc = KernelDesc {
        label: "broken",
        sources: &["@compute @workgroup_size(1) fn main() { let x: f32 = undefined_thing; }"],
        entry: "main",
        bindings: &[],
        constants: vec![],
        host: avoid_everything::gpu::host::no_host_kernel,
    };
    let err = gpu.kernel(&desc).err().expect("bad WGSL must fail");
    assert!(matches!(err, Error::Validation { .. }), "{err}");
    assert!(err.to_string().contains("broken"), "{err}");
    // The device is still usable afterwards.
    let t = gpu.tensor("after", &[2], &[1.0f32, 2.0]).unwrap();
    assert_eq!(gpu.read(&t).unwrap(), vec![1.0, 2.0]);
}

#[test]
fn an_invalid_step_fails_at_submit_with_a_validation_error() {
    testing::each_device(|| {
        // The same buffer bound read-only and read-write in one dispatch conflicts.
        let gpu = testing::gpu();
        let k = gpu.kernel(&double_desc()).unwrap();
        let a = gpu.zeros::<f32>("aliased", &[64]);
        let params = avoid_everything::gpu::uniform(gpu, "n", &[64u32, 0, 0, 0]);
        let made = k.dispatch(
            gpu,
            "aliased",
            &[a.buffer(), a.buffer(), a.buffer(), &params],
            [1, 1, 1],
        );
        let result = made.and_then(|d| {
            let mut rec = Recorder::new(gpu, "aliased step");
            rec.dispatch(&d);
            rec.run()
        });
        let err = result.expect_err("aliasing must be rejected");
        assert!(matches!(err, Error::Validation { .. }), "{err}");
    });
}

#[test]
fn profiler_times_each_labelled_dispatch() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        if !gpu.has_timestamps() {
            let err = Profiler::new(gpu, 4).err().unwrap();
            assert!(matches!(err, Error::Unsupported { .. }));
            return;
        }
        let k = gpu.kernel(&double_desc()).unwrap();
        let n = 1 << 16;
        let a = gpu.zeros::<f32>("a", &[n]);
        let b = gpu.zeros::<f32>("b", &[n]);
        let params = avoid_everything::gpu::uniform(gpu, "n", &[n as u32, 0, 0, 0]);
        let groups = [avoid_everything::gpu::groups_for(n, 64), 1, 1];
        let first = k
            .dispatch(
                gpu,
                "first",
                &[a.buffer(), b.buffer(), a.buffer(), &params],
                groups,
            )
            .unwrap();
        let second = k
            .dispatch(
                gpu,
                "second",
                &[b.buffer(), a.buffer(), b.buffer(), &params],
                groups,
            )
            .unwrap();
        let mut profiler = Profiler::new(gpu, 8).unwrap();
        let mut rec = Recorder::profiled(gpu, "profiled", &mut profiler);
        rec.dispatch(&first);
        rec.dispatch(&second);
        rec.dispatch(&first);
        rec.run().unwrap();
        let report = profiler.report(gpu).unwrap();
        let labels: Vec<_> = report
            .entries
            .iter()
            .map(|e| (e.label.as_str(), e.calls))
            .collect();
        assert_eq!(labels, vec![("first", 2), ("second", 1)]);
        assert!(report.entries.iter().all(|e| e.total_ns > 0.0), "{report}");
        assert!(report.to_string().contains("| first | 2 |"));
    });
}

#[test]
fn choosing_a_gpu_where_none_exists_names_what_was_looked_for() {
    match Gpu::new(AdapterChoice::Gpu) {
        Ok(gpu) => assert!(!gpu.is_software(), "--adapter gpu gave a CPU adapter"),
        Err(err) => {
            let text = err.to_string();
            assert!(matches!(err, Error::NoAdapter { .. }), "{text}");
            assert!(
                text.contains("hardware GPU") && text.contains("mesa-vulkan-drivers"),
                "{text}"
            );
        }
    }
}

#[test]
fn the_software_choice_gives_a_cpu_adapter() {
    match Gpu::new(AdapterChoice::Software) {
        Ok(gpu) => {
            assert!(gpu.is_software());
            if std::env::var_os("WGPU_BACKEND").is_none() {
                assert_eq!(gpu.adapter_info().backend, wgpu::Backend::Vulkan);
            }
        }
        // Without lavapipe the error must say how to install it.
        Err(err) => assert!(err.to_string().contains("install"), "{err}"),
    }
}

#[test]
fn a_step_reads_several_tensors_with_one_submit_and_one_map() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let k = gpu.kernel(&double_desc()).unwrap();
        let n = 300usize;
        let src: Vec<f32> = (0..n).map(|i| i as f32 * 0.5).collect();
        let a = gpu.tensor("src", &[n], &src).unwrap();
        let out = testing::poisoned(gpu, "dst", &[n]);
        let ints = gpu.tensor("ints", &[3], &[7u32, 8, 9]).unwrap();
        let params = avoid_everything::gpu::uniform(gpu, "n", &[n as u32, 0, 0, 0]);
        let d = k
            .dispatch(
                gpu,
                "double",
                &[a.buffer(), out.buffer(), a.buffer(), &params],
                [avoid_everything::gpu::groups_for(n, 64), 1, 1],
            )
            .unwrap();
        let mut rb = Readback::new();
        let (readout, used) = counters::count(|| {
            let mut rec = Recorder::new(gpu, "step with reads");
            rec.dispatch(&d);
            let t_out = rec.read(&out);
            let t_ints = rec.read(&ints);
            let t_src = rec.read(&a);
            let r = rec.run_and_read(&mut rb).unwrap();
            (r.get(&t_out), r.get(&t_ints), r.get(&t_src))
        });
        assert_eq!((used.submits, used.readbacks), (1, 1), "{used}");
        let want: Vec<f32> = src.iter().map(|x| x * 2.0 + 1.0).collect();
        assert_eq!(readout.0, want);
        assert_eq!(readout.1, vec![7, 8, 9]);
        assert_eq!(readout.2, src);
    });
}

#[test]
fn the_cpu_choice_is_the_host_device_and_auto_never_takes_lavapipe() {
    let host = Gpu::new(AdapterChoice::Cpu).unwrap();
    assert!(host.is_host() && host.is_software());
    assert!(
        host.adapter_info().name.contains("host CPU"),
        "{}",
        host.adapter_info().name
    );
    assert!(
        host.has_timestamps(),
        "the host times dispatches by the wall clock"
    );
    let auto = Gpu::new(AdapterChoice::Auto).unwrap();
    assert!(
        auto.is_host() || !auto.is_software(),
        "auto must take a hardware GPU or the host, got {}",
        auto.adapter_info().name
    );
}

#[test]
fn a_buffer_of_the_other_device_is_a_typed_error() {
    let (wgsl, host) = (testing::wgsl(), testing::host());
    let k = wgsl.kernel(&double_desc()).unwrap();
    let on_host = host.zeros::<f32>("host tensor", &[4]);
    let on_wgsl = wgsl.zeros::<f32>("wgpu tensor", &[4]);
    let params = avoid_everything::gpu::uniform(wgsl, "n", &[4u32, 0, 0, 0]);
    let err = k
        .dispatch(
            wgsl,
            "mixed",
            &[
                on_host.buffer(),
                on_wgsl.buffer(),
                on_wgsl.buffer(),
                &params,
            ],
            [1, 1, 1],
        )
        .err()
        .expect("a host buffer cannot be bound on wgpu");
    assert!(err.to_string().contains("another device"), "{err}");
    let mut rec = Recorder::new(host, "mixed copy");
    rec.copy(&on_wgsl, &on_host).unwrap();
    let err = rec
        .run()
        .expect_err("a copy across devices must fail at submit");
    assert!(err.to_string().contains("another device"), "{err}");
}

#[test]
fn writes_before_submit_are_seen_by_the_whole_step_on_both_devices() {
    // wgpu orders queue writes before the next submit, whenever the step's
    // dispatches were recorded; the host recorder keeps that order too.
    testing::each_device(|| {
        let gpu = testing::gpu();
        let k = gpu.kernel(&double_desc()).unwrap();
        let src = gpu.tensor("src", &[4], &[1.0f32; 4]).unwrap();
        let mid = testing::poisoned(gpu, "mid", &[4]);
        let out = testing::poisoned(gpu, "out", &[4]);
        let params = avoid_everything::gpu::uniform(gpu, "n", &[4u32, 0, 0, 0]);
        let first = k
            .dispatch(
                gpu,
                "first",
                &[src.buffer(), mid.buffer(), src.buffer(), &params],
                [1, 1, 1],
            )
            .unwrap();
        let second = k
            .dispatch(
                gpu,
                "second",
                &[mid.buffer(), out.buffer(), mid.buffer(), &params],
                [1, 1, 1],
            )
            .unwrap();
        let mut rec = Recorder::new(gpu, "ordered");
        rec.dispatch(&first);
        rec.clear(&src);
        rec.dispatch(&first);
        rec.dispatch(&second);
        gpu.write(&src, &[3.0f32; 4]).unwrap();
        rec.run().unwrap();
        // The write lands before the step: first sees 3 → 7 … then the clear → 1, then 3.
        assert_eq!(gpu.read(&mid).unwrap(), vec![1.0; 4]);
        assert_eq!(gpu.read(&out).unwrap(), vec![3.0; 4]);
    });
}
