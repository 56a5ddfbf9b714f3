//! Per-row minimum with a threshold flag (`shaders/reduce.wgsl`) and its CPU twin.

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::{groups_for, uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc};

const SRC: &str = include_str!("../../shaders/reduce.wgsl");

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct RowMinParams {
    rows: u32,
    row_len: u32,
    strict: u32,
    threshold: f32,
    out_offset: u32,
    _pad: [u32; 3],
}

/// How a row's minimum is compared with the threshold.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Comparison {
    /// min < threshold
    Below,
    /// min ≤ threshold
    AtOrBelow,
}

/// Binds `mins[out_offset + r] = min(values[r, ..])` and
/// `flags[out_offset + r] = mins[..] (<|≤) threshold`.
#[allow(clippy::too_many_arguments)]
pub fn row_min(
    gpu: &Gpu,
    values: &GpuTensor<f32>,
    rows: usize,
    row_len: usize,
    threshold: f32,
    cmp: Comparison,
    mins: &GpuTensor<f32>,
    flags: &GpuTensor<u32>,
    out_offset: usize,
) -> Result<Dispatch> {
    if values.len() < rows * row_len
        || mins.len() < out_offset + rows
        || flags.len() < out_offset + rows
    {
        return Err(Error::shape(
            format!(
                "row_min over {} into {} / {}",
                values.label(),
                mins.label(),
                flags.label()
            ),
            format!(
                "{rows}×{row_len} values, {} mins and flags",
                out_offset + rows
            ),
            format!(
                "{} values, {} mins, {} flags",
                values.len(),
                mins.len(),
                flags.len()
            ),
        ));
    }
    let kernel = gpu.kernel(&KernelDesc::plain(
        "row_min",
        &[SRC],
        &[
            Access::Read,
            Access::ReadWrite,
            Access::ReadWrite,
            Access::Uniform,
        ],
        host::row_min,
    ))?;
    let params = uniform(
        gpu,
        "row_min params",
        &RowMinParams {
            rows: rows as u32,
            row_len: row_len as u32,
            strict: (cmp == Comparison::Below) as u32,
            threshold,
            out_offset: out_offset as u32,
            _pad: [0; 3],
        },
    );
    kernel.dispatch(
        gpu,
        "row_min",
        &[values.buffer(), mins.buffer(), flags.buffer(), &params],
        [groups_for(rows, 64), 1, 1],
    )
}

mod host {
    use rayon::prelude::*;

    use super::RowMinParams;
    use crate::gpu::HostCall;

    /// Below this many values a call runs on the calling thread.
    const PARALLEL_FROM: usize = 1 << 16;
    const LANES: usize = 8;

    /// min(3.4e38, row…), NaNs ignored as the twin's f32::min does; in lanes
    /// (min is exact, so the order does not matter).
    fn min_of(row: &[f32]) -> f32 {
        let pick = |m: f32, v: f32| if v < m { v } else { m };
        let mut lanes = [3.4e38f32; LANES];
        let chunks = row.chunks_exact(LANES);
        let tail = chunks.remainder();
        for ch in chunks {
            for l in 0..LANES {
                lanes[l] = pick(lanes[l], ch[l]);
            }
        }
        tail.iter()
            .chain(&lanes)
            .fold(3.4e38f32, |m, &v| pick(m, v))
    }

    /// `row_min`: one row per invocation, 64 per workgroup.
    pub(super) fn row_min(call: &HostCall<'_>) {
        let p: RowMinParams = call.params(3);
        let values = call.input::<f32>(0);
        let mins = call.output::<f32>(1);
        let flags = call.output::<u32>(2);
        let rows = (p.rows as usize).min(call.workgroups()[0] as usize * 64);
        let (len, at) = (p.row_len as usize, p.out_offset as usize);
        let (strict, threshold) = (p.strict != 0, p.threshold);
        let one = |(r, (m, f)): (usize, (&mut f32, &mut u32))| {
            let best = min_of(&values[r * len..(r + 1) * len]);
            *m = best;
            *f = if strict {
                best < threshold
            } else {
                best <= threshold
            } as u32;
        };
        let (mins, flags) = (&mut mins[at..at + rows], &mut flags[at..at + rows]);
        if rows * len >= PARALLEL_FROM && rows > 1 {
            mins.par_iter_mut()
                .zip(flags.par_iter_mut())
                .enumerate()
                .with_min_len(8)
                .for_each(one);
        } else {
            mins.iter_mut()
                .zip(flags.iter_mut())
                .enumerate()
                .for_each(one);
        }
    }
}

pub mod cpu {
    use super::Comparison;

    pub fn row_min(
        values: &[f32],
        rows: usize,
        row_len: usize,
        threshold: f32,
        cmp: Comparison,
    ) -> (Vec<f32>, Vec<u32>) {
        let mins: Vec<f32> = (0..rows)
            .map(|r| {
                values[r * row_len..(r + 1) * row_len]
                    .iter()
                    .fold(3.4e38f32, |m, &v| m.min(v))
            })
            .collect();
        let flags = mins
            .iter()
            .map(|&m| match cmp {
                Comparison::Below => (m < threshold) as u32,
                Comparison::AtOrBelow => (m <= threshold) as u32,
            })
            .collect();
        (mins, flags)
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
            RowMinParams,
            "RowMinParams",
            &[SRC],
            [rows, row_len, strict, threshold, out_offset]
        );
    }
}
