//! AdamW with global-norm gradient clipping and the linear warm-up, over a
//! group of parameter tensors on the GPU (spec-models §5.1): betas (0.9,
//! 0.95), weight decay 1e-4 on every parameter (one group), eps 1e-8,
//! clipping at 1.0, lr 1e-5 → 5e-5 over 5000 steps then constant. Per step
//! (`shaders/adamw*.wgsl`): partial sums of g² per tensor, one pass for the
//! global norm and clipping factor, then each tensor's step; nothing is
//! read back. `cpu::step` is the f64
//! twin (torch's `clip_grad_norm_` + `AdamW.step`).

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::{uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc, Recorder};

const COMMON: &str = include_str!("../../shaders/adamw.wgsl");
const SUMSQ: &str = include_str!("../../shaders/adamw_sumsq.wgsl");
const STEP: &str = include_str!("../../shaders/adamw_step.wgsl");
const FINISH: &str = include_str!("../../shaders/adamw_finish.wgsl");

/// Workgroups of the g² pass (each strides over the gradient).
const PARTIALS: usize = 64;

#[derive(Clone, Debug, PartialEq)]
pub struct AdamWOptions {
    pub min_lr: f64,
    pub max_lr: f64,
    /// Steps of the linear warm-up from min_lr to max_lr.
    pub warmup_steps: u64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub weight_decay: f64,
    /// Global L2 norm the gradient is clipped to (≤ 0: no clipping).
    pub max_grad_norm: f64,
    /// A linear decay after the constant phase (none in the paper's runs).
    pub decay: Option<Decay>,
    /// Warm restarts after it, by increasing start (none in the paper's
    /// runs): from each one's start the rate follows it.
    pub restarts: Vec<Restart>,
}

/// The rate falls linearly from max_lr to `final_lr` over `steps` steps
/// from step `start`, then stays there: the end of a warm-up, stable, decay
/// schedule, which a run cut short can still take (its constant phase is as
/// long as the compute allows; the decay then brings the loss down).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decay {
    pub start: u64,
    pub steps: u64,
    pub final_lr: f64,
}

/// From step `start` on the rate is `lr`, falling linearly to `final_lr`
/// over `steps` steps, then staying there: a run resumed after its decay
/// (which sat at the low rate without improving) gets a second, longer
/// anneal, and its recipe still gives the rate of every step it took.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Restart {
    pub start: u64,
    pub lr: f64,
    pub steps: u64,
    pub final_lr: f64,
}

impl Default for AdamWOptions {
    /// Pretraining (pretraining.yaml).
    fn default() -> Self {
        AdamWOptions {
            min_lr: 1e-5,
            max_lr: 5e-5,
            warmup_steps: 5000,
            beta1: 0.9,
            beta2: 0.95,
            eps: 1e-8,
            weight_decay: 1e-4,
            max_grad_norm: 1.0,
            decay: None,
            restarts: Vec::new(),
        }
    }
}

impl AdamWOptions {
    /// The LambdaLR schedule: the rate of the step taken after `done` steps.
    pub fn learning_rate(&self, done: u64) -> f64 {
        if let Some(r) = self.restarts.iter().rev().find(|r| done >= r.start) {
            let t = ((done - r.start) as f64 / r.steps.max(1) as f64).min(1.0);
            return r.lr + (r.final_lr - r.lr) * t;
        }
        let ramp = if self.warmup_steps == 0 {
            1.0
        } else {
            (done as f64 / self.warmup_steps as f64).min(1.0)
        };
        let warm = self.min_lr + (self.max_lr - self.min_lr) * ramp;
        match self.decay {
            Some(d) if done >= d.start => {
                let t = ((done - d.start) as f64 / d.steps.max(1) as f64).min(1.0);
                warm + (d.final_lr - warm) * t
            }
            _ => warm,
        }
    }
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct AdamWParams {
    n: u32,
    n_partials: u32,
    partial_offset: u32,
    _pad: u32,
    lr: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
    weight_decay: f32,
    max_norm: f32,
    correction1: f32,
    correction2: f32,
}

/// One tensor of the group: its sizes, uniform and two dispatches.
struct Member {
    n: usize,
    offset: usize,
    params: crate::gpu::Buffer,
    sumsq: Dispatch,
    step: Dispatch,
}

/// The optimiser's state for a group of parameter tensors and their
/// gradients (one group: every tensor decays, the norm is global).
pub struct AdamW {
    pub opts: AdamWOptions,
    /// Steps taken.
    pub steps: u64,
    /// Moments, one per tensor of the group.
    pub m: Vec<GpuTensor<f32>>,
    pub v: Vec<GpuTensor<f32>>,
    members: Vec<Member>,
    finish_params: crate::gpu::Buffer,
    finish: Dispatch,
    _partial: GpuTensor<f32>,
}

impl AdamW {
    /// One flat arena.
    pub fn new(
        gpu: &Gpu,
        weights: &GpuTensor<f32>,
        grads: &GpuTensor<f32>,
        opts: AdamWOptions,
    ) -> Result<Self> {
        Self::group(gpu, &[(weights, grads)], opts)
    }

    /// Every (weights, gradient) pair of a model.
    pub fn group(
        gpu: &Gpu,
        pairs: &[(&GpuTensor<f32>, &GpuTensor<f32>)],
        opts: AdamWOptions,
    ) -> Result<Self> {
        if pairs.is_empty() {
            return Err(Error::invalid("AdamW", "no parameters"));
        }
        for (k, (w, g)) in pairs.iter().enumerate() {
            if w.is_empty() || g.len() != w.len() {
                return Err(Error::shape(
                    format!("AdamW gradient {k} ({})", g.label()),
                    format!("{} values (as {}, at least 1)", w.len(), w.label()),
                    g.len(),
                ));
            }
        }
        let total = pairs.len() * PARTIALS;
        let partial = gpu.zeros::<f32>("adamw partial sums", &[total + 1]);
        let k_sumsq = gpu.kernel(&KernelDesc::plain(
            "grad_sumsq",
            &[COMMON, SUMSQ],
            &[Access::Read, Access::ReadWrite, Access::Uniform],
            host::grad_sumsq,
        ))?;
        let k_step = gpu.kernel(&KernelDesc::plain(
            "adamw_step",
            &[COMMON, STEP],
            &[
                Access::Read,
                Access::Read,
                Access::ReadWrite,
                Access::ReadWrite,
                Access::ReadWrite,
                Access::Uniform,
            ],
            host::adamw_step,
        ))?;
        let (mut m, mut v, mut members) = (Vec::new(), Vec::new(), Vec::new());
        for (k, (w, g)) in pairs.iter().enumerate() {
            let n = w.len();
            let (mk, vk) = (
                gpu.zeros::<f32>("adamw m", &[n]),
                gpu.zeros::<f32>("adamw v", &[n]),
            );
            let params = uniform(gpu, "adamw params", &AdamWParams::zeroed());
            let sumsq = k_sumsq.dispatch(
                gpu,
                "grad_sumsq",
                &[g.buffer(), partial.buffer(), &params],
                [PARTIALS as u32, 1, 1],
            )?;
            let groups = n.div_ceil(256);
            let x = groups.min(65_535);
            let step = k_step.dispatch(
                gpu,
                "adamw_step",
                &[
                    partial.buffer(),
                    g.buffer(),
                    w.buffer(),
                    mk.buffer(),
                    vk.buffer(),
                    &params,
                ],
                [x as u32, groups.div_ceil(x) as u32, 1],
            )?;
            members.push(Member {
                n,
                offset: k * PARTIALS,
                params,
                sumsq,
                step,
            });
            m.push(mk);
            v.push(vk);
        }
        let finish_params = uniform(gpu, "adamw finish params", &AdamWParams::zeroed());
        let finish = gpu
            .kernel(&KernelDesc::plain(
                "grad_norm_finish",
                &[COMMON, FINISH],
                &[Access::ReadWrite, Access::Uniform],
                host::grad_norm_finish,
            ))?
            .dispatch(
                gpu,
                "grad_norm_finish",
                &[partial.buffer(), &finish_params],
                [1, 1, 1],
            )?;
        Ok(AdamW {
            opts,
            steps: 0,
            m,
            v,
            members,
            finish_params,
            finish,
            _partial: partial,
        })
    }

    /// The next step's rate.
    pub fn learning_rate(&self) -> f64 {
        self.opts.learning_rate(self.steps)
    }

    /// Sets this step's uniforms and records the norm and every tensor's
    /// step. The uniforms are written at once, so record at most one step
    /// per submit.
    pub fn record_step(&mut self, gpu: &Gpu, rec: &mut Recorder) {
        let o = &self.opts;
        let t = (self.steps + 1) as i32;
        let base = AdamWParams {
            n: 0,
            n_partials: (self.members.len() * PARTIALS) as u32,
            partial_offset: 0,
            _pad: 0,
            lr: self.learning_rate() as f32,
            beta1: o.beta1 as f32,
            beta2: o.beta2 as f32,
            eps: o.eps as f32,
            weight_decay: o.weight_decay as f32,
            max_norm: o.max_grad_norm as f32,
            correction1: (1.0 - o.beta1.powi(t)) as f32,
            correction2: (1.0 - o.beta2.powi(t)) as f32,
        };
        for m in &self.members {
            let p = AdamWParams {
                n: m.n as u32,
                partial_offset: m.offset as u32,
                ..base
            };
            gpu.write_uniform(&m.params, &p);
            rec.dispatch(&m.sumsq);
        }
        gpu.write_uniform(&self.finish_params, &base);
        rec.dispatch(&self.finish);
        for m in &self.members {
            rec.dispatch(&m.step);
        }
        self.steps += 1;
    }
}

/// The kernels on the host device, summing in the WGSL's order (256 lanes,
/// then the same tree), so the norm matches the GPU's to the bit barring FMA.
mod host {
    use rayon::prelude::*;

    use super::AdamWParams;
    use crate::gpu::HostCall;

    /// Below this many values a kernel runs on the calling thread.
    const PAR_MIN: usize = 1 << 15;
    /// Parameters per rayon task of the step.
    const STEP_CHUNK: usize = 1 << 14;

    /// The workgroup's tree over 256 lanes (`red`), as the WGSL.
    fn tree(lanes: &mut [f32; 256]) -> f32 {
        let mut s = 128;
        while s > 0 {
            let (lo, hi) = lanes.split_at_mut(s);
            for (a, &b) in lo.iter_mut().zip(&hi[..s]) {
                *a += b;
            }
            s /= 2;
        }
        lanes[0]
    }

    /// Workgroup `wg` of `nwg`: Σ g² over the blocks of 256 it strides over.
    fn sumsq_group(grad: &[f32], n: usize, wg: usize, nwg: usize) -> f32 {
        let mut lanes = [0.0f32; 256];
        let mut start = wg * 256;
        while start < n {
            let block = &grad[start..n.min(start + 256)];
            for (a, &g) in lanes.iter_mut().zip(block) {
                *a += g * g;
            }
            start += nwg * 256;
        }
        tree(&mut lanes)
    }

    pub(super) fn grad_sumsq(call: &HostCall<'_>) {
        let p: AdamWParams = call.params(2);
        let grad = call.input::<f32>(0);
        let partial = call.output::<f32>(1);
        let (n, nwg) = (p.n as usize, call.workgroups()[0] as usize);
        let out = &mut partial[p.partial_offset as usize..p.partial_offset as usize + nwg];
        if n >= PAR_MIN {
            out.par_iter_mut()
                .enumerate()
                .for_each(|(wg, o)| *o = sumsq_group(grad, n, wg, nwg));
        } else {
            for (wg, o) in out.iter_mut().enumerate() {
                *o = sumsq_group(grad, n, wg, nwg);
            }
        }
    }

    pub(super) fn grad_norm_finish(call: &HostCall<'_>) {
        let p: AdamWParams = call.params(1);
        let partial = call.output::<f32>(0);
        let g = p.n_partials as usize;
        let mut lanes = [0.0f32; 256];
        for (k, &v) in partial[..g].iter().enumerate() {
            lanes[k % 256] += v;
        }
        let total = tree(&mut lanes);
        let mut scale = 1.0f32;
        if p.max_norm > 0.0 {
            scale = (p.max_norm / (total.sqrt() + 1e-6)).min(1.0);
        }
        partial[g] = scale;
    }

    pub(super) fn adamw_step(call: &HostCall<'_>) {
        let p: AdamWParams = call.params(5);
        let [gx, gy, _] = call.workgroups();
        let n = (p.n as usize).min(gx as usize * gy as usize * 256);
        let scale = call.input::<f32>(0)[p.n_partials as usize];
        let grad = &call.input::<f32>(1)[..n];
        let w = &mut call.output::<f32>(2)[..n];
        let m = &mut call.output::<f32>(3)[..n];
        let v = &mut call.output::<f32>(4)[..n];
        let run = |w: &mut [f32], m: &mut [f32], v: &mut [f32], grad: &[f32]| {
            let (b1, b2, c1, c2, lr, eps) =
                (p.beta1, p.beta2, p.correction1, p.correction2, p.lr, p.eps);
            let (nb1, nb2, decay) = (1.0 - b1, 1.0 - b2, 1.0 - lr * p.weight_decay);
            for (((w, m), v), &g) in w.iter_mut().zip(m.iter_mut()).zip(v.iter_mut()).zip(grad) {
                let g = g * scale;
                let mi = b1 * *m + nb1 * g;
                let vi = b2 * *v + nb2 * g * g;
                *m = mi;
                *v = vi;
                *w = *w * decay - lr * (mi / c1) / ((vi / c2).sqrt() + eps);
            }
        };
        if n >= PAR_MIN {
            w.par_chunks_mut(STEP_CHUNK)
                .zip(m.par_chunks_mut(STEP_CHUNK))
                .zip(v.par_chunks_mut(STEP_CHUNK))
                .zip(grad.par_chunks(STEP_CHUNK))
                .for_each(|(((w, m), v), g)| run(w, m, v, g));
        } else {
            run(w, m, v, grad);
        }
    }
}

pub mod cpu {
    use super::AdamWOptions;

    /// Moments and steps taken.
    #[derive(Clone, Debug, PartialEq)]
    pub struct AdamWState {
        pub m: Vec<f64>,
        pub v: Vec<f64>,
        pub steps: u64,
    }

    impl AdamWState {
        pub fn new(n: usize) -> Self {
            AdamWState {
                m: vec![0.0; n],
                v: vec![0.0; n],
                steps: 0,
            }
        }
    }

    /// torch: `clip_grad_norm_(max_norm)` then `AdamW.step()` at the
    /// scheduled rate; returns the gradient's norm before clipping.
    pub fn step(w: &mut [f64], g: &[f64], s: &mut AdamWState, o: &AdamWOptions) -> f64 {
        let norm = g.iter().map(|x| x * x).sum::<f64>().sqrt();
        let scale = if o.max_grad_norm > 0.0 {
            (o.max_grad_norm / (norm + 1e-6)).min(1.0)
        } else {
            1.0
        };
        let lr = o.learning_rate(s.steps);
        s.steps += 1;
        let t = s.steps as i32;
        let (c1, c2) = (1.0 - o.beta1.powi(t), 1.0 - o.beta2.powi(t));
        for i in 0..w.len() {
            let gi = g[i] * scale;
            s.m[i] = o.beta1 * s.m[i] + (1.0 - o.beta1) * gi;
            s.v[i] = o.beta2 * s.v[i] + (1.0 - o.beta2) * gi * gi;
            w[i] *= 1.0 - lr * o.weight_decay;
            w[i] -= lr * (s.m[i] / c1) / ((s.v[i] / c2).sqrt() + o.eps);
        }
        norm
    }
}

/// Each `#[repr(C)]` struct here against the WGSL struct it mirrors.
#[cfg(test)]
mod wgsl_layout {
    use super::*;
    use crate::gpu::layout::assert_mirrors_wgsl;

    #[test]
    fn structs_mirror_the_wgsl() {
        assert_mirrors_wgsl!(
            AdamWParams,
            "AdamWParams",
            &[COMMON, STEP],
            [
                n,
                n_partials,
                partial_offset,
                lr,
                beta1,
                beta2,
                eps,
                weight_decay,
                max_norm,
                correction1,
                correction2
            ]
        );
    }
}
