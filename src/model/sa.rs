//! A set-abstraction layer of MπFormer's PointNet++ encoder (spec-models
//! §1.2.2): for each edge j → i of the ball query the MLP
//! Lin–BN–ReLU–Lin–BN–ReLU–Lin of [x_j, pos_j − pos_i], then the max over the
//! edges. The centres and neighbour lists come from `model::sampling`.
//!
//! On the GPU the BatchNorms (eval mode) are folded into the Linears, and the
//! first Linear is split into a per-source GEMM over the features x_j and the
//! position part (pos_j − pos_i)·W_pos, three multiply-adds per output that
//! edge_hidden does itself; so only layers 2 and 3 run per edge: the source
//! GEMM, edge_offsets, edge_hidden, two GEMMs per edge, max_pool (the kernels
//! are `ops::sa::packed`). The edges are packed: only a centre's real
//! neighbours become rows, and the per-edge GEMMs read their row count from
//! the device (most of SA1's 64 slots are empty on a real cloud).
//! `cpu::set_abstraction` is the plain, unfolded reference.

use rand::Rng;

use crate::error::{Error, Result};
use crate::gpu::gemm::{Activation, Gemm, GemmSpec, Operand};
use crate::gpu::{Dispatch, Gpu, GpuTensor, Recorder};
use crate::model::sampling::{Level, Sampling};
use crate::ops::sa::packed::{
    edge_hidden_packed, edge_offsets, max_pool_packed, Counts, EdgeInputs, OffsetsLayout,
};
use crate::ops::sa::EdgeChunk;

/// torch.nn.BatchNorm1d's default.
pub const BN_EPS: f64 = 1e-5;

#[derive(Clone, Debug, PartialEq)]
pub struct Linear {
    /// [out, in], row-major (PyTorch's layout).
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
    pub inputs: usize,
    pub outputs: usize,
}

#[derive(Clone, Debug, PartialEq)]
pub struct BatchNorm {
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
    pub running_mean: Vec<f32>,
    pub running_var: Vec<f32>,
}

/// PyG `MLP([c0, c1, c2, c3])`: three Linears, BatchNorms after the first two.
#[derive(Clone, Debug, PartialEq)]
pub struct SaWeights {
    pub lins: [Linear; 3],
    pub norms: [BatchNorm; 2],
}

impl Linear {
    pub fn random(rng: &mut impl Rng, inputs: usize, outputs: usize) -> Self {
        // torch.nn.Linear's init range, U(±1/√fan_in).
        let bound = 1.0 / (inputs as f32).sqrt();
        Linear {
            weight: (0..inputs * outputs)
                .map(|_| rng.random_range(-bound..bound))
                .collect(),
            bias: (0..outputs)
                .map(|_| rng.random_range(-bound..bound))
                .collect(),
            inputs,
            outputs,
        }
    }

    /// Wᵀ, [in, out] row-major (what the GEMMs read as B).
    pub fn transposed(&self) -> Vec<f32> {
        let mut t = vec![0.0; self.weight.len()];
        for o in 0..self.outputs {
            for i in 0..self.inputs {
                t[i * self.outputs + o] = self.weight[o * self.inputs + i];
            }
        }
        t
    }

    /// This Linear followed by `bn` in eval mode, as one Linear:
    /// W' = s·W, b' = s·(b − mean) + β with s = γ/√(var + eps).
    pub fn fold(&self, bn: &BatchNorm) -> Linear {
        let mut out = self.clone();
        for o in 0..self.outputs {
            let s = bn.weight[o] as f64 / (bn.running_var[o] as f64 + BN_EPS).sqrt();
            for i in 0..self.inputs {
                out.weight[o * self.inputs + i] =
                    (self.weight[o * self.inputs + i] as f64 * s) as f32;
            }
            out.bias[o] =
                ((self.bias[o] as f64 - bn.running_mean[o] as f64) * s + bn.bias[o] as f64) as f32;
        }
        out
    }
}

impl BatchNorm {
    pub fn random(rng: &mut impl Rng, n: usize) -> Self {
        BatchNorm {
            weight: (0..n).map(|_| rng.random_range(0.5..1.5)).collect(),
            bias: (0..n).map(|_| rng.random_range(-0.2..0.2)).collect(),
            running_mean: (0..n).map(|_| rng.random_range(-0.3..0.3)).collect(),
            running_var: (0..n).map(|_| rng.random_range(0.5..2.0)).collect(),
        }
    }
}

impl SaWeights {
    /// Random weights for channels [c0, c1, c2, c3] (c0 = features + 3).
    pub fn random(rng: &mut impl Rng, c: [usize; 4]) -> Self {
        SaWeights {
            lins: [
                Linear::random(rng, c[0], c[1]),
                Linear::random(rng, c[1], c[2]),
                Linear::random(rng, c[2], c[3]),
            ],
            norms: [BatchNorm::random(rng, c[1]), BatchNorm::random(rng, c[2])],
        }
    }
    pub fn in_features(&self) -> usize {
        self.lins[0].inputs - 3
    }
    pub fn out_features(&self) -> usize {
        self.lins[2].outputs
    }
}

/// One layer bound to sampling level `level`: sources `pos` [B, n, 4] and
/// their features `x` [B, n, C_in] in, `features` [B, k, C_out] out (the
/// centres are the sampling level's).
pub struct SaLayer {
    pub batch: usize,
    /// Sources and centres per example.
    pub n: usize,
    pub k: usize,
    pub features: GpuTensor<f32>,
    steps: Vec<Step>,
    _keep: Vec<GpuTensor<f32>>,
    /// Per edge chunk: its offsets (`OffsetsLayout`), where its edge count is
    /// in them, and the steps of its two per-edge GEMMs.
    chunks: Vec<(GpuTensor<u32>, usize, [usize; 2])>,
    /// Neighbour slots of the whole batch (B·k·S).
    slots: usize,
}

/// A layer's edges in the step last run: the real ones and the slots.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EdgeCount {
    pub real: u64,
    pub slots: u64,
}

/// One recorded step of the layer, in order.
enum Step {
    Dispatch(Dispatch),
    Gemm(Gemm),
}

/// How a layer's MLP is wired.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SaSpec {
    /// After the first two Linears.
    pub hidden: Activation,
    /// After the third, before the max.
    pub last: Activation,
    /// The relative positions are multiplied by this (MπNets: 1/r).
    pub pos_scale: f32,
    /// The first Linear's input is [xyz, features] (MπNets) rather than
    /// [features, xyz] (MπFormer).
    pub xyz_first: bool,
}

impl SaSpec {
    /// PointNetConv with PyG's MLP: [x_j, pos_j − pos_i], ReLU, ReLU, plain.
    pub const MPIFORMER: SaSpec = SaSpec {
        hidden: Activation::Relu,
        last: Activation::None,
        pos_scale: 1.0,
        xyz_first: false,
    };

    /// pointnet2_ops' PointnetSAModule: [(p_j − c_i)/r, x_j], LeakyReLU(0.01) after each.
    pub fn mpinets(radius: f32) -> SaSpec {
        SaSpec {
            hidden: Activation::LeakyRelu,
            last: Activation::LeakyRelu,
            pos_scale: 1.0 / radius,
            xyz_first: true,
        }
    }
}

/// Where a layer's edges come from: `k` centres [B, k, 4] per example over
/// `n` sources, each with `slots` neighbour slots in `nbr` from `nbr_offset`
/// of which the first `count[count_offset + centre]` are real.
#[derive(Clone, Copy)]
pub struct SaGeometry<'a> {
    pub batch: usize,
    pub n: usize,
    pub k: usize,
    pub slots: usize,
    pub centres: &'a GpuTensor<f32>,
    pub nbr: &'a GpuTensor<u32>,
    pub nbr_offset: usize,
    pub count: &'a GpuTensor<u32>,
    pub count_offset: usize,
}

impl<'a> SaGeometry<'a> {
    /// Level `level` of a sampling hierarchy.
    pub fn level(sampling: &'a Sampling, level: usize) -> Result<Self> {
        let lv: Level = *sampling.levels.get(level).ok_or_else(|| {
            Error::invalid("SA sampling level", format!("{level} does not exist"))
        })?;
        Ok(SaGeometry {
            batch: sampling.batch,
            n: lv.n,
            k: lv.k,
            slots: sampling.max_neighbours,
            centres: &sampling.centres[level],
            nbr: &sampling.nbr,
            nbr_offset: lv.nbr_offset,
            count: &sampling.count,
            count_offset: lv.count_offset,
        })
    }
}

impl SaWeights {
    /// The three Linears with the BatchNorms folded in.
    pub fn folded(&self) -> [Linear; 3] {
        [
            self.lins[0].fold(&self.norms[0]),
            self.lins[1].fold(&self.norms[1]),
            self.lins[2].clone(),
        ]
    }
}

impl SaLayer {
    /// MπFormer's layer on sampling level `level` of `sampling`, whose sources
    /// are `pos` with features `x`. The per-edge stage runs in chunks of
    /// examples whose widest edge buffer fits `max_edge_bytes` (default: the
    /// adapter's storage-binding limit).
    pub fn new(
        gpu: &Gpu,
        w: &SaWeights,
        sampling: &Sampling,
        level: usize,
        pos: &GpuTensor<f32>,
        x: &GpuTensor<f32>,
        max_edge_bytes: Option<u64>,
    ) -> Result<Self> {
        let geometry = SaGeometry::level(sampling, level)?;
        SaLayer::build(
            gpu,
            &w.folded(),
            SaSpec::MPIFORMER,
            geometry,
            pos,
            (x, None),
            max_edge_bytes,
        )
    }

    /// A layer of any wiring: Linears `lins` (normalisation folded), the
    /// sources `pos` [B, n, 4], their features `x` — contiguous [B, n, C_in],
    /// or the view `x.1` into another buffer (MπNets' label column of the cloud).
    pub fn build(
        gpu: &Gpu,
        lins: &[Linear; 3],
        spec: SaSpec,
        g: SaGeometry,
        pos: &GpuTensor<f32>,
        x: (&GpuTensor<f32>, Option<Operand>),
        max_edge_bytes: Option<u64>,
    ) -> Result<Self> {
        let (batch, n, k, s) = (g.batch, g.n, g.k, g.slots);
        let (x, x_view) = x;
        let (c_in, h1, h2, c_out) = (
            lins[0].inputs - 3,
            lins[0].outputs,
            lins[1].outputs,
            lins[2].outputs,
        );
        if [h1, h2, c_out].iter().any(|c| c % 4 != 0) {
            return Err(Error::invalid(
                "SA widths",
                format!("hidden and output widths must be multiples of 4, got {h1}, {h2}, {c_out}"),
            ));
        }
        let x_fits = match x_view {
            None => x.len() == batch * n * c_in,
            Some(v) => {
                x.len() > v.offset + (batch * n - 1) * v.row_stride + (c_in - 1) * v.col_stride
            }
        };
        if !x_fits || pos.len() != batch * n * 4 || g.centres.len() < batch * k * 4 {
            return Err(Error::shape(
                "SA inputs",
                format!(
                    "x [{batch}, {n}, {c_in}], pos [{batch}, {n}, 4], centres [{batch}, {k}, 4]"
                ),
                format!("{}, {} and {} floats", x.len(), pos.len(), g.centres.len()),
            ));
        }
        // Examples per edge chunk: the widest per-edge buffer must fit one binding.
        let limit = max_edge_bytes.unwrap_or(gpu.limits().max_storage_buffer_binding_size);
        let per_example = (k * s * h1.max(h2).max(c_out) * 4) as u64;
        let chunk = ((limit / per_example.max(1)) as usize).clamp(1, batch);
        let (bn, be) = (batch * n, chunk * k * s);
        let features = gpu.zeros::<f32>("sa features", &[batch, k, c_out]);

        // The first Linear split into feature and position rows of Wᵀ [3 + c_in, h1].
        let [l1, l2, l3] = lins;
        let t1 = l1.transposed();
        let (xyz_rows, feature_rows) = if spec.xyz_first {
            (0..3 * h1, 3 * h1..(3 + c_in) * h1)
        } else {
            (c_in * h1..(c_in + 3) * h1, 0..c_in * h1)
        };
        let w_pos: Vec<f32> = t1[xyz_rows].iter().map(|v| v * spec.pos_scale).collect();
        let w1x = gpu.tensor("sa w1 features", &[c_in, h1], &t1[feature_rows])?;
        let w1p = gpu.tensor("sa w1 positions", &[3, h1], &w_pos)?;
        let b1 = gpu.tensor("sa b1", &[h1], &l1.bias)?;
        let w2 = gpu.tensor("sa w2", &[h1, h2], &l2.transposed())?;
        let b2 = gpu.tensor("sa b2", &[h2], &l2.bias)?;
        let w3 = gpu.tensor("sa w3", &[h2, c_out], &l3.transposed())?;
        let b3 = gpu.tensor("sa b3", &[c_out], &l3.bias)?;

        let src_part = gpu.zeros::<f32>("sa per-source", &[bn, h1]);
        let e1 = gpu.zeros::<f32>("sa edges 1", &[be, h1]);
        let e2 = gpu.zeros::<f32>("sa edges 2", &[be, h2]);
        let e3 = gpu.zeros::<f32>("sa edges 3", &[be, c_out]);
        let counts = Counts {
            count: g.count,
            offset: g.count_offset,
        };
        let inputs = EdgeInputs {
            src_part: &src_part,
            pos,
            centres: g.centres,
            w_pos: &w1p,
            nbr: g.nbr,
        };

        let mut source_spec = GemmSpec::new(bn, c_in, h1).with_bias();
        if let Some(v) = x_view {
            source_spec.a = v;
        }
        let mut steps = vec![Step::Gemm(Gemm::new(
            gpu,
            source_spec,
            x,
            &w1x,
            Some(&b1),
            &src_part,
        )?)];
        // The per-edge stage, chunk by chunk through the same edge buffers.
        let mut chunks = Vec::new();
        for first in (0..batch).step_by(chunk) {
            let examples = chunk.min(batch - first);
            let edges_here = examples * k * s;
            let chunk_of = EdgeChunk {
                n,
                k,
                slots: s,
                first,
                examples,
                nbr_offset: g.nbr_offset,
            };
            // The chunk's edge starts per centre, its edge count, its GEMMs' parts.
            let layout = OffsetsLayout::new(chunk_of, Gemm::rows_per_dispatch(gpu));
            let offsets = gpu.zeros::<u32>("sa edge offsets", &[layout.len()]);
            steps.push(Step::Dispatch(edge_offsets(
                gpu, counts, chunk_of, layout, &offsets,
            )?));
            steps.push(Step::Dispatch(edge_hidden_packed(
                gpu,
                &inputs,
                counts,
                &offsets,
                chunk_of,
                spec.hidden,
                &e1,
            )?));
            steps.push(Step::Gemm(
                Gemm::new(
                    gpu,
                    GemmSpec::new(edges_here, h1, h2)
                        .with_bias()
                        .activation(spec.hidden),
                    &e1,
                    &w2,
                    Some(&b2),
                    &e2,
                )?
                .rows_from(&offsets, layout.parts_at(), layout.part_rows)?,
            ));
            steps.push(Step::Gemm(
                Gemm::new(
                    gpu,
                    GemmSpec::new(edges_here, h2, c_out)
                        .with_bias()
                        .activation(spec.last),
                    &e2,
                    &w3,
                    Some(&b3),
                    &e3,
                )?
                .rows_from(&offsets, layout.parts_at(), layout.part_rows)?,
            ));
            steps.push(Step::Dispatch(max_pool_packed(
                gpu, &e3, counts, &offsets, chunk_of, c_out, &features,
            )?));
            let gemms = [steps.len() - 3, steps.len() - 2];
            chunks.push((offsets, layout.edges_at(), gemms));
        }
        Ok(SaLayer {
            batch,
            n,
            k,
            features,
            steps,
            _keep: vec![w1x, w1p, b1, w2, b2, w3, b3, src_part, e1, e2, e3],
            chunks,
            slots: batch * k * s,
        })
    }

    /// The edges of the step last run, read back from the device; the
    /// per-edge GEMMs count their FLOPs at those edges from then on (they are
    /// sized, and first counted, at every slot). Benchmarks call it after a
    /// warm-up step, so that rates count the products that ran.
    pub fn count_edges(&mut self, gpu: &Gpu) -> Result<EdgeCount> {
        let mut real = 0;
        for (offsets, edges_at, gemms) in &self.chunks {
            let edges = gpu.read(offsets)?[*edges_at] as usize;
            for &i in gemms {
                if let Step::Gemm(g) = &mut self.steps[i] {
                    g.count_rows(edges);
                }
            }
            real += edges as u64;
        }
        Ok(EdgeCount {
            real,
            slots: self.slots as u64,
        })
    }

    /// The per-source GEMM, then per chunk of examples edge_offsets,
    /// edge_hidden, the two per-edge GEMMs (each after a 4-byte copy of its
    /// row count) and max_pool: 6 dispatches when one chunk holds the batch.
    pub fn record(&self, rec: &mut Recorder) {
        for step in &self.steps {
            match step {
                Step::Dispatch(d) => rec.dispatch(d),
                Step::Gemm(g) => g.record(rec),
            }
        }
    }
}

pub mod cpu {
    use super::{SaWeights, BN_EPS};

    /// The layer as the official PointNetConv computes it, in f64 with the
    /// BatchNorms unfolded: for centre i, max over its neighbours j of
    /// MLP([x_j, pos_j − pos_i]). `x` is [n, C_in], `nbr` [k, S] with `count` [k].
    pub fn set_abstraction(
        w: &SaWeights,
        x: &[f32],
        pos: &[[f32; 3]],
        idx: &[u32],
        nbr: &[u32],
        count: &[u32],
        slots: usize,
    ) -> Vec<f32> {
        let c_in = w.in_features();
        let c_out = w.out_features();
        let mut out = vec![f32::NEG_INFINITY; idx.len() * c_out];
        for (i, &ci) in idx.iter().enumerate() {
            let centre = pos[ci as usize];
            for s in 0..count[i] as usize {
                let j = nbr[i * slots + s] as usize;
                let mut h: Vec<f64> = x[j * c_in..(j + 1) * c_in]
                    .iter()
                    .map(|&v| v as f64)
                    .collect();
                h.extend((0..3).map(|d| pos[j][d] as f64 - centre[d] as f64));
                for (l, lin) in w.lins.iter().enumerate() {
                    let mut y: Vec<f64> = (0..lin.outputs)
                        .map(|o| {
                            lin.bias[o] as f64
                                + (0..lin.inputs)
                                    .map(|q| lin.weight[o * lin.inputs + q] as f64 * h[q])
                                    .sum::<f64>()
                        })
                        .collect();
                    if l < 2 {
                        let bn = &w.norms[l];
                        for (o, v) in y.iter_mut().enumerate() {
                            let norm = (*v - bn.running_mean[o] as f64)
                                / (bn.running_var[o] as f64 + BN_EPS).sqrt();
                            *v = (norm * bn.weight[o] as f64 + bn.bias[o] as f64).max(0.0);
                        }
                    }
                    h = y;
                }
                for (o, v) in h.iter().enumerate() {
                    let slot = &mut out[i * c_out + o];
                    *slot = slot.max(*v as f32);
                }
            }
        }
        out
    }
}
