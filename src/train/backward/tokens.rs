//! The backward of MπFormer's input embeddings (`model::tokens`,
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
}

/// Rows of the token constants (as `model::tokens::token_constants`).
pub const CONST_ROWS: usize = 10;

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
    /// [B, 7] normalised joints.
    pub q: &'a GpuTensor<f32>,
    /// [10, d], accumulated.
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
        let ok = fg.cloud.len() == batch * n * 4
            && fg.dx.len() == batch * n * f
            && fg.dlabel.len() == 3 * f
            && fg.dpoint_id.len() == robot_points * f
            && robot_points <= n
            && tg.dtok.len() == batch * (t + 2) * d
            && tg.q.len() == batch * 7
            && tg.dconsts.len() == CONST_ROWS * d;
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
            ], crate::gpu::host::unported,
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
            ], crate::gpu::host::unported,
        ))?;
        let tokens = k.dispatch(
            gpu,
            "point_tokens_backward",
            &[tg.dtok.buffer(), tg.q.buffer(), tg.dconsts.buffer(), &pt],
            [groups_for(d, 64), CONST_ROWS as u32, 1],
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
