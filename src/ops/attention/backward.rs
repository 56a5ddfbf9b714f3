//! Multi-head attention backward (`shaders/attention_backward.wgsl`): from
//! qkv [B, L, 3d] and the output's gradient [B, L, d] to dqkv [B, L, 3d], in
//! two passes (queries, then keys and values) that recompute the scores
//! instead of storing the L × L attention (L is ~100 tokens).

use super::{AttnParams, AttnShape, COMMON, HASH};
use crate::error::{Error, Result};
use crate::gpu::{groups_for, uniform, Access, Dispatch, Gpu, GpuTensor, Recorder, SharedBindings};

const SRC: &str = include_str!("../../../shaders/attention_backward.wgsl");

pub struct AttentionBackward {
    queries: Dispatch,
    keys: Dispatch,
    shape: AttnShape,
    params: crate::gpu::Buffer,
    _stats: GpuTensor<f32>,
}

impl AttentionBackward {
    pub fn new(
        gpu: &Gpu,
        qkv: &GpuTensor<f32>,
        dout: &GpuTensor<f32>,
        dqkv: &GpuTensor<f32>,
        s: AttnShape,
    ) -> Result<Self> {
        let d = s.heads * s.head_dim;
        let rows = s.batch * s.tokens;
        if qkv.len() != rows * 3 * d
            || dqkv.len() != rows * 3 * d
            || dout.len() != rows * d
            || s.q_begin >= s.tokens
        {
            return Err(Error::shape(
                "attention backward buffers",
                format!("{s:?}"),
                format!(
                    "qkv {}, dout {}, dqkv {}",
                    qkv.len(),
                    dout.len(),
                    dqkv.len()
                ),
            ));
        }
        let stats = gpu.zeros::<f32>("attention stats", &[s.batch, s.heads, s.tokens, 3]);
        let params = uniform(gpu, "attention backward params", &AttnParams::new(s));
        const ACCESS: [Access; 5] = [
            Access::Read,
            Access::Read,
            Access::ReadWrite,
            Access::ReadWrite,
            Access::Uniform,
        ];
        let grid = [groups_for(s.tokens, 32), s.heads as u32, s.batch as u32];
        let buffers = [
            qkv.buffer(),
            dout.buffer(),
            dqkv.buffer(),
            stats.buffer(),
            &params,
        ];
        let entries = SharedBindings {
            sources: &[HASH, COMMON, SRC],
            access: &ACCESS,
            host_for: host::host_for,
            buffers: &buffers,
        };
        Ok(AttentionBackward {
            queries: entries.dispatch(gpu, "attention_backward_queries", grid)?,
            keys: entries.dispatch(gpu, "attention_backward_keys", grid)?,
            shape: s,
            params,
            _stats: stats,
        })
    }

    /// Probability dropout at `rate` with this step's `seed` (the forward's).
    pub fn set_dropout(&self, gpu: &Gpu, seed: u32, rate: f64) {
        let p = AttnParams::new(self.shape).with_dropout(seed, rate);
        gpu.write_uniform(&self.params, &p);
    }

    pub fn record(&self, rec: &mut Recorder) {
        rec.dispatch(&self.queries);
        rec.dispatch(&self.keys);
    }
}

/// The host device's passes: one task per (example, head), its scores
/// S = scale·Q·Kᵀ and dO·Vᵀ as sgemm products into per-thread scratch, the
/// softmax rows as the WGSL's formulas, and dQ = dS·K, dK = dSᵀ·Q,
/// dV = (A⊙M)ᵀ·dO as sgemm products written straight into dqkv.
mod host {
    use std::cell::RefCell;

    use rayon::prelude::*;

    use crate::gpu::host::{no_host_kernel, HostFn, SharedOut};
    use crate::gpu::HostCall;
    use crate::ops::dropout::cpu::hash;

    use crate::ops::attention::AttnParams as Params;

    thread_local! {
        /// Per-thread [nq, L] scores and [nq, L] dO·Vᵀ, grown once, reused.
        static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
    }

    pub(super) fn host_for(entry: &str) -> HostFn {
        match entry {
            "attention_backward_queries" => queries,
            "attention_backward_keys" => keys,
            _ => no_host_kernel,
        }
    }

    /// One dispatch's geometry and buffers.
    struct Pass<'a> {
        p: Params,
        l: usize,
        hd: usize,
        d: usize,
        q0: usize,
        nq: usize,
        /// 1/(1 − rate) in f32, as the WGSL.
        kept: f32,
        qkv: &'a [f32],
        dout: &'a [f32],
        dqkv: SharedOut<'a, f32>,
    }

    impl<'a> Pass<'a> {
        fn new(call: &HostCall<'a>) -> Option<Self> {
            let p: Params = call.params(4);
            let (b, l, heads, hd) = (
                p.batch as usize,
                p.tokens as usize,
                p.heads as usize,
                p.head_dim as usize,
            );
            let q0 = p.q_begin as usize;
            if b == 0 || l == 0 || heads == 0 || hd == 0 || q0 >= l {
                return None;
            }
            let d = heads * hd;
            let (qkv, dout) = (call.input::<f32>(0), call.input::<f32>(1));
            let dqkv = call.shared::<f32>(2);
            // The products below read and write through raw pointers: the
            // bound buffers must hold the whole shape (checked when binding).
            assert!(
                qkv.len() >= b * l * 3 * d
                    && dqkv.len() >= b * l * 3 * d
                    && dout.len() >= b * l * d
            );
            let rate = p.dropout_threshold as f32 * 2.328_306_4e-10;
            Some(Pass {
                p,
                l,
                hd,
                d,
                q0,
                nq: l - q0,
                kept: 1.0 / (1.0 - rate),
                qkv,
                dout,
                dqkv,
            })
        }

        /// The dropout factor m_ij of head h of example b.
        #[inline(always)]
        fn factor(&self, b: usize, h: usize, i: usize, j: usize) -> f32 {
            let p = &self.p;
            if p.dropout_threshold == 0 {
                return 1.0;
            }
            let e = ((b as u32).wrapping_mul(p.heads).wrapping_add(h as u32))
                .wrapping_mul(p.tokens)
                .wrapping_add(i as u32)
                .wrapping_mul(p.tokens)
                .wrapping_add(j as u32);
            if hash(p.dropout_seed, e) >= p.dropout_threshold {
                self.kept
            } else {
                0.0
            }
        }

        /// Offset of feature 0 of part (0 Q, 1 K, 2 V) of head h at token t of example b.
        fn at(&self, b: usize, t: usize, part: usize, h: usize) -> usize {
            (b * self.l + t) * 3 * self.d + part * self.d + h * self.hd
        }

        /// s = scale·Q_{q0..}·Kᵀ and pv = dO_{q0..}·Vᵀ, both [nq, L] row-major.
        fn products(&self, b: usize, h: usize, s: &mut [f32], pv: &mut [f32]) {
            let (l, hd, nq) = (self.l, self.hd, self.nq);
            let rs = 3 * self.d as isize;
            let q = self.qkv[self.at(b, self.q0, 0, h)..].as_ptr();
            let k = self.qkv[self.at(b, 0, 1, h)..].as_ptr();
            let v = self.qkv[self.at(b, 0, 2, h)..].as_ptr();
            let go = self.dout[(b * l + self.q0) * self.d + h * hd..].as_ptr();
            // SAFETY: the views stay inside qkv and dout (asserted in `new`);
            // s and pv hold nq·L values each.
            unsafe {
                crate::gpu::gemm::cpu_sgemm::sgemm(
                    nq,
                    hd,
                    l,
                    self.p.scale,
                    q,
                    rs,
                    1,
                    k,
                    1,
                    rs,
                    0.0,
                    s.as_mut_ptr(),
                    l as isize,
                    1,
                );
                crate::gpu::gemm::cpu_sgemm::sgemm(
                    nq,
                    hd,
                    l,
                    1.0,
                    go,
                    self.d as isize,
                    1,
                    v,
                    1,
                    rs,
                    0.0,
                    pv.as_mut_ptr(),
                    l as isize,
                    1,
                );
            }
        }
    }

    /// Runs `task(b, h, s, pv)` over all (example, head) pairs, with scratch.
    fn each_head(pass: &Pass<'_>, task: impl Fn(usize, usize, &mut [f32], &mut [f32]) + Sync) {
        let heads = pass.p.heads as usize;
        let pairs = pass.p.batch as usize * heads;
        let per = pass.nq * pass.l;
        let run = |pair: usize| {
            SCRATCH.with(|cell| {
                let mut buf = cell.borrow_mut();
                if buf.len() < 2 * per {
                    buf.resize(2 * per, 0.0);
                }
                let (s, pv) = buf[..2 * per].split_at_mut(per);
                task(pair / heads, pair % heads, s, pv);
            })
        };
        let flops = 8 * pairs * per * pass.hd;
        if pairs == 1 || flops < 1 << 18 {
            (0..pairs).for_each(run);
        } else {
            (0..pairs).into_par_iter().for_each(run);
        }
    }

    /// dQ (0 for rows < q_begin) and the rows' (max, normaliser, D) into stats.
    fn queries(call: &HostCall<'_>) {
        let Some(pass) = Pass::new(call) else { return };
        let stats = call.shared::<f32>(3);
        let (l, hd, q0, heads) = (pass.l, pass.hd, pass.q0, pass.p.heads as usize);
        let scale = pass.p.scale;
        assert!(stats.len() >= pass.p.batch as usize * heads * l * 3);
        each_head(&pass, |b, h, s, pv| {
            pass.products(b, h, s, pv);
            // SAFETY: (b, h) alone owns its stats rows and its Q columns.
            let st = unsafe { stats.slice(((b * heads + h) * l + q0) * 3, pass.nq * 3) };
            for i in 0..q0 {
                // SAFETY: as above, Q columns of head h of example b.
                unsafe { pass.dqkv.slice(pass.at(b, i, 0, h), hd) }.fill(0.0);
            }
            for (r, (srow, prow)) in s.chunks_exact_mut(l).zip(pv.chunks_exact(l)).enumerate() {
                let i = q0 + r;
                let m = srow.iter().fold(-3.4e38f32, |m, &v| m.max(v));
                let (mut z, mut dsum) = (0.0f32, 0.0f32);
                for (j, (sv, &pvj)) in srow.iter_mut().zip(prow).enumerate() {
                    let e = (*sv - m).exp();
                    z += e;
                    dsum += e * pass.factor(b, h, i, j) * pvj;
                    *sv = e;
                }
                let big_d = dsum / z;
                st[r * 3..r * 3 + 3].copy_from_slice(&[m, z, big_d]);
                // ds_ij = a_ij (m_ij dO_i·V_j − D_i)·scale, over the scores.
                for (j, (sv, &pvj)) in srow.iter_mut().zip(prow).enumerate() {
                    let a = *sv / z;
                    *sv = a * (pass.factor(b, h, i, j) * pvj - big_d) * scale;
                }
            }
            let rs = 3 * pass.d as isize;
            let k = pass.qkv[pass.at(b, 0, 1, h)..].as_ptr();
            let dq = pass.dqkv.as_mut_ptr().wrapping_add(pass.at(b, q0, 0, h));
            // SAFETY: dQ rows q0.. of (b, h) lie inside dqkv (asserted) and only
            // this task writes them; K is read from qkv, which dqkv does not alias.
            unsafe {
                crate::gpu::gemm::cpu_sgemm::sgemm(
                    pass.nq,
                    l,
                    hd,
                    1.0,
                    s.as_ptr(),
                    l as isize,
                    1,
                    k,
                    rs,
                    1,
                    0.0,
                    dq,
                    rs,
                    1,
                );
            }
        });
    }

    /// dK and dV of every key (after the queries pass filled stats).
    fn keys(call: &HostCall<'_>) {
        let Some(pass) = Pass::new(call) else { return };
        let stats: &[f32] = call.output::<f32>(3);
        let (l, hd, q0, heads) = (pass.l, pass.hd, pass.q0, pass.p.heads as usize);
        let scale = pass.p.scale;
        each_head(&pass, |b, h, s, pv| {
            pass.products(b, h, s, pv);
            let st = &stats[((b * heads + h) * l + q0) * 3..][..pass.nq * 3];
            for (r, (srow, prow)) in s
                .chunks_exact_mut(l)
                .zip(pv.chunks_exact_mut(l))
                .enumerate()
            {
                let i = q0 + r;
                let (m, z, big_d) = (st[r * 3], st[r * 3 + 1], st[r * 3 + 2]);
                // s ← ds_ij, pv ← a_ij·m_ij.
                for (j, (sv, pvj)) in srow.iter_mut().zip(prow.iter_mut()).enumerate() {
                    let a = (*sv - m).exp() / z;
                    let am = a * pass.factor(b, h, i, j);
                    *sv = (am * *pvj - a * big_d) * scale;
                    *pvj = am;
                }
            }
            let rs = 3 * pass.d as isize;
            let q = pass.qkv[pass.at(b, q0, 0, h)..].as_ptr();
            let go = pass.dout[(b * l + q0) * pass.d + h * hd..].as_ptr();
            let dk = pass.dqkv.as_mut_ptr().wrapping_add(pass.at(b, 0, 1, h));
            let dv = pass.dqkv.as_mut_ptr().wrapping_add(pass.at(b, 0, 2, h));
            // SAFETY: dK, dV of (b, h) lie inside dqkv (asserted) and only this
            // task writes them; Q and dO are read from other buffers.
            unsafe {
                crate::gpu::gemm::cpu_sgemm::sgemm(
                    l,
                    pass.nq,
                    hd,
                    1.0,
                    s.as_ptr(),
                    1,
                    l as isize,
                    q,
                    rs,
                    1,
                    0.0,
                    dk,
                    rs,
                    1,
                );
                crate::gpu::gemm::cpu_sgemm::sgemm(
                    l,
                    pass.nq,
                    hd,
                    1.0,
                    pv.as_ptr(),
                    1,
                    l as isize,
                    go,
                    pass.d as isize,
                    1,
                    0.0,
                    dv,
                    rs,
                    1,
                );
            }
        });
    }
}

pub mod cpu {
    use crate::ops::attention::AttnShape;

    fn idx(s: &AttnShape, b: usize, t: usize, part: usize, h: usize, c: usize) -> usize {
        let d = s.heads * s.head_dim;
        (b * s.tokens + t) * 3 * d + part * d + h * s.head_dim + c
    }

    /// The probability dropout factors m[i][j] of head h of example b (1
    /// everywhere without dropout), as the kernels draw them.
    pub fn factors(s: &AttnShape, b: usize, h: usize, drop: Option<(u32, f64)>) -> Vec<Vec<f64>> {
        (0..s.tokens)
            .map(|i| {
                (0..s.tokens)
                    .map(|j| match drop {
                        None => 1.0,
                        Some((seed, rate)) => {
                            let e = (((b * s.heads + h) * s.tokens + i) * s.tokens + j) as u32;
                            if crate::ops::dropout::cpu::keep(seed, e, rate) {
                                1.0 / (1.0 - rate)
                            } else {
                                0.0
                            }
                        }
                    })
                    .collect()
            })
            .collect()
    }

    /// The softmax weights a[i][j] of head h of example b.
    fn weights(qkv: &[f64], s: &AttnShape, b: usize, h: usize) -> Vec<Vec<f64>> {
        let scale = 1.0 / (s.head_dim as f64).sqrt();
        (0..s.tokens)
            .map(|i| {
                let sc: Vec<f64> = (0..s.tokens)
                    .map(|j| {
                        (0..s.head_dim)
                            .map(|c| qkv[idx(s, b, i, 0, h, c)] * qkv[idx(s, b, j, 1, h, c)])
                            .sum::<f64>()
                            * scale
                    })
                    .collect();
                let m = sc.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let e: Vec<f64> = sc.iter().map(|v| (v - m).exp()).collect();
                let z: f64 = e.iter().sum();
                e.into_iter().map(|v| v / z).collect()
            })
            .collect()
    }

    /// The forward in f64 ([B, L, d]; rows < q_begin zero), for differences.
    pub fn attention(qkv: &[f64], s: &AttnShape) -> Vec<f64> {
        attention_dropped(qkv, s, None)
    }

    /// With probability dropout (seed, rate), the mask held fixed.
    pub fn attention_dropped(qkv: &[f64], s: &AttnShape, drop: Option<(u32, f64)>) -> Vec<f64> {
        let d = s.heads * s.head_dim;
        let mut out = vec![0.0; s.batch * s.tokens * d];
        for b in 0..s.batch {
            for h in 0..s.heads {
                let a = weights(qkv, s, b, h);
                let m = factors(s, b, h, drop);
                for i in s.q_begin..s.tokens {
                    for c in 0..s.head_dim {
                        out[(b * s.tokens + i) * d + h * s.head_dim + c] = (0..s.tokens)
                            .map(|j| a[i][j] * m[i][j] * qkv[idx(s, b, j, 2, h, c)])
                            .sum();
                    }
                }
            }
        }
        out
    }

    /// dqkv in f64.
    pub fn attention_backward(qkv: &[f64], dout: &[f64], s: &AttnShape) -> Vec<f64> {
        attention_backward_dropped(qkv, dout, s, None)
    }

    /// dqkv in f64 with probability dropout (seed, rate).
    pub fn attention_backward_dropped(
        qkv: &[f64],
        dout: &[f64],
        s: &AttnShape,
        drop: Option<(u32, f64)>,
    ) -> Vec<f64> {
        let d = s.heads * s.head_dim;
        let scale = 1.0 / (s.head_dim as f64).sqrt();
        let mut g = vec![0.0; qkv.len()];
        let go = |b: usize, i: usize, h: usize, c: usize| {
            dout[(b * s.tokens + i) * d + h * s.head_dim + c]
        };
        for b in 0..s.batch {
            for h in 0..s.heads {
                let a = weights(qkv, s, b, h);
                let m = factors(s, b, h, drop);
                for i in s.q_begin..s.tokens {
                    // The gradient of the kept probabilities a_ij·m_ij.
                    let da: Vec<f64> = (0..s.tokens)
                        .map(|j| {
                            m[i][j]
                                * (0..s.head_dim)
                                    .map(|c| go(b, i, h, c) * qkv[idx(s, b, j, 2, h, c)])
                                    .sum::<f64>()
                        })
                        .collect();
                    let big_d: f64 = (0..s.tokens).map(|j| a[i][j] * da[j]).sum();
                    for j in 0..s.tokens {
                        let ds = a[i][j] * (da[j] - big_d) * scale;
                        for c in 0..s.head_dim {
                            g[idx(s, b, i, 0, h, c)] += ds * qkv[idx(s, b, j, 1, h, c)];
                            g[idx(s, b, j, 1, h, c)] += ds * qkv[idx(s, b, i, 0, h, c)];
                            g[idx(s, b, j, 2, h, c)] += a[i][j] * m[i][j] * go(b, i, h, c);
                        }
                    }
                }
            }
        }
        g
    }
}
