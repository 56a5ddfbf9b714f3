//! MπNets on the GPU against the PyTorch reference (tools/reference/
//! mpinets_reference.py, written from the spec), stage by stage on the
//! committed small fixture (and a full-size one when AVOID_MPINETS_FULL_FIXTURE
//! names it). Indices exactly; the neighbour lists as pointnet2_ops pads them
//! (unused slots repeat the first). Floats within 1e-5 abs + 1e-5 rel: a
//! reordered f32 computation (1/r folded into the weights, GroupNorm in f32);
//! a wrong column order, slope or group split errs by far more.

use avoid_everything::gpu::Recorder;
use avoid_everything::model::ball_query::EMPTY;
use avoid_everything::model::mpinets::{MpiNets, MpiNetsWeights};
use avoid_everything::testing::{self, Tolerance};
use safetensors::SafeTensors;

const TOL: Tolerance = Tolerance {
    abs: 1e-5,
    rel: 1e-5,
};

struct Fixture(Vec<u8>);

impl Fixture {
    fn st(&self) -> SafeTensors<'_> {
        SafeTensors::deserialize(&self.0).unwrap()
    }
    fn f32(&self, name: &str) -> Vec<f32> {
        let st = self.st();
        let t = st.tensor(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        bytemuck::pod_collect_to_vec(t.data())
    }
    fn u32(&self, name: &str) -> Vec<u32> {
        let v: Vec<i64> = bytemuck::pod_collect_to_vec(self.st().tensor(name).unwrap().data());
        v.into_iter().map(|x| x as u32).collect()
    }
    fn weights(&self) -> MpiNetsWeights {
        testing::Fixture {
            bytes: self.0.clone(),
        }
        .mpinets_weights()
    }
}

fn check(fixture: &Fixture) {
    let gpu = testing::gpu();
    let w = fixture.weights();
    let c = w.config.clone();
    let xyz = fixture.f32("xyz");
    let batch = xyz.len() / (c.points() * 4);
    let model = MpiNets::new(gpu, &w, batch).unwrap();
    gpu.write(&model.cloud, &xyz).unwrap();
    gpu.write(&model.q, &fixture.f32("q")).unwrap();
    let mut rec = Recorder::new(gpu, "mpinets");
    model.record(&mut rec).unwrap();
    rec.run().unwrap();

    let close = |what: &str, got: &[f32], name: &str| {
        testing::assert_close(what, got, &fixture.f32(name), TOL);
    };
    for i in 0..2 {
        let s = format!("stage.sa{}", i + 1);
        let lists = model.sampling.read_level(gpu, i).unwrap();
        assert_eq!(
            lists.idx,
            fixture.u32(&format!("{s}.idx")),
            "SA{} FPS indices",
            i + 1
        );
        assert_eq!(
            lists.count,
            fixture.u32(&format!("{s}.count")),
            "SA{} counts",
            i + 1
        );
        // pointnet2_ops repeats the first neighbour in the unused slots.
        let slots = c.max_neighbours;
        let padded: Vec<u32> = lists
            .nbr
            .chunks(slots)
            .flat_map(|row| {
                row.iter()
                    .map(|&j| if j == EMPTY { row[0] } else { j })
                    .collect::<Vec<_>>()
            })
            .collect();
        assert_eq!(
            padded,
            fixture.u32(&format!("{s}.nbr")),
            "SA{} neighbours",
            i + 1
        );
        let centres: Vec<f32> = gpu
            .read(&model.sampling.centres[i])
            .unwrap()
            .chunks(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect();
        assert_eq!(
            centres,
            fixture.f32(&format!("{s}.pos")),
            "SA{} centres",
            i + 1
        );
        close(
            &format!("SA{} features", i + 1),
            &gpu.read(&model.sa[i].features).unwrap(),
            &format!("{s}.features"),
        );
    }
    close(
        "SA3 features",
        &gpu.read(&model.sa[2].features).unwrap(),
        "stage.sa3.features",
    );
    let fusion = gpu.read(&model.fusion).unwrap();
    let width = c.decoder[0];
    let pc: Vec<f32> = fusion
        .chunks(width)
        .flat_map(|r| r[..c.fc[3]].to_vec())
        .collect();
    let joint: Vec<f32> = fusion
        .chunks(width)
        .flat_map(|r| r[c.fc[3]..].to_vec())
        .collect();
    close("pc code", &pc, "stage.pc_code");
    close("joint code", &joint, "stage.joint_code");
    close("delta q", &gpu.read(&model.delta).unwrap(), "stage.delta_q");
}

#[test]
fn mpinets_matches_the_pytorch_reference_stage_by_stage() {
    testing::each_device(|| {
        let bytes = std::fs::read(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/assets/fixtures/mpinets_small.safetensors"
        ))
        .unwrap();
        check(&Fixture(bytes));
        // The full-size fixture (~80 MB, `tools/reference/mpinets_reference.py --config full`)
        // is not committed; it runs when named.
        if let Some(path) = std::env::var_os("AVOID_MPINETS_FULL_FIXTURE") {
            check(&Fixture(std::fs::read(path).unwrap()));
        }
    });
}
