//! One MπFormer set-abstraction layer for training (spec-models §1.2.2),
//! forward with its activations kept and backward, from the training
//! kernels: per edge j → i, Lin₁([x_j, pos_j − pos_i]) → BN → ReLU → Lin₂ →
//! BN → ReLU → Lin₃, then the max over the edges. BatchNorms use the
//! mini-batch's real edges (and update their running statistics); Lin₁ is
//! split into a per-source GEMM over x_j and the position part (edge_hidden
//! without activation), as the inference layer does. The edges are packed as
//! in inference (`ops::sa::packed`): only the real ones are rows, the
//! per-edge GEMMs, their gradients and the activations run over the device's
//! edge count E, and each BatchNorm sees the packed rows as one centre of E
//! real slots.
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
use crate::ops::sa::packed::{edge_hidden_packed, edge_offsets, Counts, EdgeInputs, OffsetsLayout};
use crate::ops::sa::pool_train::{MaxPoolTrain, PoolTensors};
use crate::ops::sa::EdgeChunk;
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
    /// The whole batch as one edge chunk.
    fn chunk(&self) -> EdgeChunk {
        EdgeChunk {
            n: self.n,
            k: self.k,
            slots: self.slots,
            first: 0,
            examples: self.batch,
            nbr_offset: self.nbr_offset,
        }
    }
    /// What edge_offsets writes for the batch (`ops::sa::packed`).
    fn offsets_layout(&self, gpu: &Gpu) -> OffsetsLayout {
        OffsetsLayout::new(self.chunk(), Gemm::rows_per_dispatch(gpu))
    }
    /// Rows of the source features (B·n).
    fn source_rows(&self) -> usize {
        self.batch * self.n
    }
    /// Rows of the output, one per centre (B·k).
    fn pooled_rows(&self) -> usize {
        self.batch * self.k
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
    /// The edge count E into its own one-element tensor (the BatchNorms' count).
    CountEdges,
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
    /// Where each centre's packed edges start, E, its parts (`OffsetsLayout`).
    offsets: GpuTensor<u32>,
    /// [1]: E, copied out of `offsets` each step.
    edge_count: GpuTensor<u32>,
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
        check_inputs(&s, values, &g)?;
        let w = Weights::upload(gpu, &s, values)?;
        let act = Activations::new(gpu, &s, g.x)?;
        let grad = Gradients::new(gpu, &s, g.dx)?;
        let (running, bns) = batchnorms(gpu, &s, &act, &grad, &w)?;
        let pool = max_pool(gpu, &s, &act, &grad)?;
        let forward = forward_ops(gpu, &s, &g, &act, &w)?;
        let backward = backward_steps(gpu, &s, &g, &act, &grad, &w)?;
        // dsrc is a scatter target: zeroed by zero_grads with the parameters.
        let mut grads_and_scratch = w.grads;
        grads_and_scratch.push(grad.dsrc);
        Ok(SaLayerTrain {
            shape: s,
            x: act.x,
            out: act.out,
            dout: grad.dout,
            dx: grad.dx,
            params: w.params,
            grads: grads_and_scratch,
            running,
            bns,
            pool,
            forward,
            backward,
            offsets: act.offsets,
            edge_count: act.edge_count,
        })
    }

    pub fn record_forward(&self, rec: &mut Recorder) {
        for op in &self.forward {
            match op {
                Op::Dispatch(d) => rec.dispatch(d),
                Op::CountEdges => {
                    // E sits after the centres' starts (`OffsetsLayout::edges_at`).
                    let at = self.shape.pooled_rows() as u64;
                    rec.copy_bytes(
                        self.offsets.buffer(),
                        4 * at,
                        self.edge_count.buffer(),
                        0,
                        4,
                    )
                }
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

/// Refuses parameter values that don't match `s.param_sizes()`, a c1 that
/// isn't a multiple of 4, and counts that aren't one per centre.
fn check_inputs(s: &SaShape, values: &[Vec<f32>], g: &SaInputs) -> Result<()> {
    let sizes = s.param_sizes();
    let c1 = s.widths[1];
    if values.len() != sizes.len()
        || values.iter().zip(&sizes).any(|(v, &n)| v.len() != n)
        || !c1.is_multiple_of(4)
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
    Ok(())
}

/// The parameters on the GPU and their zeroed gradients, both in
/// `kind.params()` order (index them with `SaShape::index`).
struct Weights {
    params: Vec<GpuTensor<f32>>,
    grads: Vec<GpuTensor<f32>>,
}

impl Weights {
    fn upload(gpu: &Gpu, s: &SaShape, values: &[Vec<f32>]) -> Result<Self> {
        let params = s
            .kind
            .params()
            .iter()
            .zip(values)
            .map(|(name, v)| gpu.tensor(name, &[v.len()], v))
            .collect::<Result<_>>()?;
        let grads = s
            .kind
            .params()
            .iter()
            .zip(s.param_sizes())
            .map(|(name, n)| gpu.zeros::<f32>(&format!("d {name}"), &[n]))
            .collect();
        Ok(Weights { params, grads })
    }
}

/// The forward's buffers, kept for the backward: per edge the Linear
/// outputs `pre*`, the BatchNorm outputs `y*` and the activations `r*`.
struct Activations {
    x: GpuTensor<f32>,
    /// The per-source part of Lin₁ (W₁ₓ·x + b₁), which the edges gather.
    src: GpuTensor<f32>,
    pre1: GpuTensor<f32>,
    y1: GpuTensor<f32>,
    r1: GpuTensor<f32>,
    pre2: GpuTensor<f32>,
    y2: GpuTensor<f32>,
    r2: GpuTensor<f32>,
    pre3: GpuTensor<f32>,
    /// What the max reads: pre3, or MπNets' LeakyReLU of it.
    a3: GpuTensor<f32>,
    out: GpuTensor<f32>,
    /// The max's winning edge per output element.
    arg: GpuTensor<u32>,
    /// Where each centre's packed edges start, E, its parts (`OffsetsLayout`).
    offsets: GpuTensor<u32>,
    /// [1]: E (the BatchNorms' one centre's count, the activations' rows).
    edge_count: GpuTensor<u32>,
}

impl Activations {
    fn new(gpu: &Gpu, s: &SaShape, given_x: Option<&GpuTensor<f32>>) -> Result<Self> {
        let [ci, c1, c2, c3] = s.widths;
        let (e, rows_src) = (s.edges(), s.source_rows());
        let t = |label: &str, n: usize| gpu.zeros::<f32>(label, &[n]);
        let x = given_or_zeros(
            gpu,
            "training SA layer input",
            "sa x",
            given_x,
            rows_src * ci,
        )?;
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
        let out = t("sa out", s.pooled_rows() * c3);
        let arg = gpu.zeros::<u32>("sa arg", &[s.pooled_rows() * c3]);
        let offsets = gpu.zeros::<u32>("sa edge offsets", &[s.offsets_layout(gpu).len()]);
        let edge_count = gpu.zeros::<u32>("sa edge count", &[1]);
        Ok(Activations {
            x,
            src,
            pre1,
            y1,
            r1,
            pre2,
            y2,
            r2,
            pre3,
            a3,
            out,
            arg,
            offsets,
            edge_count,
        })
    }
}

/// The backward's buffers: the gradient of each activation, named after it.
struct Gradients {
    dout: GpuTensor<f32>,
    dpre3: GpuTensor<f32>,
    dr2: GpuTensor<f32>,
    dpre2: GpuTensor<f32>,
    dr1: GpuTensor<f32>,
    dpre1: GpuTensor<f32>,
    dsrc: GpuTensor<f32>,
    dx: GpuTensor<f32>,
    dy1: GpuTensor<f32>,
    dy2: GpuTensor<f32>,
    da3: GpuTensor<f32>,
}

impl Gradients {
    fn new(gpu: &Gpu, s: &SaShape, given_dx: Option<&GpuTensor<f32>>) -> Result<Self> {
        let [ci, c1, c2, c3] = s.widths;
        let (e, rows_src) = (s.edges(), s.source_rows());
        let t = |label: &str, n: usize| gpu.zeros::<f32>(label, &[n]);
        let (dout, dpre3, dr2, dpre2) = (
            t("dout", s.pooled_rows() * c3),
            t("dpre3", e * c3),
            t("dr2", e * c2),
            t("dpre2", e * c2),
        );
        let (dr1, dpre1, dsrc, dx) = (
            t("dr1", e * c1),
            t("dpre1", e * c1),
            t("dsrc", rows_src * c1),
            given_or_zeros(
                gpu,
                "training SA layer input",
                "dx",
                given_dx,
                rows_src * ci,
            )?,
        );
        // The same aliasing as the activations'.
        let plain = !s.kind.batchnorm();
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
        Ok(Gradients {
            dout,
            dpre3,
            dr2,
            dpre2,
            dr1,
            dpre1,
            dsrc,
            dx,
            dy1,
            dy2,
            da3,
        })
    }
}

/// BN₁ and BN₂ over the real edges (none for MπNets), and their running
/// statistics (made for both kinds: `running` is public). The packed edges
/// are one "centre" of E real rows among B·k·S.
fn batchnorms(
    gpu: &Gpu,
    s: &SaShape,
    act: &Activations,
    grad: &Gradients,
    w: &Weights,
) -> Result<([GpuTensor<f32>; 2], Vec<BatchNormTrain>)> {
    let [_, c1, c2, _] = s.widths;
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
    if !s.kind.batchnorm() {
        return Ok((running, Vec::new()));
    }
    let bn = |i: usize,
              x: &GpuTensor<f32>,
              y: &GpuTensor<f32>,
              dy: &GpuTensor<f32>,
              dxs: &GpuTensor<f32>,
              width: usize| {
        let (gi, bi) = (
            s.index(&format!("bn{}.gamma", i + 1)),
            s.index(&format!("bn{}.beta", i + 1)),
        );
        BatchNormTrain::new(
            gpu,
            1,
            s.edges(),
            width,
            BN_EPS as f32,
            BatchNormTensors {
                x,
                count: &act.edge_count,
                gamma: &w.params[gi],
                beta: &w.params[bi],
                y,
                running: &running[i],
                dy,
                dx: dxs,
                dgamma: &w.grads[gi],
                dbeta: &w.grads[bi],
            },
        )
    };
    let bns = vec![
        bn(0, &act.pre1, &act.y1, &grad.dy1, &grad.dpre1, c1)?,
        bn(1, &act.pre2, &act.y2, &grad.dy2, &grad.dpre2, c2)?,
    ];
    Ok((running, bns))
}

/// The max over each centre's edges, forward and backward.
fn max_pool(gpu: &Gpu, s: &SaShape, act: &Activations, grad: &Gradients) -> Result<MaxPoolTrain> {
    MaxPoolTrain::new(
        gpu,
        s.pooled_rows(),
        s.slots,
        s.widths[3],
        PoolTensors {
            h: &act.a3,
            offsets: &act.offsets,
            out: &act.out,
            arg: &act.arg,
            dout: &grad.dout,
            dh: &grad.da3,
        },
    )
}

/// x → out: Lin₁, [BN₁], act, Lin₂, [BN₂], act, Lin₃, [MπNets' act], max.
fn forward_ops(
    gpu: &Gpu,
    s: &SaShape,
    g: &SaInputs,
    act: &Activations,
    w: &Weights,
) -> Result<Vec<Op>> {
    let [_, c1, c2, c3] = s.widths;
    let e = s.edges();
    let p = &w.params;
    let at = |name: &str| s.index(name);
    let plain = !s.kind.batchnorm();
    let bias = |m, k, n| GemmSpec::new(m, k, n).with_bias();
    let hidden = s.kind.hidden();
    let layout = s.offsets_layout(gpu);
    // The activations and Lin₂, Lin₃ run over the E real edge rows only (device counts).
    let activation = |x: &GpuTensor<f32>, y: &GpuTensor<f32>, width: usize| -> Result<Op> {
        Ok(Op::Act(
            ActivationForward::new(gpu, hidden, x, y)?.rows_from(gpu, &act.edge_count, 0, width)?,
        ))
    };
    let linear = |x: &GpuTensor<f32>, layer: &str, out: &GpuTensor<f32>, k, n| -> Result<Op> {
        Ok(Op::Gemm(
            Gemm::new(
                gpu,
                bias(e, k, n),
                x,
                &p[at(&format!("w{layer}"))],
                Some(&p[at(&format!("b{layer}"))]),
                out,
            )?
            .rows_from(&act.offsets, layout.parts_at(), layout.part_rows)?,
        ))
    };
    let mut forward = Vec::from(lin1_forward(gpu, s, g, act, w)?);
    if !plain {
        forward.push(Op::Bn(0));
    }
    forward.extend([
        activation(&act.y1, &act.r1, c1)?,
        linear(&act.r1, "2", &act.pre2, c1, c2)?,
    ]);
    if !plain {
        forward.push(Op::Bn(1));
    }
    forward.extend([
        activation(&act.y2, &act.r2, c2)?,
        linear(&act.r2, "3", &act.pre3, c2, c3)?,
    ]);
    if plain {
        forward.push(activation(&act.pre3, &act.a3, c3)?);
    }
    forward.push(Op::Pool);
    Ok(forward)
}

/// Lin₁ in two parts: a GEMM per source (W₁ₓ·x_j + b₁), then per edge the
/// position part added (pre1).
fn lin1_forward(
    gpu: &Gpu,
    s: &SaShape,
    g: &SaInputs,
    act: &Activations,
    w: &Weights,
) -> Result<[Op; 4]> {
    let [ci, c1, _, _] = s.widths;
    let p = &w.params;
    let at = |name: &str| s.index(name);
    let chunk = s.chunk();
    let counts = Counts {
        count: g.counts,
        offset: 0,
    };
    let inputs = EdgeInputs {
        src_part: &act.src,
        pos: g.pos,
        centres: g.centres,
        w_pos: &p[at("w1pos")],
        nbr: g.nbr,
    };
    Ok([
        Op::Gemm(Gemm::new(
            gpu,
            GemmSpec::new(s.source_rows(), ci, c1).with_bias(),
            &act.x,
            &p[at("w1x")],
            Some(&p[at("b1")]),
            &act.src,
        )?),
        Op::Dispatch(edge_offsets(
            gpu,
            counts,
            chunk,
            s.offsets_layout(gpu),
            &act.offsets,
        )?),
        Op::CountEdges,
        Op::Dispatch(edge_hidden_packed(
            gpu,
            &inputs,
            counts,
            &act.offsets,
            chunk,
            Activation::None,
            &act.pre1,
        )?),
    ])
}

/// dout → dx, accumulating the parameter gradients: the forward in reverse.
fn backward_steps(
    gpu: &Gpu,
    s: &SaShape,
    g: &SaInputs,
    act: &Activations,
    grad: &Gradients,
    w: &Weights,
) -> Result<Vec<Backward>> {
    let [_, c1, c2, c3] = s.widths;
    let e = s.edges();
    let (p, gr) = (&w.params, &w.grads);
    let at = |name: &str| s.index(name);
    let plain = !s.kind.batchnorm();
    let hidden = s.kind.hidden();
    let layout = s.offsets_layout(gpu);
    // Lin₂ and Lin₃, whose bias follows the weight.
    let lin = |x: &GpuTensor<f32>,
               w: usize,
               dy: &GpuTensor<f32>,
               dxs: &GpuTensor<f32>,
               m,
               k,
               n|
     -> Result<LinearBackward> {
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
        )?
        // Over the packed edges: E rows of X and dY.
        .rows_from(
            &act.offsets,
            layout.edges_at(),
            (layout.parts_at(), layout.part_rows),
        )
    };
    // The activations' slopes over the E real edge rows only.
    let slope = |x: &GpuTensor<f32>, dy: &GpuTensor<f32>, dx: &GpuTensor<f32>, width: usize| {
        ActivationBackward::new(gpu, hidden, x, dy, dx, false)?
            .rows_from(gpu, &act.edge_count, 0, width)
            .map(Backward::Act)
    };
    let lin1 = lin1_backward(gpu, s, g, act, grad, w)?;
    let mut backward = vec![Backward::Pool];
    if plain {
        backward.push(slope(&act.pre3, &grad.da3, &grad.dpre3, c3)?);
    }
    backward.extend([
        Backward::Linear(lin(&act.r2, at("w3"), &grad.dpre3, &grad.dr2, e, c2, c3)?),
        slope(&act.y2, &grad.dr2, &grad.dy2, c2)?,
    ]);
    if !plain {
        backward.push(Backward::Bn(1));
    }
    backward.extend([
        Backward::Linear(lin(&act.r1, at("w2"), &grad.dpre2, &grad.dr1, e, c1, c2)?),
        slope(&act.y1, &grad.dr1, &grad.dy1, c1)?,
    ]);
    if !plain {
        backward.push(Backward::Bn(0));
    }
    backward.extend(lin1);
    Ok(backward)
}

/// Lin₁'s backward, in the order recorded: the per-edge part (dpre1 → dsrc,
/// scattered onto the sources, and dW_pos), then the per-source GEMM (dsrc →
/// dx, dW₁ₓ and db₁).
fn lin1_backward(
    gpu: &Gpu,
    s: &SaShape,
    g: &SaInputs,
    act: &Activations,
    grad: &Gradients,
    w: &Weights,
) -> Result<[Backward; 2]> {
    let [ci, c1, _, _] = s.widths;
    let (p, gr) = (&w.params, &w.grads);
    let at = |name: &str| s.index(name);
    // The first Linear's bias is b₁, after W_pos.
    let first = LinearBackward::new(
        gpu,
        s.source_rows(),
        ci,
        c1,
        LinearGrads {
            x: &act.x,
            w: &p[at("w1x")],
            dy: &grad.dsrc,
            dx: Some(&grad.dx),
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
            offsets: &act.offsets,
            dpre: &grad.dpre1,
            dsrc: &grad.dsrc,
            dwpos: &gr[at("w1pos")],
        },
    )?;
    Ok([Backward::Edges(edges), Backward::Linear(first)])
}
