//! MπNets for training (spec-models §3.2, §3.4): the forward of
//! `model::mpinets` with its activations kept, and the backward, from the
//! training kernels. Sampling as the inference model (pointnet2_ops' FPS and
//! ball query) → SA1, SA2 (`SaKind::MpiNets` layers; the 1/r of
//! pointnet2_ops' relative positions is applied to the positions, by a 4×4
//! diagonal GEMM, so the position weights stay in the official units) → SA3
//! over all SA2 centres on absolute positions → fc_layer (Linear,
//! GroupNorm + LeakyReLU, twice, Linear) → pc code; the joint encoder → joint
//! code; the decoder, whose first Linear is kept as its pc-code and
//! joint-code column blocks (no concatenation buffer) → Δq̃.
//!
//! Every parameter is held [in, out]; `export` writes the official names and
//! layouts back. MπNets has no dropout and no BatchNorm, so training and
//! inference forwards are the same function.

use std::collections::BTreeMap;

use crate::error::{Error, Result};
use crate::gpu::gemm::{Activation, Gemm, GemmSpec};
use crate::gpu::{Gpu, GpuTensor, Recorder};
use crate::model::fps::FpsRule;
use crate::model::mpinets::{MpiNetsConfig, MpiNetsWeights};
use crate::model::sampling::{Sampling, SamplingShape};
use crate::model::weights::Tensor;
use crate::ops::activation::{ActivationBackward, ActivationForward};
use crate::ops::groupnorm::backward::{GroupNormBackward, GroupNormGrads};
use crate::ops::groupnorm::{group_norm, GroupNormShape};
use crate::ops::linear::{LinearBackward, LinearGrads};
use crate::train::sa::{SaInputs, SaKind, SaLayerTrain, SaShape};

type Step = Box<dyn Fn(&mut Recorder)>;

/// Where an official weight's columns come from: parameter `param` ([in,
/// out]) fills input columns `first..first + inputs`.
struct Block {
    param: usize,
    first: usize,
    inputs: usize,
}

/// One official tensor and how it is assembled from our parameters.
enum Official {
    /// A Linear / conv weight [out, in(, 1, 1)] from column blocks.
    Weight {
        name: String,
        shape: Vec<usize>,
        blocks: Vec<Block>,
    },
    /// A vector held as is (biases, GroupNorm affine).
    Plain { name: String, param: usize },
}

pub struct MpiNetsTrain {
    pub config: MpiNetsConfig,
    pub batch: usize,
    /// Input [B, N, 4] (xyz, label) and q̃ [B, 7] (MπNets' normalisation).
    pub cloud: GpuTensor<f32>,
    pub q: GpuTensor<f32>,
    /// Output Δq̃ [B, 7] and its gradient (the loss writes it).
    pub delta: GpuTensor<f32>,
    pub ddelta: GpuTensor<f32>,
    sampling: Sampling,
    sa: Vec<SaLayerTrain>,
    counts: Vec<GpuTensor<u32>>,
    params: Vec<GpuTensor<f32>>,
    grads: Vec<GpuTensor<f32>>,
    /// Gradient tensors the backward accumulates into besides `grads`.
    scratch: Vec<GpuTensor<f32>>,
    _keep: Vec<GpuTensor<f32>>,
    official: Vec<Official>,
    forward: Vec<Step>,
    backward: Vec<Step>,
}

/// Which tensors `export` reads.
pub use crate::train::mpiformer::Which;

fn diag_scale(s: f32) -> Vec<f32> {
    let mut m = vec![0.0f32; 16];
    for a in 0..3 {
        m[a * 4 + a] = s;
    }
    m[15] = 1.0;
    m
}

/// Registers parameters and their gradients.
struct Registry<'g> {
    gpu: &'g Gpu,
    params: Vec<GpuTensor<f32>>,
    grads: Vec<GpuTensor<f32>>,
    official: Vec<Official>,
}

impl Registry<'_> {
    fn add(&mut self, label: &str, values: &[f32]) -> Result<usize> {
        self.params
            .push(self.gpu.tensor(label, &[values.len()], values)?);
        self.grads.push(
            self.gpu
                .zeros::<f32>(&format!("d {label}"), &[values.len()]),
        );
        Ok(self.params.len() - 1)
    }

    /// A Linear's Wᵀ [in, out] split into column blocks of the official
    /// weight (`splits` are the blocks' widths), and its bias.
    fn linear(
        &mut self,
        name: &str,
        w: &MpiNetsWeights,
        splits: &[usize],
        conv: bool,
    ) -> Result<(Vec<usize>, usize)> {
        let t = &w.tensors[&format!("{name}.weight")];
        let (out, inp) = (t.shape[0], t.shape[1]);
        let mut blocks = Vec::new();
        let mut ids = Vec::new();
        let mut first = 0;
        for &width in splits {
            let part: Vec<f32> = (first..first + width)
                .flat_map(|i| (0..out).map(move |o| (i, o)))
                .map(|(i, o)| t.data[o * inp + i])
                .collect();
            let id = self.add(&format!("{name} [{first}..]"), &part)?;
            blocks.push(Block {
                param: id,
                first,
                inputs: width,
            });
            ids.push(id);
            first += width;
        }
        debug_assert_eq!(first, inp);
        let shape = if conv {
            vec![out, inp, 1, 1]
        } else {
            vec![out, inp]
        };
        self.official.push(Official::Weight {
            name: format!("{name}.weight"),
            shape,
            blocks,
        });
        let b = self.plain(&format!("{name}.bias"), w)?;
        Ok((ids, b))
    }

    fn plain(&mut self, name: &str, w: &MpiNetsWeights) -> Result<usize> {
        let id = self.add(name, w.get(name))?;
        self.official.push(Official::Plain {
            name: name.to_string(),
            param: id,
        });
        Ok(id)
    }
}

impl MpiNetsTrain {
    // The layers index several parallel width lists at once.
    #[allow(clippy::needless_range_loop)]
    pub fn new(gpu: &Gpu, w: &MpiNetsWeights, batch: usize) -> Result<Self> {
        w.validate()?;
        let c = w.config.clone();
        if batch == 0 {
            return Err(Error::invalid("training batch", "must be at least 1"));
        }
        let n = c.points();
        let t = |label: &str, len: usize| gpu.zeros::<f32>(label, &[len]);
        let cloud = gpu.zeros::<f32>("train cloud", &[batch, n, 4]);
        let q = gpu.zeros::<f32>("train q", &[batch, 7]);
        let sampling = Sampling::new(
            gpu,
            &cloud,
            &SamplingShape {
                batch,
                n,
                ratio: 0.25,
                counts: Some(c.sa_centres.to_vec()),
                rule: FpsRule::Pointnet2,
                radii: c.sa_radii.to_vec(),
                max_neighbours: c.max_neighbours,
            },
        )?;
        let mut reg = Registry {
            gpu,
            params: Vec::new(),
            grads: Vec::new(),
            official: Vec::new(),
        };
        let mut forward: Vec<Step> = Vec::new();
        let mut scratch = Vec::new();

        // Scaled positions for SA1 and SA2 (relative positions / r), and
        // SA1's feature, the label column (a [4, 1] GEMM picks it).
        let k = c.sa_centres;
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
            scaled(&cloud, batch * n, r1, "SA1 sources / r")?,
            scaled(&sampling.centres[0], batch * k[0], r1, "SA1 centres / r")?,
            scaled(&sampling.centres[0], batch * k[0], r2, "SA2 sources / r")?,
            scaled(&sampling.centres[1], batch * k[1], r2, "SA2 centres / r")?,
        ];
        let pick = gpu.tensor("label column", &[4, 1], &[0.0, 0.0, 0.0, 1.0])?;
        let labels = t("labels", batch * n);
        prep.push(Gemm::new(
            gpu,
            GemmSpec::new(batch * n, 4, 1),
            &cloud,
            &pick,
            None,
            &labels,
        )?);
        keep.push(pick);
        keep.extend(geometry.iter().map(|g| g.clone_handle()));
        forward.push(Box::new(move |rec| {
            for gm in &prep {
                gm.record(rec);
            }
        }));

        let mut sa = Vec::new();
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
            let (shape, inputs) = if i < 2 {
                let lv = &sampling.levels[i];
                let count = gpu.zeros::<u32>("level counts", &[batch * lv.k]);
                counts.push(count);
                let shape = SaShape {
                    batch,
                    n: lv.n,
                    k: lv.k,
                    slots: sampling.max_neighbours,
                    widths: [cin, ch[1], ch[2], ch[3]],
                    nbr_offset: lv.nbr_offset,
                    kind: SaKind::MpiNets,
                };
                let inputs = SaInputs {
                    pos: &geometry[2 * i],
                    centres: &geometry[2 * i + 1],
                    nbr: &sampling.nbr,
                    counts: &counts[i],
                    x: Some(sa.last().map_or(&labels, |prev: &SaLayerTrain| &prev.out)),
                    dx: sa.last().map(|prev: &SaLayerTrain| &prev.dout),
                };
                (shape, inputs)
            } else {
                let shape = SaShape {
                    batch,
                    n: k[1],
                    k: 1,
                    slots: k[1],
                    widths: [cin, ch[1], ch[2], ch[3]],
                    nbr_offset: 0,
                    kind: SaKind::MpiNets,
                };
                let inputs = SaInputs {
                    pos: &sampling.centres[1],
                    centres: &origin,
                    nbr: &all,
                    counts: &all_count,
                    x: sa.last().map(|prev: &SaLayerTrain| &prev.out),
                    dx: sa.last().map(|prev: &SaLayerTrain| &prev.dout),
                };
                (shape, inputs)
            };
            let layer = SaLayerTrain::new(gpu, shape, &values, inputs)?;
            // The layer holds its own parameter tensors: point the registry at them.
            for (slot, &id) in ids.iter().enumerate() {
                reg.params[id] = layer.params[slot].clone_handle();
                reg.grads[id] = layer.grads[slot].clone_handle();
            }
            sa.push(layer);
        }
        scratch.extend(
            sa.iter()
                .map(|s| s.grads.last().expect("scatter target").clone_handle()),
        );

        // fc_layer.
        let fc = c.fc;
        let mut fc_lin = Vec::new();
        let mut gns = Vec::new();
        for l in 0..3 {
            fc_lin.push(reg.linear(
                &format!("point_cloud_encoder.fc_layer.{}", 3 * l),
                w,
                &[fc[l]],
                false,
            )?);
            if l < 2 {
                let g = format!("point_cloud_encoder.fc_layer.{}", 3 * l + 1);
                gns.push((
                    reg.plain(&format!("{g}.weight"), w)?,
                    reg.plain(&format!("{g}.bias"), w)?,
                ));
            }
        }
        // Joint encoder and decoder (the decoder's first Linear in two blocks).
        let je = &c.joint_encoder;
        let dec = &c.decoder;
        let mut je_lin = Vec::new();
        for l in 0..je.len() - 1 {
            je_lin.push(reg.linear(&format!("feature_encoder.{}", 2 * l), w, &[je[l]], false)?);
        }
        let joint_width = *je.last().expect("validated");
        let mut dec_lin = Vec::new();
        for l in 0..dec.len() - 1 {
            let splits = if l == 0 {
                vec![fc[3], joint_width]
            } else {
                vec![dec[l]]
            };
            dec_lin.push(reg.linear(&format!("decoder.{}", 2 * l), w, &splits, false)?);
        }
        let p = |id: usize| reg.params[id].clone_handle();
        let g = |id: usize| reg.grads[id].clone_handle();

        // Activations.
        let fc_z: Vec<GpuTensor<f32>> = (0..3).map(|l| t("fc pre", batch * fc[l + 1])).collect();
        let fc_a: Vec<GpuTensor<f32>> = (0..2).map(|l| t("fc normed", batch * fc[l + 1])).collect();
        let je_a: Vec<GpuTensor<f32>> = (0..je.len() - 1)
            .map(|l| t("joint", batch * je[l + 1]))
            .collect();
        let dec_a: Vec<GpuTensor<f32>> = (0..dec.len() - 1)
            .map(|l| t("decoder", batch * dec[l + 1]))
            .collect();
        let delta = dec_a.last().expect("validated").clone_handle();
        let gn_shape = |l: usize| GroupNormShape {
            rows: batch,
            channels: fc[l + 1],
            groups: c.groups,
            activation: Activation::LeakyRelu,
        };
        let lin_spec = |m, k, n, act: bool| {
            let s = GemmSpec::new(m, k, n).with_bias();
            if act {
                s.activation(Activation::LeakyRelu)
            } else {
                s
            }
        };

        // Forward steps (after the sampling, the preparation and the SA layers).
        let mut fc_in = sa[2].out.clone_handle();
        for l in 0..3 {
            let (ids, b) = &fc_lin[l];
            let gm = Gemm::new(
                gpu,
                lin_spec(batch, fc[l], fc[l + 1], false),
                &fc_in,
                &p(ids[0]),
                Some(&p(*b)),
                &fc_z[l],
            )?;
            forward.push(Box::new(move |rec| gm.record(rec)));
            if l < 2 {
                let (gamma, beta) = gns[l];
                let d = group_norm(gpu, &fc_z[l], gn_shape(l), &p(gamma), &p(beta), &fc_a[l])?;
                forward.push(Box::new(move |rec| rec.dispatch(&d)));
                fc_in = fc_a[l].clone_handle();
            }
        }
        let pc = fc_z[2].clone_handle();
        let mut je_in = q.clone_handle();
        for l in 0..je.len() - 1 {
            let (ids, b) = &je_lin[l];
            let last = l + 2 == je.len();
            let gm = Gemm::new(
                gpu,
                lin_spec(batch, je[l], je[l + 1], !last),
                &je_in,
                &p(ids[0]),
                Some(&p(*b)),
                &je_a[l],
            )?;
            forward.push(Box::new(move |rec| gm.record(rec)));
            je_in = je_a[l].clone_handle();
        }
        let joint = je_in;
        for l in 0..dec.len() - 1 {
            let (ids, b) = &dec_lin[l];
            let last = l + 2 == dec.len();
            if l == 0 {
                // [pc, joint]·W + b = pc·W_pc + b + joint·W_joint, then the activation.
                let pre = t("decoder pre", batch * dec[1]);
                let a = Gemm::new(
                    gpu,
                    lin_spec(batch, fc[3], dec[1], false),
                    &pc,
                    &p(ids[0]),
                    Some(&p(*b)),
                    &pre,
                )?;
                let spec = GemmSpec::new(batch, joint_width, dec[1]).accumulate();
                let j = Gemm::new(gpu, spec, &joint, &p(ids[1]), None, &pre)?;
                let act = ActivationForward::new(gpu, Activation::LeakyRelu, &pre, &dec_a[0])?;
                forward.push(Box::new(move |rec| {
                    a.record(rec);
                    j.record(rec);
                    act.record(rec);
                }));
            } else {
                let gm = Gemm::new(
                    gpu,
                    lin_spec(batch, dec[l], dec[l + 1], !last),
                    &dec_a[l - 1],
                    &p(ids[0]),
                    Some(&p(*b)),
                    &dec_a[l],
                )?;
                forward.push(Box::new(move |rec| gm.record(rec)));
            }
        }

        // Backward steps.
        let ddelta = t("d delta", batch * 7);
        let mut backward: Vec<Step> = Vec::new();
        let lin_back = |x: &GpuTensor<f32>,
                        wid: usize,
                        bid: Option<usize>,
                        dy: &GpuTensor<f32>,
                        dx: Option<&GpuTensor<f32>>,
                        k: usize,
                        nn: usize|
         -> Result<LinearBackward> {
            let (wt, dw) = (p(wid), g(wid));
            let db = bid.map(g);
            LinearBackward::new(
                gpu,
                batch,
                k,
                nn,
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
            )
        };
        let leaky_back = |post: &GpuTensor<f32>, d: &GpuTensor<f32>, dpre: &GpuTensor<f32>| {
            // LeakyReLU keeps the sign, so its output gives the slope.
            ActivationBackward::new(gpu, Activation::LeakyRelu, post, d, dpre, false)
        };
        // Decoder, last layer first: d_post[l] is the gradient of dec_a[l].
        let d_post: Vec<GpuTensor<f32>> = (0..dec.len() - 1)
            .map(|l| t("d decoder", batch * dec[l + 1]))
            .collect();
        let d_pre: Vec<GpuTensor<f32>> = (0..dec.len() - 1)
            .map(|l| t("d decoder pre", batch * dec[l + 1]))
            .collect();
        let (dpc, djoint) = (
            t("d pc code", batch * fc[3]),
            t("d joint code", batch * joint_width),
        );
        for l in (0..dec.len() - 1).rev() {
            let last = l + 2 == dec.len();
            let dy = if last {
                ddelta.clone_handle()
            } else {
                d_pre[l].clone_handle()
            };
            if !last {
                let a = leaky_back(&dec_a[l], &d_post[l], &d_pre[l])?;
                backward.push(Box::new(move |rec| a.record(rec)));
            }
            let (ids, b) = &dec_lin[l];
            if l == 0 {
                let a = lin_back(&pc, ids[0], Some(*b), &dy, Some(&dpc), fc[3], dec[1])?;
                let j = lin_back(
                    &joint,
                    ids[1],
                    None,
                    &dy,
                    Some(&djoint),
                    joint_width,
                    dec[1],
                )?;
                backward.push(Box::new(move |rec| {
                    a.record(rec);
                    j.record(rec);
                }));
            } else {
                let lb = lin_back(
                    &dec_a[l - 1],
                    ids[0],
                    Some(*b),
                    &dy,
                    Some(&d_post[l - 1]),
                    dec[l],
                    dec[l + 1],
                )?;
                backward.push(Box::new(move |rec| lb.record(rec)));
            }
        }
        // Joint encoder (its input q needs no gradient).
        let je_d: Vec<GpuTensor<f32>> = (0..je.len() - 1)
            .map(|l| t("d joint", batch * je[l + 1]))
            .collect();
        let je_dpre: Vec<GpuTensor<f32>> = (0..je.len() - 1)
            .map(|l| t("d joint pre", batch * je[l + 1]))
            .collect();
        for l in (0..je.len() - 1).rev() {
            let last = l + 2 == je.len();
            let dy = if last {
                djoint.clone_handle()
            } else {
                let a = leaky_back(&je_a[l], &je_d[l], &je_dpre[l])?;
                backward.push(Box::new(move |rec| a.record(rec)));
                je_dpre[l].clone_handle()
            };
            let (ids, b) = &je_lin[l];
            let (x, dx) = if l == 0 {
                (q.clone_handle(), None)
            } else {
                (je_a[l - 1].clone_handle(), Some(je_d[l - 1].clone_handle()))
            };
            let lb = lin_back(&x, ids[0], Some(*b), &dy, dx.as_ref(), je[l], je[l + 1])?;
            backward.push(Box::new(move |rec| lb.record(rec)));
        }
        // fc_layer: dpc → Lin₂ → GN₁ → Lin₁ → GN₀ → Lin₀ → SA3's output gradient.
        let fc_da: Vec<GpuTensor<f32>> = (0..2)
            .map(|l| t("d fc normed", batch * fc[l + 1]))
            .collect();
        let fc_dz: Vec<GpuTensor<f32>> = (0..2).map(|l| t("d fc pre", batch * fc[l + 1])).collect();
        for l in (0..3).rev() {
            let dy = if l == 2 {
                dpc.clone_handle()
            } else {
                fc_dz[l].clone_handle()
            };
            if l < 2 {
                let (gamma, beta) = gns[l];
                let gb = GroupNormBackward::new(
                    gpu,
                    gn_shape(l),
                    GroupNormGrads {
                        x: &fc_z[l],
                        gamma: &p(gamma),
                        out: &fc_a[l],
                        dout: &fc_da[l],
                        dx: &fc_dz[l],
                        dgamma: &g(gamma),
                        dbeta: &g(beta),
                    },
                )?;
                backward.push(Box::new(move |rec| gb.record(rec)));
            }
            let (ids, b) = &fc_lin[l];
            let (x, dx) = if l == 0 {
                (sa[2].out.clone_handle(), sa[2].dout.clone_handle())
            } else {
                (fc_a[l - 1].clone_handle(), fc_da[l - 1].clone_handle())
            };
            let lb = lin_back(&x, ids[0], Some(*b), &dy, Some(&dx), fc[l], fc[l + 1])?;
            backward.push(Box::new(move |rec| lb.record(rec)));
        }
        Ok(MpiNetsTrain {
            config: c,
            batch,
            cloud,
            q,
            delta,
            ddelta,
            sampling,
            sa,
            counts,
            params: reg.params,
            grads: reg.grads,
            scratch,
            _keep: keep,
            official: reg.official,
            forward,
            backward,
        })
    }

    pub fn record_forward(&self, rec: &mut Recorder) {
        self.sampling.record(rec);
        self.forward[0](rec);
        let b = self.batch;
        for (i, layer) in self.sa.iter().enumerate() {
            if i < 2 {
                let lv = &self.sampling.levels[i];
                rec.copy_bytes(
                    self.sampling.count.buffer(),
                    (lv.count_offset * 4) as u64,
                    self.counts[i].buffer(),
                    0,
                    (b * lv.k * 4) as u64,
                );
            }
            layer.record_forward(rec);
        }
        for step in &self.forward[1..] {
            step(rec);
        }
    }

    /// After `record_forward`: every parameter gradient from `ddelta`
    /// (accumulated: `zero_grads` first).
    pub fn record_backward(&self, rec: &mut Recorder) {
        for step in &self.backward {
            step(rec);
        }
        // Each layer reads the stage before in place and writes its input
        // gradient into the previous layer's dout.
        for layer in self.sa.iter().rev() {
            layer.record_backward(rec);
        }
    }

    /// Zeroes every parameter gradient and the scatter targets (on the GPU,
    /// in the step's recorder).
    pub fn record_zero_grads(&self, rec: &mut Recorder) {
        for t in self.grads.iter().chain(&self.scratch) {
            rec.clear(t);
        }
    }

    /// `record_zero_grads` in a submit of its own (tests, one-off use).
    pub fn zero_grads(&self, gpu: &Gpu) -> Result<()> {
        let mut rec = Recorder::new(gpu, "zero gradients");
        self.record_zero_grads(&mut rec);
        rec.run()
    }

    /// Every (parameter, gradient) pair, for the optimiser.
    pub fn parameters(&self) -> Vec<(&GpuTensor<f32>, &GpuTensor<f32>)> {
        self.params.iter().zip(&self.grads).collect()
    }

    /// Every parameter (or its gradient) under its official name and layout.
    pub fn export(&self, gpu: &Gpu, which: Which) -> Result<BTreeMap<String, Tensor>> {
        let read = |id: usize| {
            gpu.read(if which == Which::Params {
                &self.params[id]
            } else {
                &self.grads[id]
            })
        };
        let mut out = BTreeMap::new();
        for o in &self.official {
            match o {
                Official::Weight {
                    name,
                    shape,
                    blocks,
                } => {
                    let (rows, cols) = (shape[0], shape[1]);
                    let mut data = vec![0.0f32; rows * cols];
                    for b in blocks {
                        let v = read(b.param)?;
                        for i in 0..b.inputs {
                            for r in 0..rows {
                                data[r * cols + b.first + i] = v[i * rows + r];
                            }
                        }
                    }
                    out.insert(
                        name.clone(),
                        Tensor {
                            shape: shape.clone(),
                            data,
                        },
                    );
                }
                Official::Plain { name, param } => {
                    let data = read(*param)?;
                    out.insert(
                        name.clone(),
                        Tensor {
                            shape: vec![data.len()],
                            data,
                        },
                    );
                }
            }
        }
        Ok(out)
    }

    /// The current weights (loadable by `avoid eval`).
    pub fn weights(&self, gpu: &Gpu) -> Result<MpiNetsWeights> {
        let w = MpiNetsWeights {
            config: self.config.clone(),
            tensors: self.export(gpu, Which::Params)?,
        };
        w.validate()?;
        Ok(w)
    }
}
