//! One MπFormer set-abstraction layer for training (spec-models §1.2.2),
//! forward with its activations kept and backward, from the training
//! kernels: per edge j → i, Lin₁([x_j, pos_j − pos_i]) → BN → ReLU → Lin₂ →
//! BN → ReLU → Lin₃, then the max over the edges. BatchNorms use the
//! mini-batch's real edges (and update their running statistics); Lin₁ is
//! split into a per-source GEMM over x_j and the position part (edge_hidden
//! without activation), as the inference layer does.
//!
//! Inputs: source features `x` [B·n, c_in], positions `pos` [B·n, 4],
//! `centres` [B·k, 4], the layer's neighbour lists and counts (from the
//! sampling pass). Output [B·k, c₃]. The backward takes `dout` and writes
//! `dx` (the previous layer's output gradient) and accumulates the
//! parameter gradients (`zero_grads` first). `SaKind::MpiNets` is the same layer without the
//! BatchNorms, with LeakyReLU after all three Linears (pointnet2_ops).

use crate::error::{Error, Result};
use crate::gpu::gemm::{Activation, Gemm, GemmSpec};
use crate::gpu::{Dispatch, Gpu, GpuTensor, Recorder};
use crate::model::sa::BN_EPS;
use crate::ops::activation::{ActivationBackward, ActivationForward};
use crate::ops::batchnorm::{BatchNormTensors, BatchNormTrain};
use crate::ops::linear::{LinearBackward, LinearGrads};
use crate::ops::sa::edges_backward::{EdgeBackward, EdgeShape, EdgeTensors};
use crate::ops::sa::pool_train::{MaxPoolTrain, PoolTensors};
use crate::ops::sa::{edge_hidden, EdgeChunk};
use crate::train::given_or_zeros;

/// Which layer: MπFormer's (PyG PointNetConv: Lin → BN → ReLU twice, then
/// a plain Lin) or MπNets' (pointnet2_ops: Lin → LeakyReLU three times, no
/// normalisation; its 1/r position scale is the caller's, on the positions).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SaKind {
    MpiFormer,
    MpiNets,
}

impl SaKind {
    /// The parameter names, in the order `new` takes their values.
    pub fn params(self) -> &'static [&'static str] {
        match self {
            SaKind::MpiFormer => &SA_PARAMS,
            SaKind::MpiNets => &SA_PARAMS_PLAIN,
        }
    }
    fn batchnorm(self) -> bool {
        self == SaKind::MpiFormer
    }
    fn hidden(self) -> Activation {
        match self {
            SaKind::MpiFormer => Activation::Relu,
            SaKind::MpiNets => Activation::LeakyRelu,
        }
    }
}

/// Sizes: `batch` examples of n sources and k centres, S slots, widths
/// c_in → c1 → c2 → c3 (c1 and c2 multiples of 4).
#[derive(Clone, Copy, Debug)]
pub struct SaShape {
    pub batch: usize,
    pub n: usize,
    pub k: usize,
    pub slots: usize,
    pub widths: [usize; 4],
    pub nbr_offset: usize,
    pub kind: SaKind,
}

/// MπNets' layer: the same without the BatchNorms.
pub const SA_PARAMS_PLAIN: [&str; 7] = ["w1x", "w1pos", "b1", "w2", "b2", "w3", "b3"];

/// Parameters in our layout: W₁ₓ [c_in, c1], W_pos [3, c1] (the rows of the
/// first Linear after x), b₁, then BN₁ (γ, β), W₂ [c1, c2], b₂, BN₂, W₃ [c2, c3], b₃.
pub const SA_PARAMS: [&str; 11] = [
    "w1x",
    "w1pos",
    "b1",
    "bn1.gamma",
    "bn1.beta",
    "w2",
    "b2",
    "bn2.gamma",
    "bn2.beta",
    "w3",
    "b3",
];

impl SaShape {
    /// Element counts of the parameters, in `kind.params()` order.
    pub fn param_sizes(&self) -> Vec<usize> {
        let [ci, c1, c2, c3] = self.widths;
        self.kind
            .params()
            .iter()
            .map(|name| match *name {
                "w1x" => ci * c1,
                "w1pos" => 3 * c1,
                "b1" | "bn1.gamma" | "bn1.beta" => c1,
                "w2" => c1 * c2,
                "b2" | "bn2.gamma" | "bn2.beta" => c2,
                "w3" => c2 * c3,
                "b3" => c3,
                other => unreachable!("parameter {other}"),
            })
            .collect()
    }

    /// Where parameter `name` is in `kind.params()`.
    fn index(&self, name: &str) -> usize {
        self.kind
            .params()
            .iter()
            .position(|n| *n == name)
            .expect("a parameter of this kind")
    }
    fn edges(&self) -> usize {
        self.batch * self.k * self.slots
    }
}

/// The geometry a layer reads (shared with the sampling pass), and in a
/// stack where its features come from and its input gradient goes.
pub struct SaInputs<'a> {
    pub pos: &'a GpuTensor<f32>,
    pub centres: &'a GpuTensor<f32>,
    pub nbr: &'a GpuTensor<u32>,
    /// [B·k] real neighbours per centre.
    pub counts: &'a GpuTensor<u32>,
    /// The source features [B·n, c_in] read in place (the previous stage's
    /// output), or `None` for a buffer of the layer's own (`x`).
    pub x: Option<&'a GpuTensor<f32>>,
    /// Where the input gradient is written (the previous layer's dout), or
    /// `None` for the layer's own (`dx`).
    pub dx: Option<&'a GpuTensor<f32>>,
}

enum Op {
    Dispatch(Dispatch),
    Gemm(Gemm),
    Act(ActivationForward),
    Bn(usize),
    Pool,
}

pub struct SaLayerTrain {
    pub shape: SaShape,
    /// [B·n, c_in] source features (`SaInputs::x`, or the layer's own to write).
    pub x: GpuTensor<f32>,
    pub out: GpuTensor<f32>,
    pub dout: GpuTensor<f32>,
    pub dx: GpuTensor<f32>,
    pub params: Vec<GpuTensor<f32>>,
    pub grads: Vec<GpuTensor<f32>>,
    /// BN₁, BN₂ running statistics [2, c] (mean, var).
    pub running: [GpuTensor<f32>; 2],
    bns: Vec<BatchNormTrain>,
    pool: MaxPoolTrain,
    forward: Vec<Op>,
    backward: Vec<Backward>,
}

enum Backward {
    Linear(LinearBackward),
    Act(ActivationBackward),
    Bn(usize),
    Pool,
    Edges(EdgeBackward),
}

impl SaLayerTrain {
    pub fn new(gpu: &Gpu, s: SaShape, values: &[Vec<f32>], g: SaInputs) -> Result<Self> {
        let sizes = s.param_sizes();
        let [ci, c1, c2, c3] = s.widths;
        if values.len() != sizes.len()
            || values.iter().zip(&sizes).any(|(v, &n)| v.len() != n)
            || c1 % 4 != 0
            || g.counts.len() != s.batch * s.k
        {
            return Err(Error::shape(
                "training SA layer",
                format!(
                    "{sizes:?} parameter values, c1 % 4 = 0, {} counts",
                    s.batch * s.k
                ),
                format!(
                    "{:?}, c1 {c1}, {} counts",
                    values.iter().map(Vec::len).collect::<Vec<_>>(),
                    g.counts.len()
                ),
            ));
        }
        let t = |label: &str, n: usize| gpu.zeros::<f32>(label, &[n]);
        let params: Vec<GpuTensor<f32>> = s
            .kind
            .params()
            .iter()
            .zip(values)
            .map(|(name, v)| gpu.tensor(name, &[v.len()], v))
            .collect::<Result<_>>()?;
        let grads: Vec<GpuTensor<f32>> = s
            .kind
            .params()
            .iter()
            .zip(&sizes)
            .map(|(name, &n)| t(&format!("d {name}"), n))
            .collect();
        let (bn_n, e, rows_src) = (s.batch * s.k, s.edges(), s.batch * s.n);
        let given = |label: &str, t| {
            given_or_zeros(gpu, "training SA layer input", label, t, rows_src * ci)
        };
        let x = given("sa x", g.x)?;
        let src = t("src part", rows_src * c1);
        let pre1 = t("pre1", e * c1);
        let y1 = t("y1", e * c1);
        let r1 = t("r1", e * c1);
        let pre2 = t("pre2", e * c2);
        let y2 = t("y2", e * c2);
        let r2 = t("r2", e * c2);
        let pre3 = t("pre3", e * c3);
        // Without BatchNorm the activations read the Linear outputs directly;
        // MπNets' last LeakyReLU comes before the max.
        let plain = !s.kind.batchnorm();
        let (y1, y2) = if plain {
            (pre1.clone_handle(), pre2.clone_handle())
        } else {
            (y1, y2)
        };
        let a3 = if plain {
            t("a3", e * c3)
        } else {
            pre3.clone_handle()
        };
        let out = t("sa out", bn_n * c3);
        let arg = gpu.zeros::<u32>("sa arg", &[bn_n * c3]);
        let (dout, dpre3, dr2, dpre2) = (
            t("dout", bn_n * c3),
            t("dpre3", e * c3),
            t("dr2", e * c2),
            t("dpre2", e * c2),
        );
        let (dr1, dpre1, dsrc, dx) = (
            t("dr1", e * c1),
            t("dpre1", e * c1),
            t("dsrc", rows_src * c1),
            given("dx", g.dx)?,
        );
        let (dy1, dy2) = if plain {
            (dpre1.clone_handle(), dpre2.clone_handle())
        } else {
            (t("dy1", e * c1), t("dy2", e * c2))
        };
        let da3 = if plain {
            t("da3", e * c3)
        } else {
            dpre3.clone_handle()
        };
        let running = [
            gpu.tensor(
                "bn1 running",
                &[2 * c1],
                &[vec![0.0; c1], vec![1.0; c1]].concat(),
            )?,
            gpu.tensor(
                "bn2 running",
                &[2 * c2],
                &[vec![0.0; c2], vec![1.0; c2]].concat(),
            )?,
        ];
        let p = &params;
        let gr = &grads;
        let at = |name: &str| s.index(name);
        let chunk = EdgeChunk {
            n: s.n,
            k: s.k,
            slots: s.slots,
            first: 0,
            examples: s.batch,
            nbr_offset: s.nbr_offset,
        };
        let bn = |i: usize,
                  x: &GpuTensor<f32>,
                  y: &GpuTensor<f32>,
                  dy: &GpuTensor<f32>,
                  dxs: &GpuTensor<f32>,
                  w: usize| {
            let (gi, bi) = (
                at(&format!("bn{}.gamma", i + 1)),
                at(&format!("bn{}.beta", i + 1)),
            );
            BatchNormTrain::new(
                gpu,
                bn_n,
                s.slots,
                w,
                BN_EPS as f32,
                BatchNormTensors {
                    x,
                    count: g.counts,
                    gamma: &p[gi],
                    beta: &p[bi],
                    y,
                    running: &running[i],
                    dy,
                    dx: dxs,
                    dgamma: &gr[gi],
                    dbeta: &gr[bi],
                },
            )
        };
        let bns = if plain {
            Vec::new()
        } else {
            vec![
                bn(0, &pre1, &y1, &dy1, &dpre1, c1)?,
                bn(1, &pre2, &y2, &dy2, &dpre2, c2)?,
            ]
        };
        let pool = MaxPoolTrain::new(
            gpu,
            bn_n,
            s.slots,
            c3,
            PoolTensors {
                h: &a3,
                out: &out,
                arg: &arg,
                dout: &dout,
                dh: &da3,
            },
        )?;
        let bias = |m, k, n| GemmSpec::new(m, k, n).with_bias();
        let act = s.kind.hidden();
        let mut forward = vec![
            Op::Gemm(Gemm::new(
                gpu,
                bias(rows_src, ci, c1),
                &x,
                &p[at("w1x")],
                Some(&p[at("b1")]),
                &src,
            )?),
            Op::Dispatch(edge_hidden(
                gpu,
                &src,
                g.pos,
                g.centres,
                &p[at("w1pos")],
                g.nbr,
                chunk,
                Activation::None,
                &pre1,
            )?),
        ];
        if !plain {
            forward.push(Op::Bn(0));
        }
        forward.extend([
            Op::Act(ActivationForward::new(gpu, act, &y1, &r1)?),
            Op::Gemm(Gemm::new(
                gpu,
                bias(e, c1, c2),
                &r1,
                &p[at("w2")],
                Some(&p[at("b2")]),
                &pre2,
            )?),
        ]);
        if !plain {
            forward.push(Op::Bn(1));
        }
        forward.extend([
            Op::Act(ActivationForward::new(gpu, act, &y2, &r2)?),
            Op::Gemm(Gemm::new(
                gpu,
                bias(e, c2, c3),
                &r2,
                &p[at("w3")],
                Some(&p[at("b3")]),
                &pre3,
            )?),
        ]);
        if plain {
            forward.push(Op::Act(ActivationForward::new(gpu, act, &pre3, &a3)?));
        }
        forward.push(Op::Pool);
        let lin =
            |x: &GpuTensor<f32>, w: usize, dy: &GpuTensor<f32>, dxs: &GpuTensor<f32>, m, k, n| {
                LinearBackward::new(
                    gpu,
                    m,
                    k,
                    n,
                    LinearGrads {
                        x,
                        w: &p[w],
                        dy,
                        dx: Some(dxs),
                        dw: &gr[w],
                        db: Some(&gr[w + 1]),
                    },
                    false,
                    true,
                )
            };
        // The first Linear's bias is b₁, after W_pos.
        let first = LinearBackward::new(
            gpu,
            rows_src,
            ci,
            c1,
            LinearGrads {
                x: &x,
                w: &p[at("w1x")],
                dy: &dsrc,
                dx: Some(&dx),
                dw: &gr[at("w1x")],
                db: Some(&gr[at("b1")]),
            },
            false,
            true,
        )?;
        let edges = EdgeBackward::new(
            gpu,
            EdgeShape {
                n: s.n,
                k: s.k,
                batch: s.batch,
                first: 0,
                slots: s.slots,
                width: c1,
                nbr_offset: s.nbr_offset,
            },
            EdgeTensors {
                pos: g.pos,
                centres: g.centres,
                nbr: g.nbr,
                dpre: &dpre1,
                dsrc: &dsrc,
                dwpos: &gr[at("w1pos")],
            },
        )?;
        let mut backward = vec![Backward::Pool];
        if plain {
            backward.push(Backward::Act(ActivationBackward::new(
                gpu, act, &pre3, &da3, &dpre3, false,
            )?));
        }
        backward.extend([
            Backward::Linear(lin(&r2, at("w3"), &dpre3, &dr2, e, c2, c3)?),
            Backward::Act(ActivationBackward::new(gpu, act, &y2, &dr2, &dy2, false)?),
        ]);
        if !plain {
            backward.push(Backward::Bn(1));
        }
        backward.extend([
            Backward::Linear(lin(&r1, at("w2"), &dpre2, &dr1, e, c1, c2)?),
            Backward::Act(ActivationBackward::new(gpu, act, &y1, &dr1, &dy1, false)?),
        ]);
        if !plain {
            backward.push(Backward::Bn(0));
        }
        backward.extend([Backward::Edges(edges), Backward::Linear(first)]);
        // dsrc is a scatter target: zeroed by zero_grads with the parameters.
        let mut grads_and_scratch = grads;
        grads_and_scratch.push(dsrc);
        Ok(SaLayerTrain {
            shape: s,
            x,
            out,
            dout,
            dx,
            params,
            grads: grads_and_scratch,
            running,
            bns,
            pool,
            forward,
            backward,
        })
    }

    pub fn record_forward(&self, rec: &mut Recorder) {
        for op in &self.forward {
            match op {
                Op::Dispatch(d) => rec.dispatch(d),
                Op::Gemm(g) => g.record(rec),
                Op::Act(a) => a.record(rec),
                Op::Bn(i) => self.bns[*i].record_forward(rec),
                Op::Pool => self.pool.record_forward(rec),
            }
        }
    }

    /// After `record_forward` of the same batch.
    pub fn record_backward(&self, rec: &mut Recorder) {
        for step in &self.backward {
            match step {
                Backward::Linear(l) => l.record(rec),
                Backward::Act(a) => a.record(rec),
                Backward::Bn(i) => self.bns[*i].record_backward(rec),
                Backward::Pool => self.pool.record_backward(rec),
                Backward::Edges(e) => e.record(rec),
            }
        }
    }

    /// Zeroes the parameter gradients (the first `kind.params().len()` of
    /// `grads`) and the scatter target behind them.
    pub fn record_zero_grads(&self, rec: &mut Recorder) {
        for g in &self.grads {
            rec.clear(g);
        }
    }

    /// `record_zero_grads` in a submit of its own (tests, one-off use).
    pub fn zero_grads(&self, gpu: &Gpu) -> Result<()> {
        let mut rec = Recorder::new(gpu, "zero gradients");
        self.record_zero_grads(&mut rec);
        rec.run()
    }
}
