//! MπNets' point-cloud encoder for training: the inputs the SA layers read
//! (positions scaled by 1/r, the label column) and the three SA layers —
//! SA1 and SA2 on the sampling's levels, SA3 grouping all SA2 centres
//! around the origin on absolute positions.

use super::official::Registry;
use super::Step;
use crate::error::Result;
use crate::gpu::gemm::{Gemm, GemmSpec};
use crate::gpu::{Gpu, GpuTensor};
use crate::model::mpinets::{MpiNetsConfig, MpiNetsWeights};
use crate::model::sampling::Sampling;
use crate::train::sa::{SaInputs, SaKind, SaLayerTrain, SaShape};

/// What the SA layers read besides the sampling: SA1's and SA2's sources
/// and centres scaled by 1/r (pointnet2_ops divides the relative positions
/// by r; scaling the positions keeps the position weights in the official
/// units), and SA1's feature, the label column.
pub(super) struct Prepared {
    /// SA1 sources, SA1 centres, SA2 sources, SA2 centres.
    pub geometry: [GpuTensor<f32>; 4],
    pub labels: GpuTensor<f32>,
    /// The GEMMs that make them, as one step.
    pub step: Step,
    /// The constant GEMM operands (diagonal scales, the label picker) and
    /// handles of the outputs.
    pub keep: Vec<GpuTensor<f32>>,
}

fn diag_scale(s: f32) -> Vec<f32> {
    let mut m = vec![0.0f32; 16];
    for a in 0..3 {
        m[a * 4 + a] = s;
    }
    m[15] = 1.0;
    m
}

pub(super) fn prepare(
    gpu: &Gpu,
    c: &MpiNetsConfig,
    batch: usize,
    cloud: &GpuTensor<f32>,
    sampling: &Sampling,
) -> Result<Prepared> {
    let (n, k) = (c.points(), c.sa_centres);
    let mut keep = Vec::new();
    let mut prep: Vec<Gemm> = Vec::new();
    let mut scaled =
        |src: &GpuTensor<f32>, rows: usize, s: f32, what: &str| -> Result<GpuTensor<f32>> {
            let m = gpu.tensor("diag", &[4, 4], &diag_scale(s))?;
            let out = gpu.zeros::<f32>(what, &[rows, 4]);
            prep.push(Gemm::new(
                gpu,
                GemmSpec::new(rows, 4, 4),
                src,
                &m,
                None,
                &out,
            )?);
            keep.push(m);
            Ok(out)
        };
    let (r1, r2) = (1.0 / c.sa_radii[0], 1.0 / c.sa_radii[1]);
    let geometry = [
        scaled(cloud, batch * n, r1, "SA1 sources / r")?,
        scaled(&sampling.centres[0], batch * k[0], r1, "SA1 centres / r")?,
        scaled(&sampling.centres[0], batch * k[0], r2, "SA2 sources / r")?,
        scaled(&sampling.centres[1], batch * k[1], r2, "SA2 centres / r")?,
    ];
    let pick = gpu.tensor("label column", &[4, 1], &[0.0, 0.0, 0.0, 1.0])?;
    let labels = gpu.zeros::<f32>("labels", &[batch * n]);
    prep.push(Gemm::new(
        gpu,
        GemmSpec::new(batch * n, 4, 1),
        cloud,
        &pick,
        None,
        &labels,
    )?);
    keep.push(pick);
    keep.extend(geometry.iter().map(|g| g.clone_handle()));
    Ok(Prepared {
        geometry,
        labels,
        step: Box::new(move |rec| {
            for gm in &prep {
                gm.record(rec);
            }
        }),
        keep,
    })
}

/// The SA layers, their parameters registered in `reg` (the official
/// order), and the level-count buffers of SA1 and SA2. Each layer reads the
/// stage before in place and writes its input gradient into that layer's dout.
pub(super) fn sa_layers(
    reg: &mut Registry<'_>,
    w: &MpiNetsWeights,
    batch: usize,
    sampling: &Sampling,
    inputs: &Prepared,
) -> Result<(Vec<SaLayerTrain>, Vec<GpuTensor<u32>>)> {
    let gpu = reg.gpu;
    let c = &w.config;
    let k = c.sa_centres;
    let mut sa: Vec<SaLayerTrain> = Vec::new();
    let mut counts = Vec::new();
    let origin = gpu.zeros::<f32>("group-all centre", &[batch, 4]);
    let all: Vec<u32> = (0..batch).flat_map(|_| 0..k[1] as u32).collect();
    let all = gpu.tensor("group-all neighbours", &[batch * k[1]], &all)?;
    let all_count = gpu.filled("group-all counts", &[batch], k[1] as u32)?;
    for i in 0..3 {
        let ch = c.sa_channels[i];
        let cin = ch[0] - 3;
        let name = |l: usize| format!("point_cloud_encoder.SA_modules.{i}.mlps.0.{}", 2 * l);
        // The first conv's input is [xyz (3), features]: W_pos, then W₁ₓ.
        let (first, b1) = reg.linear(&name(0), w, &[3, cin], true)?;
        let (w2, b2) = reg.linear(&name(1), w, &[ch[1]], true)?;
        let (w3, b3) = reg.linear(&name(2), w, &[ch[2]], true)?;
        let ids = [first[1], first[0], b1, w2[0], b2, w3[0], b3];
        let values: Vec<Vec<f32>> = ids
            .iter()
            .map(|&id| gpu.read(&reg.params[id]))
            .collect::<Result<_>>()?;
        let widths = [cin, ch[1], ch[2], ch[3]];
        let x = sa.last().map(|prev| &prev.out);
        let dx = sa.last().map(|prev| &prev.dout);
        let layer = if i < 2 {
            let lv = &sampling.levels[i];
            counts.push(gpu.zeros::<u32>("level counts", &[batch * lv.k]));
            let shape = SaShape {
                batch,
                n: lv.n,
                k: lv.k,
                slots: sampling.max_neighbours,
                widths,
                nbr_offset: lv.nbr_offset,
                kind: SaKind::MpiNets,
            };
            let io = SaInputs {
                pos: &inputs.geometry[2 * i],
                centres: &inputs.geometry[2 * i + 1],
                nbr: &sampling.nbr,
                counts: &counts[i],
                x: Some(x.unwrap_or(&inputs.labels)),
                dx,
            };
            SaLayerTrain::new(gpu, shape, &values, io)?
        } else {
            let shape = SaShape {
                batch,
                n: k[1],
                k: 1,
                slots: k[1],
                widths,
                nbr_offset: 0,
                kind: SaKind::MpiNets,
            };
            let io = SaInputs {
                pos: &sampling.centres[1],
                centres: &origin,
                nbr: &all,
                counts: &all_count,
                x,
                dx,
            };
            SaLayerTrain::new(gpu, shape, &values, io)?
        };
        // The layer holds its own parameter tensors: point the registry at them.
        for (slot, &id) in ids.iter().enumerate() {
            reg.params[id] = layer.params[slot].clone_handle();
            reg.grads[id] = layer.grads[slot].clone_handle();
        }
        sa.push(layer);
    }
    Ok((sa, counts))
}
