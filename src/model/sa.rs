//! A set-abstraction layer of MπFormer's PointNet++ encoder (spec-models
//! §1.2.2): FPS → ball query → for each edge j → i the MLP
//! Lin–BN–ReLU–Lin–BN–ReLU–Lin of [x_j, pos_j − pos_i] → max over edges.
//!
//! On the GPU the BatchNorms (eval mode) are folded into the Linears, and the
//! first Linear is split into a per-source product (x_j, pos_j) and a
//! per-centre one (pos_i, three multiply-adds that edge_hidden does itself),
//! so only layers 2 and 3 run per edge: fps, ball_query, gather (centre
//! positions), 2 GEMMs per source (features, positions), edge_hidden, 2 GEMMs
//! per edge, max_pool.
//! `cpu::set_abstraction` is the plain, unfolded reference.

use bytemuck::{Pod, Zeroable};
use rand::Rng;

use crate::error::{Error, Result};
use crate::gpu::gemm::{Activation, Gemm, GemmSpec};
use crate::gpu::{groups_for, uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc, Recorder};
use crate::model::ball_query::ball_query;
use crate::model::fps::{kept, Fps, FpsStart};

const COMMON: &str = include_str!("../../shaders/sa_common.wgsl");
const GATHER: &str = include_str!("../../shaders/sa_gather.wgsl");
const EDGES: &str = include_str!("../../shaders/sa_edges.wgsl");
const POOL: &str = include_str!("../../shaders/sa_pool.wgsl");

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

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct SaParams {
    n: u32,
    k: u32,
    batch: u32,
    width: u32,
    slots: u32,
    /// First example of the dispatch (the edge stage runs in chunks).
    first: u32,
    _pad: [u32; 2],
}

/// Geometry of one layer.
#[derive(Clone, Copy, Debug)]
pub struct SaShape {
    pub batch: usize,
    /// Source points per example.
    pub n: usize,
    pub ratio: f64,
    pub radius: f32,
    pub max_neighbours: usize,
    /// Largest per-edge buffer allowed (bytes); the edge stage runs in chunks of
    /// examples that fit. `None`: the adapter's storage-binding limit.
    pub max_edge_bytes: Option<u64>,
}

/// One SA layer bound to its inputs: `pos` [B, n, 4], `x` [B, n, C_in];
/// outputs `centres` [B, k, 4] (positions, FPS order) and `features` [B, k, C_out].
pub struct SaLayer {
    pub shape: SaShape,
    pub k: usize,
    pub fps: Fps,
    /// FPS indices [B, k], neighbours [B, k, S], counts [B, k].
    pub idx: GpuTensor<u32>,
    pub nbr: GpuTensor<u32>,
    pub count: GpuTensor<u32>,
    pub centres: GpuTensor<f32>,
    pub features: GpuTensor<f32>,
    steps: Vec<Step>,
    _keep: Vec<GpuTensor<f32>>,
}

/// One recorded step of the layer, in order.
enum Step {
    Dispatch(Dispatch),
    Gemm(Gemm),
}

impl SaLayer {
    pub fn new(
        gpu: &Gpu,
        w: &SaWeights,
        shape: SaShape,
        pos: &GpuTensor<f32>,
        x: &GpuTensor<f32>,
    ) -> Result<Self> {
        let SaShape {
            batch,
            n,
            ratio,
            radius,
            max_neighbours: s,
            max_edge_bytes,
        } = shape;
        let (c_in, h1, h2, c_out) = (
            w.in_features(),
            w.lins[0].outputs,
            w.lins[1].outputs,
            w.out_features(),
        );
        if [h1, h2, c_out].iter().any(|c| c % 4 != 0) {
            return Err(Error::invalid(
                "SA widths",
                format!("hidden and output widths must be multiples of 4, got {h1}, {h2}, {c_out}"),
            ));
        }
        if x.len() != batch * n * c_in || pos.len() != batch * n * 4 {
            return Err(Error::shape(
                "SA inputs",
                format!("x [{batch}, {n}, {c_in}] and pos [{batch}, {n}, 4]"),
                format!("{} and {} floats", x.len(), pos.len()),
            ));
        }
        let k = kept(n, ratio);
        // Examples per edge chunk: the widest per-edge buffer must fit one binding.
        let limit = max_edge_bytes.unwrap_or(gpu.limits().max_storage_buffer_binding_size as u64);
        let per_example = (k * s * h1.max(h2).max(c_out) * 4) as u64;
        let chunk = ((limit / per_example.max(1)) as usize).clamp(1, batch);
        let (bn, be) = (batch * n, chunk * k * s);
        let idx = gpu.zeros::<u32>("sa fps indices", &[batch, k]);
        let nbr = gpu.zeros::<u32>("sa neighbours", &[batch, k, s]);
        let count = gpu.zeros::<u32>("sa counts", &[batch, k]);
        let centres = gpu.zeros::<f32>("sa centres", &[batch, k, 4]);
        let features = gpu.zeros::<f32>("sa features", &[batch, k, c_out]);
        let fps = Fps::new(gpu, pos, batch, n, k, &idx)?;
        fps.set_start(gpu, FpsStart::First)?;

        // Folded weights; the first Linear split into feature and position columns.
        let l1 = w.lins[0].fold(&w.norms[0]);
        let l2 = w.lins[1].fold(&w.norms[1]);
        let l3 = &w.lins[2];
        let t1 = l1.transposed(); // [c_in + 3, h1]: rows 0..c_in features, then x, y, z
        let w1x = gpu.tensor("sa w1 features", &[c_in, h1], &t1[..c_in * h1])?;
        let w1p = gpu.tensor("sa w1 positions", &[3, h1], &t1[c_in * h1..])?;
        let b1 = gpu.tensor("sa b1", &[h1], &l1.bias)?;
        let w2 = gpu.tensor("sa w2", &[h1, h2], &l2.transposed())?;
        let b2 = gpu.tensor("sa b2", &[h2], &l2.bias)?;
        let w3 = gpu.tensor("sa w3", &[h2, c_out], &l3.transposed())?;
        let b3 = gpu.tensor("sa b3", &[c_out], &l3.bias)?;

        let src_part = gpu.zeros::<f32>("sa per-source", &[bn, h1]);
        let e1 = gpu.zeros::<f32>("sa edges 1", &[be, h1]);
        let e2 = gpu.zeros::<f32>("sa edges 2", &[be, h2]);
        let e3 = gpu.zeros::<f32>("sa edges 3", &[be, c_out]);

        // Positions are vec4 rows: a K = 3 view with row stride 4.
        let mut pos_spec = GemmSpec::new(bn, 3, h1).accumulate();
        pos_spec.a.row_stride = 4;
        // `examples` examples starting at `first` (the edge stage's chunks).
        let params = |width: usize, first: usize, examples: usize| {
            uniform(
                gpu,
                "sa params",
                &SaParams {
                    n: n as u32,
                    k: k as u32,
                    batch: examples as u32,
                    width: width as u32,
                    slots: s as u32,
                    first: first as u32,
                    _pad: [0; 2],
                },
            )
        };
        let gather = gpu.kernel(&KernelDesc::plain(
            "gather_rows",
            &[COMMON, GATHER],
            &[
                Access::Uniform,
                Access::Read,
                Access::Read,
                Access::ReadWrite,
            ],
        ))?;
        let edges = gpu.kernel(&KernelDesc::plain(
            "edge_hidden",
            &[COMMON, EDGES],
            &[
                Access::Uniform,
                Access::Read,
                Access::Read,
                Access::Read,
                Access::Read,
                Access::ReadWrite,
            ],
        ))?;
        let pool = gpu.kernel(&KernelDesc::plain(
            "max_pool",
            &[COMMON, POOL],
            &[Access::Uniform, Access::Read, Access::ReadWrite],
        ))?;
        let p4 = params(4, 0, batch);
        let mut steps = vec![
            Step::Dispatch(ball_query(
                gpu, pos, &idx, batch, n, k, radius, s, &nbr, &count,
            )?),
            Step::Dispatch(gather.dispatch(
                gpu,
                "sa gather centres",
                &[&p4, pos.buffer(), idx.buffer(), centres.buffer()],
                [groups_for(k * 4, 64), batch as u32, 1],
            )?),
            Step::Gemm(Gemm::new(
                gpu,
                GemmSpec::new(bn, c_in, h1).with_bias(),
                x,
                &w1x,
                Some(&b1),
                &src_part,
            )?),
            Step::Gemm(Gemm::new(gpu, pos_spec, pos, &w1p, None, &src_part)?),
        ];
        // The per-edge stage, chunk by chunk through the same edge buffers.
        let mut uniforms = vec![p4];
        for first in (0..batch).step_by(chunk) {
            let examples = chunk.min(batch - first);
            let edges_here = examples * k * s;
            let (ph, po) = (params(h1, first, examples), params(c_out, first, examples));
            steps.push(Step::Dispatch(edges.dispatch(
                gpu,
                "sa edge_hidden",
                &[
                    &ph,
                    src_part.buffer(),
                    centres.buffer(),
                    w1p.buffer(),
                    nbr.buffer(),
                    e1.buffer(),
                ],
                [groups_for(k * s * h1 / 4, 64), examples as u32, 1],
            )?));
            steps.push(Step::Gemm(Gemm::new(
                gpu,
                GemmSpec::new(edges_here, h1, h2)
                    .with_bias()
                    .activation(Activation::Relu),
                &e1,
                &w2,
                Some(&b2),
                &e2,
            )?));
            steps.push(Step::Gemm(Gemm::new(
                gpu,
                GemmSpec::new(edges_here, h2, c_out).with_bias(),
                &e2,
                &w3,
                Some(&b3),
                &e3,
            )?));
            steps.push(Step::Dispatch(pool.dispatch(
                gpu,
                "sa max_pool",
                &[&po, e3.buffer(), features.buffer()],
                [groups_for(k * c_out / 4, 64), examples as u32, 1],
            )?));
            uniforms.extend([ph, po]);
        }
        drop(uniforms); // bound into the dispatches, which keep them alive
        Ok(SaLayer {
            shape,
            k,
            fps,
            idx,
            nbr,
            count,
            centres,
            features,
            steps,
            _keep: vec![w1x, w1p, b1, w2, b2, w3, b3, src_part, e1, e2, e3],
        })
    }

    /// FPS, ball query, centre gather, the two per-source GEMMs (features, positions),
    /// then per chunk of examples edge_hidden, the two per-edge GEMMs and
    /// max_pool: 9 dispatches when one chunk holds the batch.
    pub fn record(&self, rec: &mut Recorder) {
        rec.dispatch(self.fps.dispatch());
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
