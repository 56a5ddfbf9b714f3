//! dX = dY ⊙ act′(X) for the forward's activations, and the standalone
//! forward training needs to keep X (`shaders/activation_train.wgsl`): ReLU,
//! GELU (exact erf form, as PyTorch's nn.GELU), LeakyReLU(0.01).

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::gemm::{Activation, ERF, LEAKY_SLOPE};
use crate::gpu::{uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc, Recorder};

const SRC: &str = include_str!("../../shaders/activation_train.wgsl");

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct ActParams {
    n: u32,
    act: u32,
    accumulate: u32,
    /// 0: all n elements; else the pass covers the first `rows` rows of this
    /// width (`rows_from`).
    row_width: u32,
    rows: u32,
    _pad: [u32; 3],
}

pub struct ActivationBackward {
    dispatch: Dispatch,
    params: crate::gpu::Buffer,
    values: ActParams,
    /// Where `rows` comes from before each run (`rows_from`).
    rows_at: Option<(crate::gpu::Buffer, u64)>,
}

/// y = act(x), as its own pass (training keeps x for the backward).
pub struct ActivationForward(ActivationBackward);

impl ActivationForward {
    pub fn new(gpu: &Gpu, act: Activation, x: &GpuTensor<f32>, y: &GpuTensor<f32>) -> Result<Self> {
        ActivationBackward::bind(gpu, "activation_forward", act, x, x, y, false)
            .map(ActivationForward)
    }
    /// Covers only the first `count[index]` rows of `width` (`ActivationBackward::rows_from`).
    pub fn rows_from(
        self,
        gpu: &Gpu,
        count: &GpuTensor<u32>,
        index: usize,
        width: usize,
    ) -> Result<Self> {
        self.0
            .rows_from(gpu, count, index, width)
            .map(ActivationForward)
    }
    pub fn record(&self, rec: &mut Recorder) {
        self.0.record(rec);
    }
}

impl ActivationBackward {
    /// `x` the pre-activation, `dy` the gradient of the activation's output.
    pub fn new(
        gpu: &Gpu,
        act: Activation,
        x: &GpuTensor<f32>,
        dy: &GpuTensor<f32>,
        dx: &GpuTensor<f32>,
        accumulate: bool,
    ) -> Result<Self> {
        Self::bind(gpu, "activation_backward", act, x, dy, dx, accumulate)
    }

    fn bind(
        gpu: &Gpu,
        entry: &'static str,
        act: Activation,
        x: &GpuTensor<f32>,
        dy: &GpuTensor<f32>,
        dx: &GpuTensor<f32>,
        accumulate: bool,
    ) -> Result<Self> {
        let n = x.len();
        if dy.len() != n || dx.len() != n {
            return Err(Error::shape(
                "activation backward",
                format!("{n} values in x, dy and dx"),
                format!("{}, {}", dy.len(), dx.len()),
            ));
        }
        let code = match act {
            Activation::Relu => 1,
            Activation::Gelu => 2,
            Activation::LeakyRelu => 3,
            Activation::None => {
                return Err(Error::invalid(
                    "activation backward",
                    "the identity needs no backward pass",
                ))
            }
        };
        let kernel = gpu.kernel(&KernelDesc::plain(
            entry,
            &[ERF, SRC],
            &[
                Access::Read,
                Access::Read,
                Access::ReadWrite,
                Access::Uniform,
            ],
            host::host_for(entry),
        ))?;
        let values = ActParams {
            n: n as u32,
            act: code,
            accumulate: accumulate as u32,
            row_width: 0,
            rows: 0,
            _pad: [0; 3],
        };
        let params = uniform(gpu, "activation backward params", &values);
        let groups = n.div_ceil(256).max(1);
        let gx = groups.min(65_535);
        let dispatch = kernel.dispatch(
            gpu,
            entry,
            &[x.buffer(), dy.buffer(), dx.buffer(), &params],
            [gx as u32, groups.div_ceil(gx) as u32, 1],
        )?;
        Ok(ActivationBackward {
            dispatch,
            params,
            values,
            rows_at: None,
        })
    }

    /// Makes the pass cover only the first `count[index]` rows of `width`
    /// values (at most all n), a count the step computes on the device: the
    /// packed SA edges, whose rows past the E real ones nothing reads.
    pub fn rows_from(
        mut self,
        gpu: &Gpu,
        count: &GpuTensor<u32>,
        index: usize,
        width: usize,
    ) -> Result<Self> {
        let n = self.values.n as usize;
        if width == 0 || n % width != 0 || index >= count.len() {
            return Err(Error::invalid(
                "activation device row count",
                format!(
                    "rows of {width} values over {n} (a divisor), counted at element {index} of a {}-element tensor",
                    count.len()
                ),
            ));
        }
        self.values.row_width = width as u32;
        gpu.write_uniform(&self.params, &self.values);
        self.rows_at = Some((count.buffer().clone(), 4 * index as u64));
        Ok(self)
    }

    pub fn record(&self, rec: &mut Recorder) {
        if let Some((source, at)) = &self.rows_at {
            let field = std::mem::offset_of!(ActParams, rows) as u64;
            rec.copy_bytes(source, *at, &self.params, field, 4);
        }
        rec.dispatch(&self.dispatch);
    }
}

/// The host device's passes: the WGSL's formulas in f32 (GELU with the
/// WGSL's own erf, A&S 7.1.26, written to vectorise: `lanes::erf`), chunks
/// of elements across rayon's threads.
mod host {
    use std::f32::consts::FRAC_1_SQRT_2;

    use rayon::prelude::*;

    use super::ActParams;
    use crate::gpu::gemm::LEAKY_SLOPE;
    use crate::gpu::host::{lanes, no_host_kernel, HostFn};
    use crate::gpu::HostCall;

    /// Elements per task: GELU (erf, exp) pays for threads sooner than the
    /// memory-bound piecewise-linear ones.
    const GELU_CHUNK: usize = 1 << 12;
    const CHUNK: usize = 1 << 16;

    pub(super) fn host_for(entry: &str) -> HostFn {
        match entry {
            "activation_forward" => forward,
            "activation_backward" => backward,
            _ => no_host_kernel,
        }
    }

    #[inline(always)]
    fn gelu(v: f32) -> f32 {
        0.5 * v * (1.0 + lanes::erf(v * FRAC_1_SQRT_2))
    }

    #[inline(always)]
    fn gelu_slope(v: f32) -> f32 {
        let cdf = 0.5 * (1.0 + lanes::erf(v * FRAC_1_SQRT_2));
        let pdf = 0.398_942_3 * lanes::exp_nonpositive(-0.5 * v * v);
        cdf + v * pdf
    }

    /// `o = f(a, b, o)` elementwise over equal-length slices, in chunks of
    /// `chunk` across threads when there are several.
    fn each(
        o: &mut [f32],
        a: &[f32],
        b: &[f32],
        chunk: usize,
        f: impl Fn(f32, f32, f32) -> f32 + Sync,
    ) {
        let run = |o: &mut [f32], a: &[f32], b: &[f32]| {
            for ((o, &a), &b) in o.iter_mut().zip(a).zip(b) {
                *o = f(a, b, *o);
            }
        };
        if o.len() <= 2 * chunk {
            run(o, a, b);
        } else {
            o.par_chunks_mut(chunk)
                .zip(a.par_chunks(chunk))
                .zip(b.par_chunks(chunk))
                .for_each(|((o, a), b)| run(o, a, b));
        }
    }

    /// Elements the pass covers: all n, or the first `rows` rows of `row_width`.
    pub(super) fn extent(p: &ActParams) -> usize {
        let n = p.n as usize;
        match p.row_width as usize {
            0 => n,
            w => (p.rows as usize).min(n / w) * w,
        }
    }

    /// y = act(x) (binding 1 is x again, unused).
    fn forward(call: &HostCall<'_>) {
        let p: ActParams = call.params(3);
        let n = extent(&p);
        let x = &call.input::<f32>(0)[..n];
        let y = &mut call.output::<f32>(2)[..n];
        match p.act {
            1 => each(y, x, x, CHUNK, |v, _, _| v.max(0.0)),
            2 => each(y, x, x, GELU_CHUNK, |v, _, _| gelu(v)),
            _ => each(
                y,
                x,
                x,
                CHUNK,
                |v, _, _| if v > 0.0 { v } else { LEAKY_SLOPE * v },
            ),
        }
    }

    /// dx = dy ⊙ act′(x), or dx += that.
    fn backward(call: &HostCall<'_>) {
        let p: ActParams = call.params(3);
        let n = extent(&p);
        let x = &call.input::<f32>(0)[..n];
        let dy = &call.input::<f32>(1)[..n];
        let dx = &mut call.output::<f32>(2)[..n];
        let acc = p.accumulate == 1;
        macro_rules! run {
            ($chunk:expr, $slope:expr) => {
                if acc {
                    each(dx, x, dy, $chunk, |v, g, o| o + g * $slope(v))
                } else {
                    each(dx, x, dy, $chunk, |v, g, _| g * $slope(v))
                }
            };
        }
        match p.act {
            1 => run!(CHUNK, |v: f32| if v > 0.0 { 1.0f32 } else { 0.0 }),
            2 => run!(GELU_CHUNK, gelu_slope),
            _ => run!(CHUNK, |v: f32| if v > 0.0 { 1.0f32 } else { LEAKY_SLOPE }),
        }
    }
}

/// act′(x) in f64.
pub fn derivative(act: Activation, x: f64) -> f64 {
    match act {
        Activation::None => 1.0,
        Activation::Relu => (x > 0.0) as u8 as f64,
        Activation::Gelu => {
            let cdf = 0.5 * (1.0 + libm::erf(x / std::f64::consts::SQRT_2));
            let pdf = (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt();
            cdf + x * pdf
        }
        Activation::LeakyRelu => {
            if x > 0.0 {
                1.0
            } else {
                LEAKY_SLOPE as f64
            }
        }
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
            ActParams,
            "ActParams",
            &[ERF, SRC],
            [n, act, accumulate, row_width, rows]
        );
    }
}
