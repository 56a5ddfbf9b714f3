//! GroupNorm (+ LeakyReLU) backward (`shaders/groupnorm_backward.wgsl`),
//! the backward of `ops::groupnorm::group_norm` (MπNets' fc layers): the
//! input gradient per (row, group), then γ and β gradients per channel.

use crate::error::{Error, Result};
use crate::gpu::gemm::Activation;
use crate::gpu::{groups_for, uniform, Access, Dispatch, Gpu, GpuTensor, Recorder, SharedBindings};
use crate::ops::groupnorm::{GroupNormShape, Params, COMMON, GROUP_NORM_EPS};

const SRC: &str = include_str!("../../../shaders/groupnorm_backward.wgsl");

const ACCESS: [Access; 9] = [
    Access::Read,
    Access::Read,
    Access::Read,
    Access::Read,
    Access::ReadWrite,
    Access::ReadWrite,
    Access::ReadWrite,
    Access::ReadWrite,
    Access::Uniform,
];

/// Where the backward reads ([rows, channels] x, the forward's output and
/// its gradient) and writes (dx; dγ, dβ accumulate).
pub struct GroupNormGrads<'a> {
    pub x: &'a GpuTensor<f32>,
    pub gamma: &'a GpuTensor<f32>,
    pub out: &'a GpuTensor<f32>,
    pub dout: &'a GpuTensor<f32>,
    pub dx: &'a GpuTensor<f32>,
    pub dgamma: &'a GpuTensor<f32>,
    pub dbeta: &'a GpuTensor<f32>,
}

pub struct GroupNormBackward {
    input: Dispatch,
    params: Dispatch,
    _keep: (crate::gpu::Buffer, GpuTensor<f32>),
}

impl GroupNormBackward {
    pub fn new(gpu: &Gpu, s: GroupNormShape, t: GroupNormGrads) -> Result<Self> {
        let n = s.rows * s.channels;
        let act = match s.activation {
            Activation::None => 0,
            Activation::LeakyRelu => 1,
            other => {
                return Err(Error::invalid(
                    "GroupNorm backward activation",
                    format!("{other:?} is not supported"),
                ))
            }
        };
        if s.groups == 0
            || !s.channels.is_multiple_of(s.groups)
            || [t.x.len(), t.out.len(), t.dout.len(), t.dx.len()] != [n; 4]
            || [t.gamma.len(), t.dgamma.len(), t.dbeta.len()] != [s.channels; 3]
        {
            return Err(Error::shape(
                "GroupNorm backward",
                format!(
                    "x, out, dout, dx of {} × {} in {} groups; γ, dγ, dβ of {}",
                    s.rows, s.channels, s.groups, s.channels
                ),
                format!(
                    "{}, {}, {}, {}; {}, {}, {}",
                    t.x.len(),
                    t.out.len(),
                    t.dout.len(),
                    t.dx.len(),
                    t.gamma.len(),
                    t.dgamma.len(),
                    t.dbeta.len()
                ),
            ));
        }
        let stats = gpu.zeros::<f32>("group norm stats", &[s.rows.max(1), s.groups, 2]);
        let params = uniform(
            gpu,
            "group norm backward params",
            &Params {
                rows: s.rows as u32,
                channels: s.channels as u32,
                groups: s.groups as u32,
                act,
                eps: GROUP_NORM_EPS,
                _pad: [0; 3],
            },
        );
        let buffers = [
            t.x.buffer(),
            t.gamma.buffer(),
            t.out.buffer(),
            t.dout.buffer(),
            t.dx.buffer(),
            t.dgamma.buffer(),
            t.dbeta.buffer(),
            stats.buffer(),
            &params,
        ];
        let entries = SharedBindings {
            sources: &[COMMON, SRC],
            access: &ACCESS,
            host_for: host::host_for,
            buffers: &buffers,
        };
        let bind = |entry: &'static str, grid| entries.dispatch(gpu, entry, grid);
        Ok(GroupNormBackward {
            input: bind(
                "group_norm_backward_input",
                [groups_for(s.groups, 64), s.rows as u32, 1],
            )?,
            params: bind(
                "group_norm_backward_params",
                [groups_for(s.channels, 64), 1, 1],
            )?,
            _keep: (params, stats),
        })
    }

    pub fn record(&self, rec: &mut Recorder) {
        rec.dispatch(&self.input);
        rec.dispatch(&self.params);
    }
}

/// The host device's passes: rows (all their groups) across rayon's threads
/// for dx; γ and β gradients as column sums over fixed chunks of rows.
mod host {
    use rayon::prelude::*;

    use super::Params;
    use crate::gpu::host::{no_host_kernel, HostFn};
    use crate::gpu::HostCall;
    use crate::ops::host_util::{chunk_sums, chunking, sum, sum_sq_dev, PAR_MIN};

    pub(super) fn host_for(entry: &str) -> HostFn {
        match entry {
            "group_norm_backward_input" => input,
            "group_norm_backward_params" => params,
            _ => no_host_kernel,
        }
    }

    /// The gradient at y: LeakyReLU's slope from the output's sign.
    #[inline(always)]
    fn dy_at(leaky: bool, out: f32, dout: f32) -> f32 {
        if leaky && out < 0.0 {
            dout * 0.01
        } else {
            dout
        }
    }

    /// dx per (row, group) (written), and (μ, 1/√(σ² + eps)) into stats.
    fn input(call: &HostCall<'_>) {
        let p: Params = call.params(8);
        let (rows, ch, groups) = (p.rows as usize, p.channels as usize, p.groups as usize);
        if rows == 0 || ch == 0 || groups == 0 {
            return;
        }
        let w = ch / groups;
        let x = call.input::<f32>(0);
        let gamma = &call.input::<f32>(1)[..ch];
        let out = call.input::<f32>(2);
        let dout = call.input::<f32>(3);
        let dx = &mut call.output::<f32>(4)[..rows * ch];
        let stats = &mut call.output::<f32>(7)[..rows * groups * 2];
        let (leaky, eps, wf) = (p.act == 1, p.eps, w as f32);
        let row = |b: usize, dxr: &mut [f32], st: &mut [f32]| {
            for (g, (dxg, st)) in dxr.chunks_mut(w).zip(st.chunks_mut(2)).enumerate() {
                let first = b * ch + g * w;
                let (xg, og, gg) = (&x[first..][..w], &out[first..][..w], &dout[first..][..w]);
                let gm = &gamma[g * w..][..w];
                let mean = sum(xg) / wf;
                let inv = 1.0 / (sum_sq_dev(xg, mean) / wf + eps).sqrt();
                let (mut m1, mut m2) = ([0.0f32; 8], [0.0f32; 8]);
                for (((xc, oc), dc), gc) in xg
                    .chunks(8)
                    .zip(og.chunks(8))
                    .zip(gg.chunks(8))
                    .zip(gm.chunks(8))
                {
                    for (l, (((&xv, &ov), &dv), &gv)) in
                        xc.iter().zip(oc).zip(dc).zip(gc).enumerate()
                    {
                        let g_hat = dy_at(leaky, ov, dv) * gv;
                        m1[l] += g_hat;
                        m2[l] += g_hat * (xv - mean) * inv;
                    }
                }
                let m1 = m1.iter().sum::<f32>() / wf;
                let m2 = m2.iter().sum::<f32>() / wf;
                for ((((o, &xv), &ov), &dv), &gv) in dxg.iter_mut().zip(xg).zip(og).zip(gg).zip(gm)
                {
                    let g_hat = dy_at(leaky, ov, dv) * gv;
                    let xh = (xv - mean) * inv;
                    *o = inv * (g_hat - m1 - xh * m2);
                }
                st[0] = mean;
                st[1] = inv;
            }
        };
        if rows * ch < PAR_MIN {
            for (b, (d, st)) in dx
                .chunks_mut(ch)
                .zip(stats.chunks_mut(groups * 2))
                .enumerate()
            {
                row(b, d, st);
            }
        } else {
            dx.par_chunks_mut(ch)
                .zip(stats.par_chunks_mut(groups * 2))
                .with_min_len((4096 / ch).max(1))
                .enumerate()
                .for_each(|(b, (d, st))| row(b, d, st));
        }
    }

    /// dγ[c] += Σ_b dy·x̂, dβ[c] += Σ_b dy (stats from the input pass).
    fn params(call: &HostCall<'_>) {
        let p: Params = call.params(8);
        let (rows, ch, groups) = (p.rows as usize, p.channels as usize, p.groups as usize);
        if ch == 0 || groups == 0 {
            return;
        }
        let w = ch / groups;
        let x = call.input::<f32>(0);
        let out = call.input::<f32>(2);
        let dout = call.input::<f32>(3);
        let dgamma = &mut call.output::<f32>(5)[..ch];
        let dbeta = &mut call.output::<f32>(6)[..ch];
        let stats: &[f32] = call.output::<f32>(7);
        let leaky = p.act == 1;
        let (per, chunks) = chunking(rows, ch);
        chunk_sums(
            chunks,
            2 * ch,
            |k, part| {
                let (pg, pb) = part.split_at_mut(ch);
                for b in k * per..((k + 1) * per).min(rows) {
                    let base = b * ch;
                    for g in 0..groups {
                        let s = (b * groups + g) * 2;
                        let (mean, inv) = (stats[s], stats[s + 1]);
                        let at = base + g * w;
                        let (xg, og, dg) = (&x[at..][..w], &out[at..][..w], &dout[at..][..w]);
                        let (pgg, pbg) = (&mut pg[g * w..][..w], &mut pb[g * w..][..w]);
                        for ((((a, bb), &xv), &ov), &dv) in
                            pgg.iter_mut().zip(pbg.iter_mut()).zip(xg).zip(og).zip(dg)
                        {
                            let dy = dy_at(leaky, ov, dv);
                            *a += dy * (xv - mean) * inv;
                            *bb += dy;
                        }
                    }
                }
            },
            |total| {
                let (tg, tb) = total.split_at(ch);
                for (d, t) in dgamma.iter_mut().zip(tg) {
                    *d += t;
                }
                for (d, t) in dbeta.iter_mut().zip(tb) {
                    *d += t;
                }
            },
        );
    }
}

pub mod cpu {
    use crate::gpu::gemm::Activation;
    use crate::ops::groupnorm::{GroupNormShape, GROUP_NORM_EPS};

    /// act(GroupNorm(x)·γ + β) in f64 (for differences).
    pub fn group_norm(x: &[f64], s: GroupNormShape, gamma: &[f64], beta: &[f64]) -> Vec<f64> {
        let w = s.channels / s.groups;
        let mut out = vec![0.0; x.len()];
        for (r, row) in x.chunks(s.channels).enumerate() {
            for (g, grp) in row.chunks(w).enumerate() {
                let mean = grp.iter().sum::<f64>() / w as f64;
                let var = grp.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / w as f64;
                let inv = 1.0 / (var + GROUP_NORM_EPS as f64).sqrt();
                for (i, v) in grp.iter().enumerate() {
                    let c = g * w + i;
                    let y = (v - mean) * inv * gamma[c] + beta[c];
                    out[r * s.channels + c] = match s.activation {
                        Activation::LeakyRelu if y < 0.0 => 0.01 * y,
                        _ => y,
                    };
                }
            }
        }
        out
    }

    /// (dx, dγ, dβ) in f64.
    pub fn group_norm_backward(
        x: &[f64],
        s: GroupNormShape,
        gamma: &[f64],
        beta: &[f64],
        dout: &[f64],
    ) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let w = s.channels / s.groups;
        let out = group_norm(x, s, gamma, beta);
        let mut dx = vec![0.0; x.len()];
        let (mut dg, mut db) = (vec![0.0; s.channels], vec![0.0; s.channels]);
        for r in 0..s.rows {
            for g in 0..s.groups {
                let at = |i: usize| r * s.channels + g * w + i;
                let grp: Vec<f64> = (0..w).map(|i| x[at(i)]).collect();
                let mean = grp.iter().sum::<f64>() / w as f64;
                let var = grp.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / w as f64;
                let inv = 1.0 / (var + GROUP_NORM_EPS as f64).sqrt();
                let dy: Vec<f64> = (0..w)
                    .map(|i| match s.activation {
                        Activation::LeakyRelu if out[at(i)] < 0.0 => 0.01 * dout[at(i)],
                        _ => dout[at(i)],
                    })
                    .collect();
                let xh: Vec<f64> = grp.iter().map(|v| (v - mean) * inv).collect();
                let gh: Vec<f64> = (0..w).map(|i| dy[i] * gamma[g * w + i]).collect();
                let m1 = gh.iter().sum::<f64>() / w as f64;
                let m2 = gh.iter().zip(&xh).map(|(a, b)| a * b).sum::<f64>() / w as f64;
                for i in 0..w {
                    dx[at(i)] = inv * (gh[i] - m1 - xh[i] * m2);
                    dg[g * w + i] += dy[i] * xh[i];
                    db[g * w + i] += dy[i];
                }
            }
        }
        (dx, dg, db)
    }
}
