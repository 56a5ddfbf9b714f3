//! `avoid infer` on the official forward arguments: the small reference
//! fixture's inputs through weights saved as an official state dict (no
//! config: it is inferred from the shapes) reproduce the reference's Δq̃.

mod common;

use avoid_everything::model::any::ModelWeights;
use avoid_everything::model::fps::FpsStart;
use std::collections::BTreeMap;
use std::process::Command;

use avoid_everything::model::infer::infer;
use avoid_everything::model::weights::MpiFormerWeights;
use avoid_everything::testing::{self, Tolerance};
use safetensors::SafeTensors;

const FIXTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/assets/fixtures/mpiformer_small.safetensors"
);

/// The fixture's weights as an official state dict: `mpiformer.` names, a
/// BatchNorm counter, no config.
fn official_state_dict(fixture: &[u8]) -> Vec<u8> {
    let st = SafeTensors::deserialize(fixture).unwrap();
    let mut owned: BTreeMap<String, (safetensors::Dtype, Vec<usize>, Vec<u8>)> = BTreeMap::new();
    for name in st.names() {
        if let Some(short) = name.strip_prefix("w.") {
            let t = st.tensor(name).unwrap();
            owned.insert(
                format!("mpiformer.{short}"),
                (t.dtype(), t.shape().to_vec(), t.data().to_vec()),
            );
        }
    }
    owned.insert("mpiformer.point_cloud_embedder.sa1_module.conv.local_nn.norms.0.module.num_batches_tracked".into(), (safetensors::Dtype::I64, vec![], 7i64.to_le_bytes().to_vec()));
    let views: Vec<_> = owned
        .iter()
        .map(|(n, (d, s, b))| {
            (
                n.clone(),
                safetensors::tensor::TensorView::new(*d, s.clone(), b).unwrap(),
            )
        })
        .collect();
    safetensors::serialize(views, None).unwrap()
}

#[test]
fn infer_reproduces_the_reference_from_an_official_state_dict() {
    let gpu = testing::gpu();
    let fixture = std::fs::read(FIXTURE).unwrap();
    let w = MpiFormerWeights::from_safetensors(&official_state_dict(&fixture), None).unwrap();
    assert_eq!(
        (
            w.config.d_model,
            w.config.n_layers,
            w.config.ff_width,
            w.config.robot_points
        ),
        (64, 2, 256, 256)
    );
    let delta_of = |start| {
        let out = infer(gpu, &ModelWeights::MpiFormer(w.clone()), &fixture, start).unwrap();
        let got = SafeTensors::deserialize(&out).unwrap();
        bytemuck::pod_collect_to_vec::<u8, f32>(got.tensor("delta_q").unwrap().data())
    };
    let delta = delta_of(FpsStart::First);
    // A seeded random start (the official default) samples other centres: a
    // different output, the same for the same seed.
    let seeded = delta_of(FpsStart::Seeded(5));
    assert_ne!(seeded, delta);
    assert_eq!(seeded, delta_of(FpsStart::Seeded(5)));
    let st = SafeTensors::deserialize(&fixture).unwrap();
    let want: Vec<f32> = bytemuck::pod_collect_to_vec(st.tensor("stage.delta_q").unwrap().data());
    testing::assert_close(
        "delta_q",
        &delta,
        &want,
        Tolerance {
            abs: 1e-5,
            rel: 1e-5,
        },
    );
}

#[test]
fn strict_loading_names_what_is_wrong() {
    let fixture = std::fs::read(FIXTURE).unwrap();
    let good = official_state_dict(&fixture);
    let st = SafeTensors::deserialize(&good).unwrap();
    let rebuild = |skip: &str, extra: Option<(&str, Vec<usize>)>| {
        let mut views: Vec<(String, safetensors::tensor::TensorView)> = st
            .names()
            .into_iter()
            .filter(|n| *n != skip)
            .map(|n| (n.to_string(), st.tensor(n).unwrap()))
            .collect();
        let zeros = vec![0u8; 4 * 64];
        if let Some((name, shape)) = extra {
            let len = 4 * shape.iter().product::<usize>();
            views.push((
                name.to_string(),
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape, &zeros[..len])
                    .unwrap(),
            ));
        }
        safetensors::serialize(views, None).unwrap()
    };
    let err =
        MpiFormerWeights::from_safetensors(&rebuild("mpiformer.encoder.norm.bias", None), None)
            .unwrap_err();
    assert!(
        err.to_string().contains("missing tensor encoder.norm.bias"),
        "{err}"
    );
    let err = MpiFormerWeights::from_safetensors(
        &rebuild("", Some(("mpiformer.encoder.extra", vec![3]))),
        None,
    )
    .unwrap_err();
    assert!(
        err.to_string().contains("unexpected tensor encoder.extra"),
        "{err}"
    );
    let err = MpiFormerWeights::from_safetensors(
        &rebuild(
            "mpiformer.action_decoder.bias",
            Some(("mpiformer.action_decoder.bias", vec![6])),
        ),
        None,
    )
    .unwrap_err();
    assert!(
        err.to_string()
            .contains("action_decoder.bias has shape [6]"),
        "{err}"
    );
    let err = MpiFormerWeights::from_safetensors(&good[..good.len() / 3], None).unwrap_err();
    assert!(err.to_string().contains("MπFormer weights"), "{err}");
    // Heads that do not divide d_model are refused.
    assert!(MpiFormerWeights::from_safetensors(&good, Some(7)).is_err());
}

#[test]
fn the_cli_writes_delta_q_and_names_a_missing_key() {
    let dir_tmp = common::TempDir::new("infer");
    let dir = dir_tmp.path().to_path_buf();
    let fixture = std::fs::read(FIXTURE).unwrap();
    std::fs::write(dir.join("w.safetensors"), official_state_dict(&fixture)).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_avoid"))
        .args(["infer", "-q", "--weights"])
        .arg(dir.join("w.safetensors"))
        .arg("--input")
        .arg(FIXTURE)
        .arg("--out")
        .arg(dir.join("out.safetensors"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bytes = std::fs::read(dir.join("out.safetensors")).unwrap();
    assert_eq!(
        SafeTensors::deserialize(&bytes)
            .unwrap()
            .tensor("delta_q")
            .unwrap()
            .shape(),
        &[2, 7]
    );
    // An observation without q.
    let st = SafeTensors::deserialize(&fixture).unwrap();
    let views: Vec<_> = ["point_cloud", "point_cloud_labels", "bounds"]
        .iter()
        .map(|n| (n.to_string(), st.tensor(n).unwrap()))
        .collect();
    std::fs::write(
        dir.join("no_q.safetensors"),
        safetensors::serialize(views, None).unwrap(),
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_avoid"))
        .args(["infer", "-q", "--weights"])
        .arg(dir.join("w.safetensors"))
        .arg("--input")
        .arg(dir.join("no_q.safetensors"))
        .arg("--out")
        .arg(dir.join("never.safetensors"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("missing key \"q\""),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        !dir.join("never.safetensors").exists(),
        "nothing is written on failure"
    );
}

/// The fixture's observation with `bounds` replaced.
fn with_bounds(fixture: &[u8], bounds: [f32; 6]) -> Vec<u8> {
    let st = SafeTensors::deserialize(fixture).unwrap();
    let b = safetensors::tensor::TensorView::new(
        safetensors::Dtype::F32,
        vec![2, 3],
        bytemuck::cast_slice(&bounds),
    )
    .unwrap();
    let mut views: Vec<_> = ["point_cloud", "point_cloud_labels", "q"]
        .iter()
        .map(|n| (n.to_string(), st.tensor(n).unwrap()))
        .collect();
    views.push(("bounds".to_string(), b));
    safetensors::serialize(views, None).unwrap()
}

#[test]
fn empty_or_inverted_bounds_are_refused_not_turned_into_nan() {
    let gpu = testing::gpu();
    let fixture = std::fs::read(FIXTURE).unwrap();
    let w = ModelWeights::MpiFormer(
        MpiFormerWeights::from_safetensors(&official_state_dict(&fixture), None).unwrap(),
    );
    let good = with_bounds(&fixture, [-1.5, -1.5, -0.1, 1.5, 1.5, 1.5]);
    assert!(infer(gpu, &w, &good, FpsStart::First).is_ok());
    for (bounds, axis) in [
        ([-1.5, -1.5, -0.1, 1.5, 1.5, -0.1], "axis z"),
        ([1.5, -1.5, -0.1, -1.5, 1.5, 1.5], "axis x"),
    ] {
        let err = infer(gpu, &w, &with_bounds(&fixture, bounds), FpsStart::First).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("bounds") && msg.contains(axis), "{msg}");
    }
}
