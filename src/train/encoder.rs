//! One pre-norm encoder layer for training (spec-models §1.2.4), forward
//! with its activations kept and backward, assembled from the training
//! kernels: x1 = x + Wo·MHA(LN1(x)) + bo, out = x1 + W2·GELU(W1·LN2(x1) + b1) + b2.
//! Weights are unfolded and stored [in, out]; every parameter has a
//! gradient tensor that the backward accumulates into (`zero_grads` first).
//! With a dropout rate (training: 0.1), dropout acts where the released
//! layer has it (spec-models §1.2.7): on the attention probabilities, the
//! attention branch, the FF hidden after GELU and the FF branch, each site
//! with its own seeded mask per step (`set_dropout_seed`), recomputed by the
//! backward. Rate 0 builds the layer without those dispatches (the
//! gradient-parity check's layer).

use std::sync::Arc;

use rand::Rng;

use crate::error::Result;
use crate::gpu::gemm::{Activation, Gemm, GemmSpec};
use crate::gpu::uniform;
use crate::gpu::{Dispatch, Gpu, GpuTensor, Recorder};
use crate::ops::activation::{ActivationBackward, ActivationForward};
use crate::ops::attention::backward::AttentionBackward;
use crate::ops::attention::{attention_with, AttnParams, AttnShape};
use crate::ops::dropout::{site_seed, Dropout};
use crate::ops::layernorm::backward::{LayerNormBackward, LayerNormGrads};
use crate::ops::layernorm::{layernorm, Rows, LN_EPS};
use crate::ops::linear::{LinearBackward, LinearGrads};
use crate::train::given_or_zeros;

/// Shape of one layer's batch: `batch` sequences of `tokens`, width d, heads, FF width.
#[derive(Clone, Copy, Debug)]
pub struct LayerShape {
    pub batch: usize,
    pub tokens: usize,
    pub d: usize,
    pub heads: usize,
    pub ff: usize,
}

impl LayerShape {
    fn rows(&self) -> usize {
        self.batch * self.tokens
    }
    /// The attention kernels' view of the batch (every token a query).
    fn attention(&self) -> AttnShape {
        AttnShape {
            batch: self.batch,
            tokens: self.tokens,
            heads: self.heads,
            head_dim: self.d / self.heads,
            q_begin: 0,
        }
    }
}

/// The layer's parameters in our layout ([in, out] matrices), as f32 host vectors.
#[derive(Clone, Debug, PartialEq)]
pub struct LayerParams {
    pub ln1: (Vec<f32>, Vec<f32>),
    pub wqkv: Vec<f32>,
    pub bqkv: Vec<f32>,
    pub wo: Vec<f32>,
    pub bo: Vec<f32>,
    pub ln2: (Vec<f32>, Vec<f32>),
    pub w1: Vec<f32>,
    pub b1: Vec<f32>,
    pub w2: Vec<f32>,
    pub b2: Vec<f32>,
}

impl LayerParams {
    /// Random values (tests): LayerNorm γ near 1.
    pub fn random(s: &LayerShape, rng: &mut impl Rng) -> Self {
        let mut v = |n: usize, lo: f32, hi: f32| -> Vec<f32> {
            (0..n).map(|_| rng.random_range(lo..hi)).collect()
        };
        let (d, ff) = (s.d, s.ff);
        let a = 1.0 / (d as f32).sqrt();
        LayerParams {
            ln1: (v(d, 0.8, 1.2), v(d, -0.1, 0.1)),
            wqkv: v(d * 3 * d, -a, a),
            bqkv: v(3 * d, -0.1, 0.1),
            wo: v(d * d, -a, a),
            bo: v(d, -0.1, 0.1),
            ln2: (v(d, 0.8, 1.2), v(d, -0.1, 0.1)),
            w1: v(d * ff, -a, a),
            b1: v(ff, -0.1, 0.1),
            w2: v(ff * d, -1.0 / (ff as f32).sqrt(), 1.0 / (ff as f32).sqrt()),
            b2: v(d, -0.1, 0.1),
        }
    }

    /// (name, values) in a fixed order (the gradients come back in it too).
    pub fn named(&self) -> Vec<(&'static str, &[f32])> {
        vec![
            ("ln1.gamma", &self.ln1.0),
            ("ln1.beta", &self.ln1.1),
            ("wqkv", &self.wqkv),
            ("bqkv", &self.bqkv),
            ("wo", &self.wo),
            ("bo", &self.bo),
            ("ln2.gamma", &self.ln2.0),
            ("ln2.beta", &self.ln2.1),
            ("w1", &self.w1),
            ("b1", &self.b1),
            ("w2", &self.w2),
            ("b2", &self.b2),
        ]
    }
}

/// One recorded step of the backward pass.
type BackStep = Box<dyn Fn(&mut Recorder)>;

enum Op {
    Dispatch(Dispatch),
    Gemm(Gemm),
    Act(ActivationForward),
    Shared(Arc<Dropout>),
    Copy(usize, usize),
}

/// Dropout site numbers within a layer (each site's seed mixes one in).
pub const SITE_PROBS: u32 = 0;
pub const SITE_ATTN_BRANCH: u32 = 1;
pub const SITE_FF_HIDDEN: u32 = 2;
pub const SITE_FF_BRANCH: u32 = 3;

/// What `set_dropout_seed` rewrites: the attention kernels' parameters and
/// each (site, dropout) pair, forward and backward alike.
struct DropoutSites {
    rate: f64,
    shape: AttnShape,
    attention: crate::gpu::Buffer,
    sites: Vec<(u32, Arc<Dropout>)>,
    attention_backward: Arc<AttentionBackward>,
}

/// The layer on the GPU: input `x`, output `out`, and for the backward the
/// output's gradient `dout` and the input's gradient `dx`.
pub struct EncoderLayerTrain {
    pub shape: LayerShape,
    pub x: GpuTensor<f32>,
    pub out: GpuTensor<f32>,
    pub dout: GpuTensor<f32>,
    pub dx: GpuTensor<f32>,
    /// Parameters and their gradients, in `LayerParams::named` order.
    pub params: Vec<GpuTensor<f32>>,
    pub grads: Vec<GpuTensor<f32>>,
    /// Tensors copies read from / write to (x, x1, out, dout, dx1, dx).
    copies: Vec<GpuTensor<f32>>,
    forward: Vec<Op>,
    backward: Vec<BackStep>,
    dropout: Option<DropoutSites>,
}

/// Where a layer of a stack reads its input and writes its input's
/// gradient: the previous stage's output and output gradient, read and
/// written in place, so nothing is copied between layers. `None`: a buffer
/// of the layer's own.
#[derive(Clone, Copy, Default)]
pub struct LayerIo<'a> {
    pub x: Option<&'a GpuTensor<f32>>,
    pub dx: Option<&'a GpuTensor<f32>>,
}

impl EncoderLayerTrain {
    /// The layer without dropout.
    pub fn new(gpu: &Gpu, s: LayerShape, p: &LayerParams) -> Result<Self> {
        Self::with_dropout(gpu, s, p, 0.0)
    }

    pub fn with_dropout(gpu: &Gpu, s: LayerShape, p: &LayerParams, rate: f64) -> Result<Self> {
        Self::chained(gpu, s, p, rate, LayerIo::default())
    }

    /// The layer reading `io.x` and writing `io.dx` where given ([rows, d]
    /// each; the layer's own `x` and `dx` are then those tensors).
    pub fn chained(
        gpu: &Gpu,
        s: LayerShape,
        p: &LayerParams,
        rate: f64,
        io: LayerIo<'_>,
    ) -> Result<Self> {
        let dropping = rate > 0.0;
        let w = Weights::upload(gpu, p)?;
        let act = Activations::new(gpu, &s, io.x, dropping)?;
        let attn_params = uniform(gpu, "attention params", &AttnParams::new(s.attention()));
        let mut drops = Dropouts {
            rate,
            sites: Vec::new(),
        };
        let mut forward = attention_block_forward(gpu, &s, &act, &w, &attn_params, &mut drops)?;
        forward.extend(ff_block_forward(gpu, &s, &act, &w, &mut drops)?);
        let grad = Gradients::new(gpu, &s, io.dx, dropping)?;
        let mut backward = ff_block_backward(gpu, &s, &act, &grad, &w, &mut drops)?;
        let (attention_steps, attn) =
            attention_block_backward(gpu, &s, &act, &grad, &w, &mut drops)?;
        backward.extend(attention_steps);
        let dropout = dropping.then(|| DropoutSites {
            rate,
            shape: s.attention(),
            attention: attn_params,
            sites: drops.sites,
            attention_backward: attn,
        });
        let copies = vec![
            act.x.clone_handle(),
            act.x1.clone_handle(),
            act.out.clone_handle(),
        ];
        Ok(EncoderLayerTrain {
            shape: s,
            x: act.x,
            out: act.out,
            dout: grad.dout,
            dx: grad.dx,
            params: w.params,
            grads: w.grads,
            copies,
            forward,
            backward,
            dropout,
        })
    }

    /// This step's dropout masks: every site draws from `seed` mixed with its
    /// number (a no-op without dropout).
    pub fn set_dropout_seed(&self, gpu: &Gpu, seed: u32) {
        let Some(sites) = &self.dropout else { return };
        let probs = site_seed(seed, SITE_PROBS);
        let p = AttnParams::new(sites.shape).with_dropout(probs, sites.rate);
        gpu.write_uniform(&sites.attention, &p);
        sites.attention_backward.set_dropout(gpu, probs, sites.rate);
        for (site, d) in &sites.sites {
            d.set_seed(gpu, site_seed(seed, *site));
        }
    }

    pub fn record_forward(&self, rec: &mut Recorder) {
        for op in &self.forward {
            match op {
                Op::Dispatch(d) => rec.dispatch(d),
                Op::Gemm(g) => g.record(rec),
                Op::Act(a) => a.record(rec),
                Op::Shared(d) => d.record(rec),
                Op::Copy(from, to) => rec
                    .copy(&self.copies[*from], &self.copies[*to])
                    .expect("same size"),
            }
        }
    }

    /// After `record_forward` of the same input: `dx` and the accumulated
    /// parameter gradients from `dout`.
    pub fn record_backward(&self, rec: &mut Recorder) {
        for step in &self.backward {
            step(rec);
        }
    }

    /// Zeroes every parameter gradient (on the GPU, in the step's recorder).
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

/// The parameters on the GPU and their zeroed gradients, both in
/// `LayerParams::named` order.
struct Weights {
    params: Vec<GpuTensor<f32>>,
    grads: Vec<GpuTensor<f32>>,
}

impl Weights {
    fn upload(gpu: &Gpu, p: &LayerParams) -> Result<Self> {
        let params = p
            .named()
            .iter()
            .map(|(name, v)| gpu.tensor(name, &[v.len()], v))
            .collect::<Result<_>>()?;
        let grads = p
            .named()
            .iter()
            .map(|(name, v)| gpu.zeros::<f32>(&format!("d {name}"), &[v.len()]))
            .collect();
        Ok(Weights { params, grads })
    }
}

/// The forward's buffers, kept for the backward: z1 = LN1(x), qkv, the
/// attention output att, x1, z2 = LN2(x1), the FF hidden h and g = GELU(h).
struct Activations {
    x: GpuTensor<f32>,
    z1: GpuTensor<f32>,
    qkv: GpuTensor<f32>,
    att: GpuTensor<f32>,
    x1: GpuTensor<f32>,
    z2: GpuTensor<f32>,
    h: GpuTensor<f32>,
    g: GpuTensor<f32>,
    out: GpuTensor<f32>,
    /// With dropout, each residual branch before it is dropped onto the stream.
    branch: GpuTensor<f32>,
    /// g after dropout (g itself without).
    gd: GpuTensor<f32>,
}

impl Activations {
    fn new(
        gpu: &Gpu,
        s: &LayerShape,
        given_x: Option<&GpuTensor<f32>>,
        dropping: bool,
    ) -> Result<Self> {
        let (r, d, ff) = (s.rows(), s.d, s.ff);
        let t = |label: &str, n: usize| gpu.zeros::<f32>(label, &[n]);
        let (x, z1, qkv, att, x1) = (
            given_or_zeros(gpu, "encoder layer input", "x", given_x, r * d)?,
            t("z1", r * d),
            t("qkv", r * 3 * d),
            t("att", r * d),
            t("x1", r * d),
        );
        let (z2, h, g, out) = (
            t("z2", r * d),
            t("h", r * ff),
            t("g", r * ff),
            t("out", r * d),
        );
        // With dropout a residual branch is computed into `branch`, then
        // dropped onto the stream; without, the GEMM accumulates into it.
        let branch = t("branch", if dropping { r * d } else { 1 });
        let gd = if dropping {
            t("g dropped", r * ff)
        } else {
            g.clone_handle()
        };
        Ok(Activations {
            x,
            z1,
            qkv,
            att,
            x1,
            z2,
            h,
            g,
            out,
            branch,
            gd,
        })
    }
}

/// The backward's buffers: the gradient of each activation, named after it.
struct Gradients {
    dout: GpuTensor<f32>,
    dg: GpuTensor<f32>,
    dh: GpuTensor<f32>,
    dz2: GpuTensor<f32>,
    dx1: GpuTensor<f32>,
    datt: GpuTensor<f32>,
    dqkv: GpuTensor<f32>,
    dz1: GpuTensor<f32>,
    dx: GpuTensor<f32>,
    dbranch: GpuTensor<f32>,
    dgd: GpuTensor<f32>,
}

impl Gradients {
    fn new(
        gpu: &Gpu,
        s: &LayerShape,
        given_dx: Option<&GpuTensor<f32>>,
        dropping: bool,
    ) -> Result<Self> {
        let (r, d, ff) = (s.rows(), s.d, s.ff);
        let t = |label: &str, n: usize| gpu.zeros::<f32>(label, &[n]);
        let (dout, dg, dh, dz2, dx1) = (
            t("dout", r * d),
            t("dg", r * ff),
            t("dh", r * ff),
            t("dz2", r * d),
            t("dx1", r * d),
        );
        let (datt, dqkv, dz1, dx) = (
            t("datt", r * d),
            t("dqkv", r * 3 * d),
            t("dz1", r * d),
            given_or_zeros(gpu, "encoder layer input", "dx", given_dx, r * d)?,
        );
        // With dropout: dbranch = the dropped stream gradient (same masks),
        // dgd the gradient of the dropped FF hidden.
        let dbranch = if dropping {
            t("d branch", r * d)
        } else {
            dout.clone_handle()
        };
        let dgd = if dropping {
            t("d g dropped", r * ff)
        } else {
            dg.clone_handle()
        };
        Ok(Gradients {
            dout,
            dg,
            dh,
            dz2,
            dx1,
            datt,
            dqkv,
            dz1,
            dx,
            dbranch,
            dgd,
        })
    }
}

/// The layer's dropouts as they are made, with their sites, for
/// `DropoutSites` (`rate` 0: none are made).
struct Dropouts {
    rate: f64,
    sites: Vec<(u32, Arc<Dropout>)>,
}

impl Dropouts {
    fn enabled(&self) -> bool {
        self.rate > 0.0
    }

    /// Dropout of `x` into `out` (added onto it if `accumulate`) at `site`.
    fn add(
        &mut self,
        gpu: &Gpu,
        site: u32,
        x: &GpuTensor<f32>,
        out: &GpuTensor<f32>,
        accumulate: bool,
    ) -> Result<Arc<Dropout>> {
        let dr = Arc::new(if accumulate {
            Dropout::accumulating(gpu, self.rate, x, out)?
        } else {
            Dropout::new(gpu, self.rate, x, out)?
        });
        self.sites.push((site, dr.clone()));
        Ok(dr)
    }
}

/// The attention block: x1 = x + Wo·MHA(LN1(x)) + bo.
fn attention_block_forward(
    gpu: &Gpu,
    s: &LayerShape,
    act: &Activations,
    w: &Weights,
    attn_params: &crate::gpu::Buffer,
    drops: &mut Dropouts,
) -> Result<Vec<Op>> {
    let [g1, b1n, wqkv, bqkv, wo, bo, _, _, _, _, _, _] = &w.params[..] else {
        unreachable!("twelve parameters")
    };
    let (r, d) = (s.rows(), s.d);
    let bias = |m, k, n| GemmSpec::new(m, k, n).with_bias();
    let mut forward = vec![
        Op::Dispatch(layernorm(
            gpu,
            &act.x,
            Rows::contiguous(r, d),
            g1,
            b1n,
            &act.z1,
        )?),
        Op::Gemm(Gemm::new(
            gpu,
            bias(r, d, 3 * d),
            &act.z1,
            wqkv,
            Some(bqkv),
            &act.qkv,
        )?),
        Op::Dispatch(attention_with(
            gpu,
            &act.qkv,
            s.attention(),
            &act.att,
            attn_params.clone(),
        )?),
        // x1 starts as x, the residual the branch is added onto.
        Op::Copy(0, 1),
    ];
    if drops.enabled() {
        forward.push(Op::Gemm(Gemm::new(
            gpu,
            bias(r, d, d),
            &act.att,
            wo,
            Some(bo),
            &act.branch,
        )?));
        let dr = drops.add(gpu, SITE_ATTN_BRANCH, &act.branch, &act.x1, true)?;
        forward.push(Op::Shared(dr));
    } else {
        forward.push(Op::Gemm(Gemm::new(
            gpu,
            bias(r, d, d).accumulate(),
            &act.att,
            wo,
            Some(bo),
            &act.x1,
        )?));
    }
    Ok(forward)
}

/// The feed-forward block: out = x1 + W2·GELU(W1·LN2(x1) + b1) + b2.
fn ff_block_forward(
    gpu: &Gpu,
    s: &LayerShape,
    act: &Activations,
    w: &Weights,
    drops: &mut Dropouts,
) -> Result<Vec<Op>> {
    let [_, _, _, _, _, _, g2, b2n, w1, b1, w2, b2] = &w.params[..] else {
        unreachable!("twelve parameters")
    };
    let (r, d, ff) = (s.rows(), s.d, s.ff);
    let dropping = drops.enabled();
    let bias = |m, k, n| GemmSpec::new(m, k, n).with_bias();
    let mut forward = vec![
        Op::Dispatch(layernorm(
            gpu,
            &act.x1,
            Rows::contiguous(r, d),
            g2,
            b2n,
            &act.z2,
        )?),
        Op::Gemm(Gemm::new(
            gpu,
            bias(r, d, ff),
            &act.z2,
            w1,
            Some(b1),
            &act.h,
        )?),
        Op::Act(ActivationForward::new(
            gpu,
            Activation::Gelu,
            &act.h,
            &act.g,
        )?),
    ];
    if dropping {
        let dr = drops.add(gpu, SITE_FF_HIDDEN, &act.g, &act.gd, false)?;
        forward.push(Op::Shared(dr));
    }
    // out starts as x1, the residual.
    forward.push(Op::Copy(1, 2));
    if dropping {
        forward.push(Op::Gemm(Gemm::new(
            gpu,
            bias(r, ff, d),
            &act.gd,
            w2,
            Some(b2),
            &act.branch,
        )?));
        let dr = drops.add(gpu, SITE_FF_BRANCH, &act.branch, &act.out, true)?;
        forward.push(Op::Shared(dr));
    } else {
        forward.push(Op::Gemm(Gemm::new(
            gpu,
            bias(r, ff, d).accumulate(),
            &act.g,
            w2,
            Some(b2),
            &act.out,
        )?));
    }
    Ok(forward)
}

/// The feed-forward block's backward: dout → dx1 (through the residual and
/// LN2), each dropout with its forward's mask, accumulating its gradients.
fn ff_block_backward(
    gpu: &Gpu,
    s: &LayerShape,
    act: &Activations,
    grad: &Gradients,
    w: &Weights,
    drops: &mut Dropouts,
) -> Result<Vec<BackStep>> {
    let [_, _, _, _, _, _, g2, _, w1, _, w2, _] = &w.params[..] else {
        unreachable!("twelve parameters")
    };
    let [_, _, _, _, _, _, dg2, db2n, dw1, db1, dw2, db2] = &w.grads[..] else {
        unreachable!("twelve gradients")
    };
    let (r, d, ff) = (s.rows(), s.d, s.ff);
    let dropping = drops.enabled();
    let mut backward: Vec<BackStep> = Vec::new();
    if dropping {
        let dr = drops.add(gpu, SITE_FF_BRANCH, &grad.dout, &grad.dbranch, false)?;
        backward.push(Box::new(move |rec| dr.record(rec)));
    }
    let ff2 = linear_backward(
        gpu,
        &act.gd,
        w2,
        &grad.dbranch,
        &grad.dgd,
        (dw2, db2),
        [r, ff, d],
    )?;
    backward.push(Box::new(move |rec| ff2.record(rec)));
    if dropping {
        let dr = drops.add(gpu, SITE_FF_HIDDEN, &grad.dgd, &grad.dg, false)?;
        backward.push(Box::new(move |rec| dr.record(rec)));
    }
    let gelu = ActivationBackward::new(gpu, Activation::Gelu, &act.h, &grad.dg, &grad.dh, false)?;
    let ff1 = linear_backward(
        gpu,
        &act.z2,
        w1,
        &grad.dh,
        &grad.dz2,
        (dw1, db1),
        [r, d, ff],
    )?;
    let ln2 = layernorm_backward(gpu, s, &act.x1, g2, &grad.dz2, &grad.dx1, (dg2, db2n))?;
    let (c_dout, c_dx1) = (grad.dout.clone_handle(), grad.dx1.clone_handle());
    backward.push(Box::new(move |rec| gelu.record(rec)));
    backward.push(Box::new(move |rec| ff1.record(rec)));
    // dx1 = dout + LN2's input gradient.
    backward.push(Box::new(move |rec| {
        rec.copy(&c_dout, &c_dx1).expect("same size")
    }));
    backward.push(Box::new(move |rec| ln2.record(rec)));
    Ok(backward)
}

/// The attention block's backward: dx1 → dx (through the residual and LN1),
/// accumulating its gradients. Also returns the attention backward, whose
/// dropout on the probabilities `set_dropout_seed` sets.
fn attention_block_backward(
    gpu: &Gpu,
    s: &LayerShape,
    act: &Activations,
    grad: &Gradients,
    w: &Weights,
    drops: &mut Dropouts,
) -> Result<(Vec<BackStep>, Arc<AttentionBackward>)> {
    let [g1, _, wqkv, _, wo, _, _, _, _, _, _, _] = &w.params[..] else {
        unreachable!("twelve parameters")
    };
    let [dg1, db1n, dwqkv, dbqkv, dwo, dbo, _, _, _, _, _, _] = &w.grads[..] else {
        unreachable!("twelve gradients")
    };
    let (r, d) = (s.rows(), s.d);
    let mut backward: Vec<BackStep> = Vec::new();
    let d_attn_branch = if drops.enabled() {
        let dr = drops.add(gpu, SITE_ATTN_BRANCH, &grad.dx1, &grad.dbranch, false)?;
        backward.push(Box::new(move |rec| dr.record(rec)));
        grad.dbranch.clone_handle()
    } else {
        grad.dx1.clone_handle()
    };
    let o = linear_backward(
        gpu,
        &act.att,
        wo,
        &d_attn_branch,
        &grad.datt,
        (dwo, dbo),
        [r, d, d],
    )?;
    let attn = Arc::new(AttentionBackward::new(
        gpu,
        &act.qkv,
        &grad.datt,
        &grad.dqkv,
        s.attention(),
    )?);
    let proj = linear_backward(
        gpu,
        &act.z1,
        wqkv,
        &grad.dqkv,
        &grad.dz1,
        (dwqkv, dbqkv),
        [r, d, 3 * d],
    )?;
    let ln1 = layernorm_backward(gpu, s, &act.x, g1, &grad.dz1, &grad.dx, (dg1, db1n))?;
    let (c_dx1, c_dx, c_attn) = (
        grad.dx1.clone_handle(),
        grad.dx.clone_handle(),
        attn.clone(),
    );
    backward.push(Box::new(move |rec| o.record(rec)));
    backward.push(Box::new(move |rec| c_attn.record(rec)));
    backward.push(Box::new(move |rec| proj.record(rec)));
    // dx = dx1 + LN1's input gradient.
    backward.push(Box::new(move |rec| {
        rec.copy(&c_dx1, &c_dx).expect("same size")
    }));
    backward.push(Box::new(move |rec| ln1.record(rec)));
    Ok((backward, attn))
}

/// A Linear's backward [m, k] → [m, n]: dx from dy, dW and db accumulated.
fn linear_backward(
    gpu: &Gpu,
    x: &GpuTensor<f32>,
    w: &GpuTensor<f32>,
    dy: &GpuTensor<f32>,
    dx: &GpuTensor<f32>,
    (dw, db): (&GpuTensor<f32>, &GpuTensor<f32>),
    [m, k, n]: [usize; 3],
) -> Result<LinearBackward> {
    let grads = LinearGrads {
        x,
        w,
        dy,
        dx: Some(dx),
        dw,
        db: Some(db),
    };
    LinearBackward::new(gpu, m, k, n, grads, false, true)
}

/// A LayerNorm's backward over the layer's rows: dx from dy, dγ and dβ accumulated.
fn layernorm_backward(
    gpu: &Gpu,
    s: &LayerShape,
    x: &GpuTensor<f32>,
    gamma: &GpuTensor<f32>,
    dy: &GpuTensor<f32>,
    dx: &GpuTensor<f32>,
    (dgamma, dbeta): (&GpuTensor<f32>, &GpuTensor<f32>),
) -> Result<LayerNormBackward> {
    let grads = LayerNormGrads {
        x,
        gamma,
        dy,
        dx,
        dgamma,
        dbeta,
    };
    LayerNormBackward::new(gpu, s.rows(), s.d, LN_EPS, grads, true)
}
