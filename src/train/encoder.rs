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
        let (r, d, ff) = (s.rows(), s.d, s.ff);
        let given = |label: &str, t| given_or_zeros(gpu, "encoder layer input", label, t, r * d);
        let dropping = rate > 0.0;
        let t = |label: &str, n: usize| gpu.zeros::<f32>(label, &[n]);
        let params: Vec<GpuTensor<f32>> = p
            .named()
            .iter()
            .map(|(name, v)| gpu.tensor(name, &[v.len()], v))
            .collect::<Result<_>>()?;
        let grads: Vec<GpuTensor<f32>> = p
            .named()
            .iter()
            .map(|(name, v)| t(&format!("d {name}"), v.len()))
            .collect();
        let [g1, b1n, wqkv, bqkv, wo, bo, g2, b2n, w1, b1, w2, b2] = &params[..] else {
            unreachable!("twelve parameters")
        };
        let [dg1, db1n, dwqkv, dbqkv, dwo, dbo, dg2, db2n, dw1, db1, dw2, db2] = &grads[..] else {
            unreachable!("twelve gradients")
        };
        let (x, z1, qkv, att, x1) = (
            given("x", io.x)?,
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
        let rows = Rows::contiguous(r, d);
        let shape = AttnShape {
            batch: s.batch,
            tokens: s.tokens,
            heads: s.heads,
            head_dim: d / s.heads,
            q_begin: 0,
        };
        let bias = |m, k, n| GemmSpec::new(m, k, n).with_bias();
        let attn_params = uniform(gpu, "attention params", &AttnParams::new(shape));
        let mut forward = vec![
            Op::Dispatch(layernorm(gpu, &x, rows, g1, b1n, &z1)?),
            Op::Gemm(Gemm::new(
                gpu,
                bias(r, d, 3 * d),
                &z1,
                wqkv,
                Some(bqkv),
                &qkv,
            )?),
            Op::Dispatch(attention_with(gpu, &qkv, shape, &att, attn_params.clone())?),
            Op::Copy(0, 1),
        ];
        // With dropout a residual branch is computed into `branch`, then
        // dropped onto the stream; without, the GEMM accumulates into it.
        let branch = t("branch", if dropping { r * d } else { 1 });
        let gd = if dropping {
            t("g dropped", r * ff)
        } else {
            g.clone_handle()
        };
        let drop_fwd =
            |x: &GpuTensor<f32>, out: &GpuTensor<f32>, acc: bool| -> Result<Arc<Dropout>> {
                Ok(Arc::new(if acc {
                    Dropout::accumulating(gpu, rate, x, out)?
                } else {
                    Dropout::new(gpu, rate, x, out)?
                }))
            };
        let mut sites: Vec<(u32, Arc<Dropout>)> = Vec::new();
        let mut push_drop = |forward: &mut Vec<Op>,
                             site,
                             x: &GpuTensor<f32>,
                             out: &GpuTensor<f32>,
                             acc|
         -> Result<()> {
            let dr = drop_fwd(x, out, acc)?;
            sites.push((site, dr.clone()));
            forward.push(Op::Shared(dr));
            Ok(())
        };
        if dropping {
            forward.push(Op::Gemm(Gemm::new(
                gpu,
                bias(r, d, d),
                &att,
                wo,
                Some(bo),
                &branch,
            )?));
            push_drop(&mut forward, SITE_ATTN_BRANCH, &branch, &x1, true)?;
        } else {
            forward.push(Op::Gemm(Gemm::new(
                gpu,
                bias(r, d, d).accumulate(),
                &att,
                wo,
                Some(bo),
                &x1,
            )?));
        }
        forward.push(Op::Dispatch(layernorm(gpu, &x1, rows, g2, b2n, &z2)?));
        forward.push(Op::Gemm(Gemm::new(
            gpu,
            bias(r, d, ff),
            &z2,
            w1,
            Some(b1),
            &h,
        )?));
        forward.push(Op::Act(ActivationForward::new(
            gpu,
            Activation::Gelu,
            &h,
            &g,
        )?));
        if dropping {
            push_drop(&mut forward, SITE_FF_HIDDEN, &g, &gd, false)?;
        }
        forward.push(Op::Copy(1, 2));
        if dropping {
            forward.push(Op::Gemm(Gemm::new(
                gpu,
                bias(r, ff, d),
                &gd,
                w2,
                Some(b2),
                &branch,
            )?));
            push_drop(&mut forward, SITE_FF_BRANCH, &branch, &out, true)?;
        } else {
            forward.push(Op::Gemm(Gemm::new(
                gpu,
                bias(r, ff, d).accumulate(),
                &g,
                w2,
                Some(b2),
                &out,
            )?));
        }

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
            given("dx", io.dx)?,
        );
        let lin = |x: &GpuTensor<f32>,
                   w: &GpuTensor<f32>,
                   dy: &GpuTensor<f32>,
                   dxs: &GpuTensor<f32>,
                   dw: &GpuTensor<f32>,
                   dbias: &GpuTensor<f32>,
                   m,
                   k,
                   n| {
            let grads = LinearGrads {
                x,
                w,
                dy,
                dx: Some(dxs),
                dw,
                db: Some(dbias),
            };
            LinearBackward::new(gpu, m, k, n, grads, false, true)
        };
        let ln_back = |x: &GpuTensor<f32>, gamma, dy, dxs, dgamma, dbeta| {
            let grads = LayerNormGrads {
                x,
                gamma,
                dy,
                dx: dxs,
                dgamma,
                dbeta,
            };
            LayerNormBackward::new(gpu, r, d, LN_EPS, grads, true)
        };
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
        let mut backward: Vec<BackStep> = Vec::new();
        let mut drop_back = |backward: &mut Vec<BackStep>,
                             site,
                             x: &GpuTensor<f32>,
                             out: &GpuTensor<f32>|
         -> Result<()> {
            let dr = Arc::new(Dropout::new(gpu, rate, x, out)?);
            sites.push((site, dr.clone()));
            backward.push(Box::new(move |rec| dr.record(rec)));
            Ok(())
        };
        if dropping {
            drop_back(&mut backward, SITE_FF_BRANCH, &dout, &dbranch)?;
        }
        let ff2 = lin(&gd, w2, &dbranch, &dgd, dw2, db2, r, ff, d)?;
        backward.push(Box::new(move |rec| ff2.record(rec)));
        if dropping {
            drop_back(&mut backward, SITE_FF_HIDDEN, &dgd, &dg)?;
        }
        let gelu = ActivationBackward::new(gpu, Activation::Gelu, &h, &dg, &dh, false)?;
        let ff1 = lin(&z2, w1, &dh, &dz2, dw1, db1, r, d, ff)?;
        let ln2 = ln_back(&x1, g2, &dz2, &dx1, dg2, db2n)?;
        let (c_dout, c_dx1) = (dout.clone_handle(), dx1.clone_handle());
        backward.push(Box::new(move |rec| gelu.record(rec)));
        backward.push(Box::new(move |rec| ff1.record(rec)));
        // dx1 = dout + LN2's input gradient.
        backward.push(Box::new(move |rec| {
            rec.copy(&c_dout, &c_dx1).expect("same size")
        }));
        backward.push(Box::new(move |rec| ln2.record(rec)));
        let d_attn_branch = if dropping {
            drop_back(&mut backward, SITE_ATTN_BRANCH, &dx1, &dbranch)?;
            dbranch.clone_handle()
        } else {
            dx1.clone_handle()
        };
        let o = lin(&att, wo, &d_attn_branch, &datt, dwo, dbo, r, d, d)?;
        let attn = Arc::new(AttentionBackward::new(gpu, &qkv, &datt, &dqkv, shape)?);
        let proj = lin(&z1, wqkv, &dqkv, &dz1, dwqkv, dbqkv, r, d, 3 * d)?;
        let ln1 = ln_back(&x, g1, &dz1, &dx, dg1, db1n)?;
        let (c_dx1, c_dx, c_attn) = (dx1.clone_handle(), dx.clone_handle(), attn.clone());
        backward.push(Box::new(move |rec| o.record(rec)));
        backward.push(Box::new(move |rec| c_attn.record(rec)));
        backward.push(Box::new(move |rec| proj.record(rec)));
        // dx = dx1 + LN1's input gradient.
        backward.push(Box::new(move |rec| {
            rec.copy(&c_dx1, &c_dx).expect("same size")
        }));
        backward.push(Box::new(move |rec| ln1.record(rec)));
        let dropout = dropping.then(|| DropoutSites {
            rate,
            shape,
            attention: attn_params,
            sites,
            attention_backward: attn,
        });
        let copies = vec![x.clone_handle(), x1.clone_handle(), out.clone_handle()];
        Ok(EncoderLayerTrain {
            shape: s,
            x,
            out,
            dout,
            dx,
            params,
            grads,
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
