//! Input embeddings and token assembly (`shaders/tokens*.wgsl`): per-point
//! features (label embedding + robot point ids), and the 100-token sequence —
//! 98 point tokens with the 3-D positional encoding, the joint token, the
//! action token. With CPU twins; the backward is `backward.rs`.

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::{groups_for, uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc};

pub mod backward;

const COMMON: &str = include_str!("../../../shaders/tokens.wgsl");
const FEATURES: &str = include_str!("../../../shaders/tokens_features.wgsl");
const ASSEMBLE: &str = include_str!("../../../shaders/tokens_assemble.wgsl");

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct Params {
    batch: u32,
    points: u32,
    width: u32,
    robot_points: u32,
    frequencies: u32,
    /// point_tokens: the joints in the joint token (point_features: 0).
    joints: u32,
    _pad: [u32; 2],
}

/// Frequencies of the positional encoding for width d: ⌈d/6⌉.
pub fn frequencies(d: usize) -> usize {
    d.div_ceil(6)
}

/// Binds point_features: `cloud` [B, N, 4] (w = label) → `x` [B, N, F].
#[allow(clippy::too_many_arguments)]
pub fn point_features(
    gpu: &Gpu,
    cloud: &GpuTensor<f32>,
    batch: usize,
    n: usize,
    label_embedding: &GpuTensor<f32>,
    point_id: &GpuTensor<f32>,
    robot_points: usize,
    x: &GpuTensor<f32>,
) -> Result<Dispatch> {
    let f = label_embedding.len() / 3;
    if label_embedding.len() != 3 * f
        || point_id.len() != robot_points * f
        || cloud.len() < batch * n * 4
        || x.len() < batch * n * f
        || robot_points > n
    {
        return Err(Error::shape(
            "point features",
            format!("3×F labels, {robot_points}×F ids, {batch}×{n} points"),
            format!(
                "{} / {} / {} / {}",
                label_embedding.len(),
                point_id.len(),
                cloud.len(),
                x.len()
            ),
        ));
    }
    let kernel = gpu.kernel(&KernelDesc::plain(
        "point_features",
        &[COMMON, FEATURES],
        &[
            Access::Uniform,
            Access::Read,
            Access::Read,
            Access::Read,
            Access::ReadWrite,
        ],
        host::point_features,
    ))?;
    let params = uniform(
        gpu,
        "features params",
        &Params {
            batch: batch as u32,
            points: n as u32,
            width: f as u32,
            robot_points: robot_points as u32,
            frequencies: 0,
            joints: 0,
            _pad: [0; 2],
        },
    );
    kernel.dispatch(
        gpu,
        "point_features",
        &[
            &params,
            cloud.buffer(),
            label_embedding.buffer(),
            point_id.buffer(),
            x.buffer(),
        ],
        [groups_for(n, 64), batch as u32, 1],
    )
}

/// Rows of the constants tensor point_tokens reads ([token_constant_rows(dof), d]):
/// the point type embedding, the action token (its type embedding summed in),
/// the joint token's bias (its type embedding summed in), then the joint
/// embedding's Wᵀ [dof, d].
pub fn token_constant_rows(dof: usize) -> usize {
    3 + dof
}

/// The joints a constants tensor of `len` values at width `d` carries, if it is one.
pub fn constants_joints(len: usize, d: usize) -> Option<usize> {
    (d > 0 && len.is_multiple_of(d) && len / d > 3).then(|| len / d - 3)
}

/// Packs the constants of point_tokens in the order of [`TOKEN_CONSTANT_ROWS`].
pub fn token_constants(
    type0: &[f32],
    action: &[f32],
    joint_bias: &[f32],
    joint_wt: &[f32],
) -> Vec<f32> {
    [type0, action, joint_bias, joint_wt].concat()
}

/// Binds point_tokens: `feat` [B, T, d], `pos` [B, T, 4] and the normalised
/// joints `q` [B, dof] → `tok` [B, T+2, d]: the point tokens, the joint token
/// (row T) and the action token (row T+1); `consts` as [`token_constants`]
/// ([3 + dof, d]: its length gives dof).
#[allow(clippy::too_many_arguments)]
pub fn point_tokens(
    gpu: &Gpu,
    feat: &GpuTensor<f32>,
    pos: &GpuTensor<f32>,
    q: &GpuTensor<f32>,
    batch: usize,
    t: usize,
    d: usize,
    consts: &GpuTensor<f32>,
    bounds: &GpuTensor<f32>,
    tok: &GpuTensor<f32>,
) -> Result<Dispatch> {
    let dof = constants_joints(consts.len(), d).unwrap_or(0);
    if feat.len() < batch * t * d
        || pos.len() < batch * t * 4
        || dof == 0
        || q.len() < batch * dof
        || bounds.len() != 6
        || tok.len() < batch * (t + 2) * d
    {
        return Err(Error::shape(
            "token assembly",
            format!("B {batch}, T {t}, d {d}"),
            format!(
                "feat {}, pos {}, q {}, constants {}, tok {}",
                feat.len(),
                pos.len(),
                q.len(),
                consts.len(),
                tok.len()
            ),
        ));
    }
    let kernel = gpu.kernel(&KernelDesc::plain(
        "point_tokens",
        &[COMMON, ASSEMBLE],
        &[
            Access::Uniform,
            Access::Read,
            Access::Read,
            Access::Read,
            Access::Read,
            Access::Read,
            Access::ReadWrite,
        ],
        host::point_tokens,
    ))?;
    let params = uniform(
        gpu,
        "tokens params",
        &Params {
            batch: batch as u32,
            points: t as u32,
            width: d as u32,
            robot_points: 0,
            frequencies: frequencies(d) as u32,
            joints: dof as u32,
            _pad: [0; 2],
        },
    );
    kernel.dispatch(
        gpu,
        "point_tokens",
        &[
            &params,
            feat.buffer(),
            pos.buffer(),
            q.buffer(),
            consts.buffer(),
            bounds.buffer(),
            tok.buffer(),
        ],
        [groups_for((t + 2) * d, 64), batch as u32, 1],
    )
}

/// The host device's versions of the two kernels, element for element as
/// the WGSL (f32, same formulas), rows split across rayon's threads.
mod host {
    use std::cell::RefCell;

    use rayon::prelude::*;

    use super::Params;
    use crate::gpu::HostCall;

    thread_local! {
        /// The calling thread's 10000^(f/F) table (F values), reused across calls.
        static DIVISORS: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
    }

    /// Output elements below which a call stays on one thread.
    const PARALLEL_MIN: usize = 1 << 15;

    /// point_features: one row of F per (example, point) the grid covers.
    pub(super) fn point_features(call: &HostCall<'_>) {
        let p: Params = call.params(0);
        let [gx, gy, _] = call.workgroups();
        let n = p.points as usize;
        let f = p.width as usize;
        let r = p.robot_points as usize;
        let nx = n.min(gx as usize * 64);
        let nb = (p.batch as usize).min(gy as usize);
        if nx == 0 || nb == 0 || f == 0 {
            return;
        }
        let cloud = call.input::<[f32; 4]>(1);
        let labels = call.input::<f32>(2);
        let ids = call.input::<f32>(3);
        let x = call.output::<f32>(4);
        let row = |i_row: usize, out: &mut [f32]| {
            let (b, i) = (i_row / nx, i_row % nx);
            // WGSL round() ties to even.
            let label = cloud[b * n + i][3].round_ties_even().clamp(0.0, 2.0) as usize;
            let emb = &labels[label * f..(label + 1) * f];
            if i < r {
                let id = &ids[i * f..(i + 1) * f];
                for ((o, e), d) in out.iter_mut().zip(emb).zip(id) {
                    *o = e + d;
                }
            } else {
                out.copy_from_slice(emb);
            }
        };
        // Rows (b, i < nx) of x; when nx < n (never in practice) rows past nx stay untouched.
        if nx == n {
            let x = &mut x[..nb * n * f];
            if nb * n * f < PARALLEL_MIN {
                x.chunks_mut(f).enumerate().for_each(|(k, o)| row(k, o));
            } else {
                x.par_chunks_mut(f)
                    .with_min_len(64)
                    .enumerate()
                    .for_each(|(k, o)| row(k, o));
            }
        } else {
            for b in 0..nb {
                let x = &mut x[b * n * f..(b * n + nx) * f];
                x.chunks_mut(f)
                    .enumerate()
                    .for_each(|(i, o)| row(b * nx + i, o));
            }
        }
    }

    /// point_tokens: one row of d per (example, token); the grid's x always
    /// covers the T + 2 tokens (groups_for((T+2)·d, 64)), y the examples.
    pub(super) fn point_tokens(call: &HostCall<'_>) {
        let p: Params = call.params(0);
        let [gx, gy, _] = call.workgroups();
        let (t_count, d) = (p.points as usize, p.width as usize);
        let tokens = t_count + 2;
        let nb = (p.batch as usize).min(gy as usize);
        // Elements of each example the grid reaches (all of them when bound by point_tokens).
        let elems = (tokens * d).min(gx as usize * 64);
        if nb == 0 || d == 0 || elems == 0 {
            return;
        }
        let feat = call.input::<f32>(1);
        let pos = call.input::<[f32; 4]>(2);
        let q = call.input::<f32>(3);
        let consts = call.input::<f32>(4);
        let bounds = call.input::<f32>(5);
        let tok = call.output::<f32>(6);
        let freqs = (p.frequencies as usize).max(1);
        let two_f = 2 * freqs;
        DIVISORS.with(|cell| {
            let div = &mut *cell.borrow_mut();
            // 10000^(f/F) once per frequency (the same f32 pow as each WGSL invocation).
            div.clear();
            div.extend((0..freqs).map(|f| 10000f32.powf(f as f32 / freqs as f32)));
            let div = &div[..];
            let lo = [bounds[0], bounds[1], bounds[2]];
            let hi = [bounds[3], bounds[4], bounds[5]];
            const PI: f32 = std::f32::consts::PI;
            let row = |r: usize, out: &mut [f32]| {
                let (b, t) = (r / tokens, r % tokens);
                if t == t_count + 1 {
                    out.copy_from_slice(&consts[d..d + out.len()]);
                } else if t == t_count {
                    out.copy_from_slice(&consts[2 * d..2 * d + out.len()]);
                    let dof = p.joints as usize;
                    for k in 0..dof {
                        let qk = q[b * dof + k];
                        let w = &consts[(3 + k) * d..(3 + k) * d + out.len()];
                        for (o, w) in out.iter_mut().zip(w) {
                            *o += qk * w;
                        }
                    }
                } else {
                    let ft = &feat[(b * t_count + t) * d..][..out.len()];
                    let xyz = pos[b * t_count + t];
                    let u: [f32; 3] = std::array::from_fn(|k| {
                        2.0 * PI * ((xyz[k] - lo[k]) / (hi[k] - lo[k]) - 0.5)
                    });
                    // Channel c = coord·2F + 2f (+1 for cos): sin and cos of one angle.
                    for (c0, o2) in out.chunks_mut(2).enumerate() {
                        let c = 2 * c0;
                        let coord = c / two_f;
                        let a = u[coord] * PI / div[(c % two_f) / 2];
                        o2[0] = ft[c] + (a.sin() + consts[c]);
                        if o2.len() == 2 {
                            o2[1] = ft[c + 1] + (a.cos() + consts[c + 1]);
                        }
                    }
                }
            };
            if elems == tokens * d {
                let tok = &mut tok[..nb * tokens * d];
                if nb * tokens * d < PARALLEL_MIN {
                    tok.chunks_mut(d).enumerate().for_each(|(k, o)| row(k, o));
                } else {
                    tok.par_chunks_mut(d)
                        .with_min_len(8)
                        .enumerate()
                        .for_each(|(k, o)| row(k, o));
                }
            } else {
                // A grid short of the tokens (not bound so): whole rows, then the partial one.
                for b in 0..nb {
                    let ex = &mut tok[b * tokens * d..b * tokens * d + elems];
                    ex.chunks_mut(d)
                        .enumerate()
                        .for_each(|(t, o)| row(b * tokens + t, o));
                }
            }
        });
    }
}

pub mod cpu {
    use super::frequencies;
    use std::f64::consts::PI;

    /// PositionEncoding3D (spec-models §1.2.5) of one position, width d.
    pub fn positional_encoding(p: [f32; 3], lo: [f32; 3], hi: [f32; 3], d: usize) -> Vec<f64> {
        let f_count = frequencies(d);
        let mut e = Vec::with_capacity(6 * f_count);
        for c in 0..3 {
            let u = 2.0 * PI * ((p[c] as f64 - lo[c] as f64) / (hi[c] as f64 - lo[c] as f64) - 0.5);
            for f in 0..f_count {
                let a = u * PI / 10000f64.powf(f as f64 / f_count as f64);
                e.push(a.sin());
                e.push(a.cos());
            }
        }
        e.truncate(d);
        e
    }

    pub fn point_features(
        labels: &[f32],
        label_embedding: &[f32],
        point_id: &[f32],
        robot_points: usize,
    ) -> Vec<f32> {
        let f = label_embedding.len() / 3;
        let mut x = Vec::with_capacity(labels.len() * f);
        for (i, &l) in labels.iter().enumerate() {
            let l = l.round().clamp(0.0, 2.0) as usize;
            x.extend((0..f).map(|c| {
                label_embedding[l * f + c]
                    + if i < robot_points {
                        point_id[i * f + c]
                    } else {
                        0.0
                    }
            }));
        }
        x
    }

    /// One example's tokens [T+2, d] from its joints `q` (normalised, dof of
    /// them) and the constants of `token_constants` ([3 + dof, d]).
    pub fn point_tokens(
        feat: &[f32],
        pos: &[[f32; 3]],
        q: &[f32],
        consts: &[f32],
        lo: [f32; 3],
        hi: [f32; 3],
        d: usize,
    ) -> Vec<f32> {
        let row = |r: usize| &consts[r * d..(r + 1) * d];
        let (type0, action, joint_bias) = (row(0), row(1), row(2));
        let t = pos.len();
        let mut tok = vec![0.0f32; (t + 2) * d];
        for (i, p) in pos.iter().enumerate() {
            let pe = positional_encoding(*p, lo, hi, d);
            for c in 0..d {
                tok[i * d + c] = (feat[i * d + c] as f64 + (pe[c] + type0[c] as f64)) as f32;
            }
        }
        for c in 0..d {
            let dot: f64 = (0..q.len())
                .map(|k| q[k] as f64 * row(3 + k)[c] as f64)
                .sum();
            tok[t * d + c] = (joint_bias[c] as f64 + dot) as f32;
        }
        tok[(t + 1) * d..].copy_from_slice(action);
        tok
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
            Params,
            "Params",
            &[COMMON, FEATURES],
            [batch, points, width, robot_points, frequencies, joints]
        );
    }
}
