//! MπNets' MLPs for training, after the SA layers: fc_layer (Linear,
//! GroupNorm + LeakyReLU, twice, Linear) → pc code; the joint encoder →
//! joint code; the decoder, whose first Linear is kept as its pc-code and
//! joint-code column blocks (no concatenation buffer) → Δq̃. Their forward
//! and backward steps, with the activations the backward reads.

use super::official::Registry;
use super::Step;
use crate::error::Result;
use crate::gpu::gemm::{Activation, Gemm, GemmSpec};
use crate::gpu::{Gpu, GpuTensor};
use crate::model::mpinets::{MpiNetsConfig, MpiNetsWeights};
use crate::ops::activation::{ActivationBackward, ActivationForward};
use crate::ops::groupnorm::backward::{GroupNormBackward, GroupNormGrads};
use crate::ops::groupnorm::{group_norm, GroupNormShape};
use crate::ops::linear::{LinearBackward, LinearGrads};

/// A Linear's registered weight blocks and bias.
type Lin = (Vec<usize>, usize);

/// The MLPs' parameters in the registry.
pub(super) struct MlpIds {
    fc: Vec<Lin>,
    /// fc_layer's two GroupNorms (γ, β).
    gns: Vec<(usize, usize)>,
    joint: Vec<Lin>,
    decoder: Vec<Lin>,
}

impl MlpIds {
    /// Registers the MLPs' parameters (after the SA layers': the official order).
    // The layers index two width lists at once.
    #[allow(clippy::needless_range_loop)]
    pub fn register(reg: &mut Registry<'_>, w: &MpiNetsWeights) -> Result<Self> {
        let c = &w.config;
        let fc = c.fc;
        let mut ids = MlpIds {
            fc: Vec::new(),
            gns: Vec::new(),
            joint: Vec::new(),
            decoder: Vec::new(),
        };
        for l in 0..3 {
            let name = format!("point_cloud_encoder.fc_layer.{}", 3 * l);
            ids.fc.push(reg.linear(&name, w, &[fc[l]], false)?);
            if l < 2 {
                let g = format!("point_cloud_encoder.fc_layer.{}", 3 * l + 1);
                ids.gns.push((
                    reg.plain(&format!("{g}.weight"), w)?,
                    reg.plain(&format!("{g}.bias"), w)?,
                ));
            }
        }
        let je = &c.joint_encoder;
        for l in 0..je.len() - 1 {
            let name = format!("feature_encoder.{}", 2 * l);
            ids.joint.push(reg.linear(&name, w, &[je[l]], false)?);
        }
        let dec = &c.decoder;
        for l in 0..dec.len() - 1 {
            let splits = if l == 0 {
                vec![fc[3], joint_width(c)]
            } else {
                vec![dec[l]]
            };
            ids.decoder
                .push(reg.linear(&format!("decoder.{}", 2 * l), w, &splits, false)?);
        }
        Ok(ids)
    }
}

fn joint_width(c: &MpiNetsConfig) -> usize {
    *c.joint_encoder.last().expect("validated")
}

/// The MLPs' forward and backward steps, and the tensors they share.
pub(super) struct Mlps {
    pub forward: Vec<Step>,
    pub backward: Vec<Step>,
    /// Δq̃ [B, dof] (the decoder's last output) and its gradient.
    pub delta: GpuTensor<f32>,
    pub ddelta: GpuTensor<f32>,
}

/// What every stage needs: the device, the batch, the registered parameters.
struct Ctx<'a> {
    gpu: &'a Gpu,
    batch: usize,
    reg: &'a Registry<'a>,
}

impl Ctx<'_> {
    fn rows(&self, label: &str, width: usize) -> GpuTensor<f32> {
        self.gpu.zeros::<f32>(label, &[self.batch * width])
    }

    fn gn_shape(&self, c: &MpiNetsConfig, l: usize) -> GroupNormShape {
        GroupNormShape {
            rows: self.batch,
            channels: c.fc[l + 1],
            groups: c.groups,
            activation: Activation::LeakyRelu,
        }
    }

    /// y = x·W + b (LeakyReLU when `act`) as one GEMM step.
    fn linear(
        &self,
        (k, n, act): (usize, usize, bool),
        x: &GpuTensor<f32>,
        (wid, bid): (usize, usize),
        y: &GpuTensor<f32>,
    ) -> Result<Gemm> {
        let spec = GemmSpec::new(self.batch, k, n).with_bias();
        let spec = if act {
            spec.activation(Activation::LeakyRelu)
        } else {
            spec
        };
        let (w, b) = (self.reg.param(wid), self.reg.param(bid));
        Gemm::new(self.gpu, spec, x, &w, Some(&b), y)
    }

    /// A Linear's backward: dW (and db when `bid`), and dx when asked.
    #[allow(clippy::too_many_arguments)]
    fn linear_back(
        &self,
        x: &GpuTensor<f32>,
        wid: usize,
        bid: Option<usize>,
        dy: &GpuTensor<f32>,
        dx: Option<&GpuTensor<f32>>,
        k: usize,
        n: usize,
    ) -> Result<Step> {
        let (wt, dw) = (self.reg.param(wid), self.reg.grad(wid));
        let db = bid.map(|b| self.reg.grad(b));
        let back = LinearBackward::new(
            self.gpu,
            self.batch,
            k,
            n,
            LinearGrads {
                x,
                w: &wt,
                dy,
                dx,
                dw: &dw,
                db: db.as_ref(),
            },
            false,
            true,
        )?;
        Ok(Box::new(move |rec| back.record(rec)))
    }

    /// LeakyReLU's backward from its output (it keeps the sign, so the
    /// output gives the slope).
    fn leaky_back(
        &self,
        post: &GpuTensor<f32>,
        d: &GpuTensor<f32>,
        dpre: &GpuTensor<f32>,
    ) -> Result<Step> {
        let back = ActivationBackward::new(self.gpu, Activation::LeakyRelu, post, d, dpre, false)?;
        Ok(Box::new(move |rec| back.record(rec)))
    }
}

/// The activations the backward reads.
struct Acts {
    /// fc_layer: the three Linears' outputs (the last is the pc code) and
    /// the two GroupNorm + LeakyReLU outputs.
    fc_z: Vec<GpuTensor<f32>>,
    fc_a: Vec<GpuTensor<f32>>,
    joint: Vec<GpuTensor<f32>>,
    decoder: Vec<GpuTensor<f32>>,
}

/// The MLPs on SA3's output `sa3` (its gradient into `dsa3`) and the joints `q`.
pub(super) fn mlps(
    gpu: &Gpu,
    reg: &Registry<'_>,
    ids: &MlpIds,
    c: &MpiNetsConfig,
    batch: usize,
    (sa3, dsa3): (&GpuTensor<f32>, &GpuTensor<f32>),
    q: &GpuTensor<f32>,
) -> Result<Mlps> {
    let cx = Ctx { gpu, batch, reg };
    let (fc, je, dec) = (c.fc, &c.joint_encoder, &c.decoder);
    let acts = Acts {
        fc_z: (0..3).map(|l| cx.rows("fc pre", fc[l + 1])).collect(),
        fc_a: (0..2).map(|l| cx.rows("fc normed", fc[l + 1])).collect(),
        joint: (0..je.len() - 1)
            .map(|l| cx.rows("joint", je[l + 1]))
            .collect(),
        decoder: (0..dec.len() - 1)
            .map(|l| cx.rows("decoder", dec[l + 1]))
            .collect(),
    };
    let joint = acts.joint.last().unwrap_or(q).clone_handle();
    let forward = forward_steps(&cx, ids, &acts, c, sa3, q)?;
    let ddelta = cx.rows("d delta", c.dof());
    let (mut backward, dpc, djoint) = decoder_backward(&cx, ids, &acts, c, &joint, &ddelta)?;
    backward.extend(joint_backward(&cx, ids, &acts, c, q, &djoint)?);
    backward.extend(fc_backward(&cx, ids, &acts, c, (sa3, dsa3), &dpc)?);
    Ok(Mlps {
        forward,
        backward,
        delta: acts.decoder.last().expect("validated").clone_handle(),
        ddelta,
    })
}

fn forward_steps(
    cx: &Ctx<'_>,
    ids: &MlpIds,
    acts: &Acts,
    c: &MpiNetsConfig,
    sa3: &GpuTensor<f32>,
    q: &GpuTensor<f32>,
) -> Result<Vec<Step>> {
    let (fc, je, dec) = (c.fc, &c.joint_encoder, &c.decoder);
    let mut forward: Vec<Step> = Vec::new();
    let mut fc_in = sa3.clone_handle();
    for l in 0..3 {
        let (w, b) = (ids.fc[l].0[0], ids.fc[l].1);
        let gm = cx.linear((fc[l], fc[l + 1], false), &fc_in, (w, b), &acts.fc_z[l])?;
        forward.push(Box::new(move |rec| gm.record(rec)));
        if l < 2 {
            let (gamma, beta) = ids.gns[l];
            let (gamma, beta) = (cx.reg.param(gamma), cx.reg.param(beta));
            let shape = cx.gn_shape(c, l);
            let d = group_norm(cx.gpu, &acts.fc_z[l], shape, &gamma, &beta, &acts.fc_a[l])?;
            forward.push(Box::new(move |rec| rec.dispatch(&d)));
            fc_in = acts.fc_a[l].clone_handle();
        }
    }
    let mut je_in = q.clone_handle();
    for l in 0..je.len() - 1 {
        let last = l + 2 == je.len();
        let (w, b) = (ids.joint[l].0[0], ids.joint[l].1);
        let gm = cx.linear((je[l], je[l + 1], !last), &je_in, (w, b), &acts.joint[l])?;
        forward.push(Box::new(move |rec| gm.record(rec)));
        je_in = acts.joint[l].clone_handle();
    }
    let pc = &acts.fc_z[2];
    for l in 0..dec.len() - 1 {
        let (ids_l, b) = &ids.decoder[l];
        if l == 0 {
            // [pc, joint]·W + b = pc·W_pc + b + joint·W_joint, then the activation.
            let pre = cx.rows("decoder pre", dec[1]);
            let a = cx.linear((fc[3], dec[1], false), pc, (ids_l[0], *b), &pre)?;
            let spec = GemmSpec::new(cx.batch, joint_width(c), dec[1]).accumulate();
            let j = Gemm::new(cx.gpu, spec, &je_in, &cx.reg.param(ids_l[1]), None, &pre)?;
            let act =
                ActivationForward::new(cx.gpu, Activation::LeakyRelu, &pre, &acts.decoder[0])?;
            forward.push(Box::new(move |rec| {
                a.record(rec);
                j.record(rec);
                act.record(rec);
            }));
        } else {
            let last = l + 2 == dec.len();
            let x = &acts.decoder[l - 1];
            let gm = cx.linear(
                (dec[l], dec[l + 1], !last),
                x,
                (ids_l[0], *b),
                &acts.decoder[l],
            )?;
            forward.push(Box::new(move |rec| gm.record(rec)));
        }
    }
    Ok(forward)
}

/// The decoder's backward, last layer first, from Δq̃'s gradient; returns its
/// steps and the gradients of the pc code and the joint code.
fn decoder_backward(
    cx: &Ctx<'_>,
    ids: &MlpIds,
    acts: &Acts,
    c: &MpiNetsConfig,
    joint: &GpuTensor<f32>,
    ddelta: &GpuTensor<f32>,
) -> Result<(Vec<Step>, GpuTensor<f32>, GpuTensor<f32>)> {
    let (fc, dec) = (c.fc, &c.decoder);
    let mut backward: Vec<Step> = Vec::new();
    // d_post[l] is the gradient of acts.decoder[l], d_pre[l] of its pre-activation.
    let d_post: Vec<GpuTensor<f32>> = (0..dec.len() - 1)
        .map(|l| cx.rows("d decoder", dec[l + 1]))
        .collect();
    let d_pre: Vec<GpuTensor<f32>> = (0..dec.len() - 1)
        .map(|l| cx.rows("d decoder pre", dec[l + 1]))
        .collect();
    let dpc = cx.rows("d pc code", fc[3]);
    let djoint = cx.rows("d joint code", joint_width(c));
    for l in (0..dec.len() - 1).rev() {
        let last = l + 2 == dec.len();
        let dy = if last { ddelta } else { &d_pre[l] };
        if !last {
            backward.push(cx.leaky_back(&acts.decoder[l], &d_post[l], &d_pre[l])?);
        }
        let (ids_l, b) = &ids.decoder[l];
        if l == 0 {
            let pc = &acts.fc_z[2];
            let a = cx.linear_back(pc, ids_l[0], Some(*b), dy, Some(&dpc), fc[3], dec[1])?;
            let jw = joint_width(c);
            let j = cx.linear_back(joint, ids_l[1], None, dy, Some(&djoint), jw, dec[1])?;
            backward.push(Box::new(move |rec| {
                a(rec);
                j(rec);
            }));
        } else {
            let x = &acts.decoder[l - 1];
            let dx = Some(&d_post[l - 1]);
            backward.push(cx.linear_back(x, ids_l[0], Some(*b), dy, dx, dec[l], dec[l + 1])?);
        }
    }
    Ok((backward, dpc, djoint))
}

/// The joint encoder's backward from the joint code's gradient (its input q
/// needs none).
fn joint_backward(
    cx: &Ctx<'_>,
    ids: &MlpIds,
    acts: &Acts,
    c: &MpiNetsConfig,
    q: &GpuTensor<f32>,
    djoint: &GpuTensor<f32>,
) -> Result<Vec<Step>> {
    let je = &c.joint_encoder;
    let mut backward: Vec<Step> = Vec::new();
    let d_post: Vec<GpuTensor<f32>> = (0..je.len() - 1)
        .map(|l| cx.rows("d joint", je[l + 1]))
        .collect();
    let d_pre: Vec<GpuTensor<f32>> = (0..je.len() - 1)
        .map(|l| cx.rows("d joint pre", je[l + 1]))
        .collect();
    for l in (0..je.len() - 1).rev() {
        let last = l + 2 == je.len();
        let dy = if last {
            djoint
        } else {
            backward.push(cx.leaky_back(&acts.joint[l], &d_post[l], &d_pre[l])?);
            &d_pre[l]
        };
        let (ids_l, b) = &ids.joint[l];
        let (x, dx) = if l == 0 {
            (q, None)
        } else {
            (&acts.joint[l - 1], Some(&d_post[l - 1]))
        };
        backward.push(cx.linear_back(x, ids_l[0], Some(*b), dy, dx, je[l], je[l + 1])?);
    }
    Ok(backward)
}

/// fc_layer's backward: the pc code's gradient → Lin₂ → GN₁ → Lin₁ → GN₀ →
/// Lin₀ → SA3's output gradient `dsa3`.
fn fc_backward(
    cx: &Ctx<'_>,
    ids: &MlpIds,
    acts: &Acts,
    c: &MpiNetsConfig,
    (sa3, dsa3): (&GpuTensor<f32>, &GpuTensor<f32>),
    dpc: &GpuTensor<f32>,
) -> Result<Vec<Step>> {
    let fc = c.fc;
    let mut backward: Vec<Step> = Vec::new();
    let d_normed: Vec<GpuTensor<f32>> = (0..2).map(|l| cx.rows("d fc normed", fc[l + 1])).collect();
    let d_pre: Vec<GpuTensor<f32>> = (0..2).map(|l| cx.rows("d fc pre", fc[l + 1])).collect();
    for l in (0..3).rev() {
        let dy = if l == 2 { dpc } else { &d_pre[l] };
        if l < 2 {
            let (gamma, beta) = ids.gns[l];
            let gb = GroupNormBackward::new(
                cx.gpu,
                cx.gn_shape(c, l),
                GroupNormGrads {
                    x: &acts.fc_z[l],
                    gamma: &cx.reg.param(gamma),
                    out: &acts.fc_a[l],
                    dout: &d_normed[l],
                    dx: &d_pre[l],
                    dgamma: &cx.reg.grad(gamma),
                    dbeta: &cx.reg.grad(beta),
                },
            )?;
            backward.push(Box::new(move |rec| gb.record(rec)));
        }
        let (ids_l, b) = &ids.fc[l];
        let (x, dx) = if l == 0 {
            (sa3, dsa3)
        } else {
            (&acts.fc_a[l - 1], &d_normed[l - 1])
        };
        backward.push(cx.linear_back(x, ids_l[0], Some(*b), dy, Some(dx), fc[l], fc[l + 1])?);
    }
    Ok(backward)
}
