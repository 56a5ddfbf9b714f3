//! Ball query (`shaders/ball_query.wgsl`): for each centre, the first
//! `max_neighbours` sources by index with squared distance strictly below r²,
//! and the count kept; and its CPU twin.

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::{groups_for, uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc};

const SRC: &str = include_str!("../../shaders/ball_query.wgsl");

/// Marks an unused neighbour slot.
pub const EMPTY: u32 = u32::MAX;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct BallParams {
    n: u32,
    k: u32,
    batch: u32,
    max_neighbours: u32,
    r2: f32,
    _pad: [u32; 3],
}

/// Binds a ball query: sources `pos` [B, n, 4], centres `idx` [B, k] (local),
/// into `nbr` [B, k, max] and `count` [B, k].
#[allow(clippy::too_many_arguments)]
pub fn ball_query(
    gpu: &Gpu,
    pos: &GpuTensor<f32>,
    idx: &GpuTensor<u32>,
    batch: usize,
    n: usize,
    k: usize,
    radius: f32,
    max_neighbours: usize,
    nbr: &GpuTensor<u32>,
    count: &GpuTensor<u32>,
) -> Result<Dispatch> {
    if radius.is_nan() || radius <= 0.0 || max_neighbours == 0 {
        return Err(Error::invalid(
            "ball query",
            format!("radius {radius} and max_neighbours {max_neighbours} must be positive"),
        ));
    }
    if pos.len() < batch * n * 4
        || idx.len() < batch * k
        || nbr.len() < batch * k * max_neighbours
        || count.len() < batch * k
    {
        return Err(Error::shape(
            "ball query buffers",
            format!("B {batch}, n {n}, k {k}, max {max_neighbours}"),
            format!(
                "{} / {} / {} / {}",
                pos.len(),
                idx.len(),
                nbr.len(),
                count.len()
            ),
        ));
    }
    let kernel = gpu.kernel(&KernelDesc::plain(
        "ball_query",
        &[SRC],
        &[
            Access::Read,
            Access::Read,
            Access::ReadWrite,
            Access::ReadWrite,
            Access::Uniform,
        ],
    ))?;
    let params = uniform(
        gpu,
        "ball params",
        &BallParams {
            n: n as u32,
            k: k as u32,
            batch: batch as u32,
            max_neighbours: max_neighbours as u32,
            r2: radius * radius,
            _pad: [0; 3],
        },
    );
    kernel.dispatch(
        gpu,
        format!("ball_query r={radius}"),
        &[
            pos.buffer(),
            idx.buffer(),
            nbr.buffer(),
            count.buffer(),
            &params,
        ],
        [groups_for(k, 64), batch as u32, 1],
    )
}

pub mod cpu {
    use super::EMPTY;

    /// One example: neighbours [k, max] (EMPTY-padded) and counts [k].
    pub fn ball_query(
        points: &[[f32; 3]],
        centres: &[u32],
        radius: f32,
        max: usize,
    ) -> (Vec<u32>, Vec<u32>) {
        let r2 = radius * radius;
        let mut nbr = vec![EMPTY; centres.len() * max];
        let mut count = vec![0u32; centres.len()];
        for (i, &ci) in centres.iter().enumerate() {
            let c = points[ci as usize];
            let mut kept = 0;
            for (j, p) in points.iter().enumerate() {
                if kept == max {
                    break;
                }
                let e = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
                if e[0] * e[0] + e[1] * e[1] + e[2] * e[2] < r2 {
                    nbr[i * max + kept] = j as u32;
                    kept += 1;
                }
            }
            count[i] = kept as u32;
        }
        (nbr, count)
    }
}
