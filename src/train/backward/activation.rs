//! dX = dY ⊙ act′(X) for the forward's activations, and the standalone
//! forward training needs to keep X (`shaders/activation_train.wgsl`): ReLU,
//! GELU (exact erf form, as PyTorch's nn.GELU), LeakyReLU(0.01).

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::gemm::{Activation, ERF, LEAKY_SLOPE};
use crate::gpu::{uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc, Recorder};

const SRC: &str = include_str!("../../../shaders/activation_train.wgsl");

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct ActParams {
    n: u32,
    act: u32,
    accumulate: u32,
    _pad: u32,
}

pub struct ActivationBackward {
    dispatch: Dispatch,
    _params: crate::gpu::Buffer,
}

/// y = act(x), as its own pass (training keeps x for the backward).
pub struct ActivationForward(ActivationBackward);

impl ActivationForward {
    pub fn new(gpu: &Gpu, act: Activation, x: &GpuTensor<f32>, y: &GpuTensor<f32>) -> Result<Self> {
        ActivationBackward::bind(gpu, "activation_forward", act, x, x, y, false)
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
            ], crate::gpu::host::unported,
        ))?;
        let params = uniform(
            gpu,
            "activation backward params",
            &ActParams {
                n: n as u32,
                act: code,
                accumulate: accumulate as u32,
                _pad: 0,
            },
        );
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
            _params: params,
        })
    }

    pub fn record(&self, rec: &mut Recorder) {
        rec.dispatch(&self.dispatch);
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
