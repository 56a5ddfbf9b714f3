//! The backward of MπFormer's input embeddings (`ops::tokens`,
//! `shaders/tokens*_backward.wgsl`): the label embedding and robot point ids
//! from the per-point features' gradient, and the token constants (type
//! embedding, action token, joint embedding) from the tokens' gradient.
//! The positional encoding has no parameters and positions take no gradient.

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::{groups_for, uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc, Recorder};

const COMMON: &str = include_str!("../../../shaders/tokens_backward.wgsl");
const FEATURES: &str = include_str!("../../../shaders/tokens_features_backward.wgsl");
const ASSEMBLE: &str = include_str!("../../../shaders/tokens_assemble_backward.wgsl");

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct TokBackParams {
    batch: u32,
    points: u32,
    width: u32,
    robot_points: u32,
    /// point_tokens_backward: the joints in the joint token.
    joints: u32,
    _pad: [u32; 3],
}

pub struct FeatureGrads<'a> {
    /// [B, N, 4], w = label.
    pub cloud: &'a GpuTensor<f32>,
    /// [B, N, F].
    pub dx: &'a GpuTensor<f32>,
    /// [3, F], accumulated.
    pub dlabel: &'a GpuTensor<f32>,
    /// [R, F], accumulated.
    pub dpoint_id: &'a GpuTensor<f32>,
}

pub struct TokenGrads<'a> {
    /// [B, T + 2, d].
    pub dtok: &'a GpuTensor<f32>,
    /// [B, dof] normalised joints.
    pub q: &'a GpuTensor<f32>,
    /// [3 + dof, d], accumulated (its length gives dof).
    pub dconsts: &'a GpuTensor<f32>,
}

pub struct EmbeddingBackward {
    features: Dispatch,
    tokens: Dispatch,
    _params: (crate::gpu::Buffer, crate::gpu::Buffer),
}

impl EmbeddingBackward {
    /// `n` points of `f` features (the first `robot_points` with ids) and
    /// `t` point tokens of width `d`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        gpu: &Gpu,
        batch: usize,
        n: usize,
        f: usize,
        robot_points: usize,
        t: usize,
        d: usize,
        fg: FeatureGrads,
        tg: TokenGrads,
    ) -> Result<Self> {
        let dof = super::constants_joints(tg.dconsts.len(), d).unwrap_or(0);
        let ok = fg.cloud.len() == batch * n * 4
            && fg.dx.len() == batch * n * f
            && fg.dlabel.len() == 3 * f
            && fg.dpoint_id.len() == robot_points * f
            && robot_points <= n
            && tg.dtok.len() == batch * (t + 2) * d
            && dof > 0
            && tg.q.len() == batch * dof;
        if !ok {
            return Err(Error::shape(
                "embedding backward",
                format!("B {batch}, N {n}, F {f}, R {robot_points}, T {t}, d {d}"),
                format!(
                    "cloud {}, dx {}, dlabel {}, dpoint_id {}, dtok {}, q {}, dconsts {}",
                    fg.cloud.len(),
                    fg.dx.len(),
                    fg.dlabel.len(),
                    fg.dpoint_id.len(),
                    tg.dtok.len(),
                    tg.q.len(),
                    tg.dconsts.len()
                ),
            ));
        }
        let pf = uniform(
            gpu,
            "feature backward params",
            &TokBackParams {
                batch: batch as u32,
                points: n as u32,
                width: f as u32,
                robot_points: robot_points as u32,
                joints: 0,
                _pad: [0; 3],
            },
        );
        let pt = uniform(
            gpu,
            "token backward params",
            &TokBackParams {
                batch: batch as u32,
                points: t as u32,
                width: d as u32,
                robot_points: 0,
                joints: dof as u32,
                _pad: [0; 3],
            },
        );
        let k = gpu.kernel(&KernelDesc::plain(
            "point_features_backward",
            &[COMMON, FEATURES],
            &[
                Access::Read,
                Access::Read,
                Access::ReadWrite,
                Access::ReadWrite,
                Access::Uniform,
            ],
            host::point_features_backward,
        ))?;
        let features = k.dispatch(
            gpu,
            "point_features_backward",
            &[
                fg.cloud.buffer(),
                fg.dx.buffer(),
                fg.dlabel.buffer(),
                fg.dpoint_id.buffer(),
                &pf,
            ],
            [groups_for(f, 64), (3 + robot_points) as u32, 1],
        )?;
        let k = gpu.kernel(&KernelDesc::plain(
            "point_tokens_backward",
            &[COMMON, ASSEMBLE],
            &[
                Access::Read,
                Access::Read,
                Access::ReadWrite,
                Access::Uniform,
            ],
            host::point_tokens_backward,
        ))?;
        let tokens = k.dispatch(
            gpu,
            "point_tokens_backward",
            &[tg.dtok.buffer(), tg.q.buffer(), tg.dconsts.buffer(), &pt],
            [groups_for(d, 64), (3 + dof) as u32, 1],
        )?;
        Ok(EmbeddingBackward {
            features,
            tokens,
            _params: (pf, pt),
        })
    }

    pub fn record(&self, rec: &mut Recorder) {
        rec.dispatch(&self.features);
        rec.dispatch(&self.tokens);
    }
}

/// The host device's passes: column sums over fixed chunks of points or
/// examples (partials summed in chunk order), rows of d point_id across
/// rayon's threads.
mod host {
    use rayon::prelude::*;

    use super::TokBackParams;
    use crate::gpu::HostCall;
    use crate::ops::host_util::{chunk_sums, chunking, PAR_MIN};

    /// d label_embedding[r] += Σ dx over points labelled r (r < 3);
    /// d point_id[i] += Σ_b dx[b, i].
    pub(super) fn point_features_backward(call: &HostCall<'_>) {
        let p: TokBackParams = call.params(4);
        let (batch, n, f, robot) = (
            p.batch as usize,
            p.points as usize,
            p.width as usize,
            p.robot_points as usize,
        );
        if f == 0 {
            return;
        }
        let cloud = call.input::<[f32; 4]>(0);
        let dx = call.input::<f32>(1);
        let dlabel = &mut call.output::<f32>(2)[..3 * f];
        let dpoint_id = &mut call.output::<f32>(3)[..robot * f];
        let points = batch * n;
        let mut labels = || {
            let (per, chunks) = chunking(points, f);
            chunk_sums(
                chunks,
                3 * f,
                |k, part| {
                    for i in k * per..((k + 1) * per).min(points) {
                        // u32(round(w)) as the WGSL (ties to even, negatives to 0).
                        let r = cloud[i][3].round_ties_even() as u32 as usize;
                        if r < 3 {
                            let row = &dx[i * f..][..f];
                            for (a, &v) in part[r * f..][..f].iter_mut().zip(row) {
                                *a += v;
                            }
                        }
                    }
                },
                |total| {
                    for (d, t) in dlabel.iter_mut().zip(total) {
                        *d += t;
                    }
                },
            );
        };
        let mut ids = || {
            if robot == 0 {
                return;
            }
            // Each row i of d point_id: Σ over examples first, then added.
            let row = |i: usize, d: &mut [f32]| {
                let mut acc = [0.0f32; 64];
                for c0 in (0..f).step_by(64) {
                    let cw = (f - c0).min(64);
                    let acc = &mut acc[..cw];
                    acc.fill(0.0);
                    for b in 0..batch {
                        for (a, &v) in acc.iter_mut().zip(&dx[(b * n + i) * f + c0..][..cw]) {
                            *a += v;
                        }
                    }
                    for (o, a) in d[c0..c0 + cw].iter_mut().zip(acc.iter()) {
                        *o += a;
                    }
                }
            };
            if robot * batch * f < PAR_MIN {
                dpoint_id
                    .chunks_mut(f)
                    .enumerate()
                    .for_each(|(i, d)| row(i, d));
            } else {
                dpoint_id
                    .par_chunks_mut(f)
                    .with_min_len((4096 / (batch * f).max(1)).max(1))
                    .enumerate()
                    .for_each(|(i, d)| row(i, d));
            }
        };
        if (points + robot * batch) * f < PAR_MIN {
            labels();
            ids();
        } else {
            rayon::join(labels, ids);
        }
    }

    /// d consts [3 + dof, d]: type0 Σ_{b, t < T} dtok[b, t]; action Σ_b dtok[b, T + 1];
    /// joint_bias Σ_b dtok[b, T]; joint_wt[k] Σ_b q[b, k]·dtok[b, T].
    pub(super) fn point_tokens_backward(call: &HostCall<'_>) {
        let p: TokBackParams = call.params(3);
        let (batch, t, d) = (p.batch as usize, p.points as usize, p.width as usize);
        if d == 0 {
            return;
        }
        let dtok = call.input::<f32>(0);
        let q = call.input::<f32>(1);
        let rows = 3 + p.joints as usize;
        let dconsts = &mut call.output::<f32>(2)[..rows * d];
        let row = (t + 2) * d;
        let (per, chunks) = chunking(batch, row);
        chunk_sums(
            chunks,
            rows * d,
            |k, part| {
                let (type0, rest) = part.split_at_mut(d);
                let (action, rest) = rest.split_at_mut(d);
                let (bias, joint) = rest.split_at_mut(d);
                for b in k * per..((k + 1) * per).min(batch) {
                    let ex = &dtok[b * row..][..row];
                    for tok in ex[..t * d].chunks_exact(d) {
                        for (a, &v) in type0.iter_mut().zip(tok) {
                            *a += v;
                        }
                    }
                    let jt = &ex[t * d..][..d];
                    for (a, &v) in action.iter_mut().zip(&ex[(t + 1) * d..][..d]) {
                        *a += v;
                    }
                    for (a, &v) in bias.iter_mut().zip(jt) {
                        *a += v;
                    }
                    for (kk, jr) in joint.chunks_exact_mut(d).enumerate() {
                        let qk = q[b * (rows - 3) + kk];
                        for (a, &v) in jr.iter_mut().zip(jt) {
                            *a += qk * v;
                        }
                    }
                }
            },
            |total| {
                for (o, v) in dconsts.iter_mut().zip(total) {
                    *o += v;
                }
            },
        );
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
            TokBackParams,
            "TokBackParams",
            &[COMMON, FEATURES],
            [batch, points, width, robot_points, joints]
        );
    }
}
