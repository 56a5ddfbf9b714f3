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
        ], crate::gpu::host::unported,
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
