//! GEMM: `C = act(op(A)·op(B) + bias)` (optionally accumulated into C), the
//! kernel family the transformer and the set-abstraction MLPs are built from.
//!
//! Two variants, both tested against [`cpu::gemm`]:
//! - `Strided` (`shaders/gemm_strided.wgsl`): any shape, any strides (so any
//!   transpose, batch or slice), 4×4 register block, scalar loads.
//! - `Vec4` (`shaders/gemm_vec4.wgsl`): row-major operands with K, N, offsets
//!   and strides multiples of 4; 4×8 register block with vec4 loads.
//!   About twice as fast on lavapipe (see BENCHMARKS.md).
//!
//! - `RowVector` (`shaders/gemm_rowvec.wgsl`): M ≤ 4, any strides; a
//!   workgroup owns 16 columns and splits K across 16 lanes, so a batch-1
//!   product fills a GPU with N/16 workgroups instead of N/4 invocations.
//!
//! `Gemm::new` picks `RowVector` for M ≤ 4, else `Vec4` whenever the layout
//! allows it.

pub mod cpu;
pub(crate) mod cpu_sgemm;
mod host;
mod narrow;
mod split_k;

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::{groups_for, uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc, Recorder};

/// erf for the GELU epilogue (shared with the activation backward).
pub const ERF: &str = include_str!("../../../shaders/erf.wgsl");
const COMMON: &str = include_str!("../../../shaders/gemm_common.wgsl");
const STRIDED: &str = include_str!("../../../shaders/gemm_strided.wgsl");
const VEC4: &str = include_str!("../../../shaders/gemm_vec4.wgsl");
const ROWVEC: &str = include_str!("../../../shaders/gemm_rowvec.wgsl");

/// The most rows `GemmVariant::RowVector` computes.
pub const ROW_VECTOR_MAX_M: usize = 4;

const BINDINGS: &[Access] = &[
    Access::Read,
    Access::Read,
    Access::Read,
    Access::ReadWrite,
    Access::Uniform,
];

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub enum Activation {
    #[default]
    None,
    Relu,
    /// The exact erf form (PyTorch's `nn.GELU()` default).
    Gelu,
    /// max(x, 0) + LEAKY_SLOPE · min(x, 0) (PyTorch's default slope; MπNets').
    LeakyRelu,
}

/// The negative slope of `Activation::LeakyRelu`.
pub const LEAKY_SLOPE: f32 = 0.01;

/// Where a matrix operand lives in its flat buffer: element (r, c) of batch b
/// is at `offset + b·batch_stride + r·row_stride + c·col_stride`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Operand {
    pub offset: usize,
    pub row_stride: usize,
    pub col_stride: usize,
    pub batch_stride: usize,
}

impl Operand {
    /// A contiguous row-major `rows × cols` matrix.
    pub fn row_major(cols: usize) -> Self {
        Operand {
            offset: 0,
            row_stride: cols,
            col_stride: 1,
            batch_stride: 0,
        }
    }
    /// The transpose of a contiguous row-major matrix with `stored_cols` columns.
    pub fn transposed(stored_cols: usize) -> Self {
        Operand {
            offset: 0,
            row_stride: 1,
            col_stride: stored_cols,
            batch_stride: 0,
        }
    }
    /// One past the largest element index touched by a `rows × cols × batch` view.
    fn span(&self, rows: usize, cols: usize, batch: usize) -> usize {
        if rows == 0 || cols == 0 || batch == 0 {
            return 0;
        }
        self.offset
            + (batch - 1) * self.batch_stride
            + (rows - 1) * self.row_stride
            + (cols - 1) * self.col_stride
            + 1
    }
    fn aligned4(&self) -> bool {
        self.offset.is_multiple_of(4)
            && self.row_stride.is_multiple_of(4)
            && self.batch_stride.is_multiple_of(4)
    }
}

/// The shape and layout of one GEMM: op(A) is M×K, op(B) is K×N, C is M×N.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GemmSpec {
    pub m: usize,
    pub n: usize,
    pub k: usize,
    pub batch: usize,
    pub a: Operand,
    pub b: Operand,
    /// `col_stride` must be 1.
    pub c: Operand,
    pub activation: Activation,
    pub bias: bool,
    pub accumulate: bool,
    /// Normalise each row of A over K first (LayerNorm without its affine
    /// part; fold γ into B and β·B into the bias), with this eps.
    pub row_norm: Option<f32>,
}

impl GemmSpec {
    /// Row-major A (M×K), B (K×N) and C (M×N), one batch, no bias.
    pub fn new(m: usize, k: usize, n: usize) -> Self {
        GemmSpec {
            m,
            n,
            k,
            batch: 1,
            a: Operand::row_major(k),
            b: Operand::row_major(n),
            c: Operand::row_major(n),
            activation: Activation::None,
            bias: false,
            accumulate: false,
            row_norm: None,
        }
    }
    /// A is stored K×M (row-major) and used transposed.
    pub fn trans_a(mut self) -> Self {
        self.a = Operand {
            offset: self.a.offset,
            ..Operand::transposed(self.m)
        };
        self
    }
    /// B is stored N×K (row-major), as PyTorch stores a Linear weight.
    pub fn trans_b(mut self) -> Self {
        self.b = Operand {
            offset: self.b.offset,
            ..Operand::transposed(self.k)
        };
        self
    }
    /// `batch` independent products over contiguous, back-to-back matrices.
    pub fn batched(mut self, batch: usize) -> Self {
        self.batch = batch;
        self.a.batch_stride = self.m * self.k;
        self.b.batch_stride = self.k * self.n;
        self.c.batch_stride = self.m * self.n;
        self
    }
    pub fn activation(mut self, activation: Activation) -> Self {
        self.activation = activation;
        self
    }
    pub fn with_bias(mut self) -> Self {
        self.bias = true;
        self
    }
    /// C += act(A·B + bias) instead of C = ….
    pub fn accumulate(mut self) -> Self {
        self.accumulate = true;
        self
    }
    /// Rows of A normalised (mean 0, variance 1, with `eps`) before the product.
    pub fn row_norm(mut self, eps: f32) -> Self {
        self.row_norm = Some(eps);
        self
    }

    pub fn flops(&self) -> f64 {
        2.0 * (self.m * self.n * self.k * self.batch) as f64
    }

    /// Elements each buffer must hold at least: (A, B, bias, C).
    pub fn spans(&self) -> (usize, usize, usize, usize) {
        (
            self.a.span(self.m, self.k, self.batch),
            self.b.span(self.k, self.n, self.batch),
            if self.bias { self.n } else { 0 },
            self.c.span(self.m, self.n, self.batch),
        )
    }

    /// Whether the vec4 variant can run this layout.
    pub fn fits_vec4(&self) -> bool {
        self.k.is_multiple_of(4)
            && self.n.is_multiple_of(4)
            && self.a.col_stride == 1
            && self.b.col_stride == 1
            && self.a.aligned4()
            && self.b.aligned4()
            && self.c.aligned4()
    }

    fn check(&self, lens: (usize, usize, usize, usize)) -> Result<()> {
        if self.m == 0 || self.n == 0 || self.k == 0 || self.batch == 0 {
            return Err(Error::invalid(
                "GEMM shape",
                format!("M, N, K and batch must be positive, got {self:?}"),
            ));
        }
        if self.c.col_stride != 1 {
            return Err(Error::invalid(
                "GEMM output",
                "C must have unit column stride",
            ));
        }
        let need = self.spans();
        let names = ["A", "B", "bias", "C"];
        let have = [lens.0, lens.1, lens.2, lens.3];
        let need = [need.0, need.1, need.2, need.3];
        for i in 0..4 {
            if have[i] < need[i] {
                return Err(Error::shape(
                    format!(
                        "GEMM operand {} (M={}, N={}, K={}, batch={})",
                        names[i], self.m, self.n, self.k, self.batch
                    ),
                    format!("at least {} elements", need[i]),
                    format!("{} elements", have[i]),
                ));
            }
            if need[i] > u32::MAX as usize {
                return Err(Error::invalid(
                    format!("GEMM operand {}", names[i]),
                    "indices exceed u32",
                ));
            }
        }
        Ok(())
    }
}

/// The uniform block of `shaders/gemm_common.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub(crate) struct GemmParams {
    m: u32,
    n: u32,
    k: u32,
    flags: u32,
    a_off: u32,
    a_rs: u32,
    a_cs: u32,
    a_bs: u32,
    b_off: u32,
    b_rs: u32,
    b_cs: u32,
    b_bs: u32,
    c_off: u32,
    c_rs: u32,
    c_bs: u32,
    bias_off: u32,
    eps: f32,
    _pad: [u32; 3],
}

impl GemmParams {
    fn of(spec: &GemmSpec) -> Self {
        let act = match spec.activation {
            Activation::None => 0,
            Activation::Relu => 1,
            Activation::Gelu => 2,
            Activation::LeakyRelu => 3,
        };
        let flags = act
            | if spec.bias { 4 } else { 0 }
            | if spec.accumulate { 8 } else { 0 }
            | if spec.row_norm.is_some() { 16 } else { 0 };
        let u = |v: usize| v as u32;
        GemmParams {
            m: u(spec.m),
            n: u(spec.n),
            k: u(spec.k),
            flags,
            a_off: u(spec.a.offset),
            a_rs: u(spec.a.row_stride),
            a_cs: u(spec.a.col_stride),
            a_bs: u(spec.a.batch_stride),
            b_off: u(spec.b.offset),
            b_rs: u(spec.b.row_stride),
            b_cs: u(spec.b.col_stride),
            b_bs: u(spec.b.batch_stride),
            c_off: u(spec.c.offset),
            c_rs: u(spec.c.row_stride),
            c_bs: u(spec.c.batch_stride),
            bias_off: 0,
            eps: spec.row_norm.unwrap_or(0.0),
            _pad: [0; 3],
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum GemmVariant {
    Strided,
    Vec4,
    RowVector,
}

impl GemmVariant {
    /// Rows × columns of C one invocation computes.
    fn block(self) -> (usize, usize) {
        match self {
            GemmVariant::Strided => (4, 4),
            GemmVariant::Vec4 => (4, 8),
            GemmVariant::RowVector => (ROW_VECTOR_MAX_M, 16),
        }
    }
}

/// Per-adapter launch shape. lavapipe runs a workgroup as SIMD-8 loops, so
/// 8×8 suits it; hardware GPUs want more invocations per workgroup.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct GemmTuning {
    pub workgroup: (u32, u32),
}

impl GemmTuning {
    pub fn for_gpu(gpu: &Gpu) -> Self {
        if gpu.is_software() {
            GemmTuning { workgroup: (8, 8) }
        } else {
            GemmTuning {
                workgroup: (16, 16),
            }
        }
    }
}

/// One GEMM with its buffers bound: build once, record every step.
pub struct Gemm {
    spec: GemmSpec,
    variant: GemmVariant,
    /// One dispatch, or several over consecutive row ranges when M needs
    /// more workgroups than the adapter allows in one grid dimension.
    dispatches: Vec<Dispatch>,
    params: Vec<crate::gpu::Buffer>,
    /// Rows of each dispatch but the last.
    rows_per_part: usize,
    /// Dimensions the step computes on the device (`rows_from`, `depth_from`).
    from_device: Vec<DeviceDim>,
}

/// A u32 copied into a GEMM's parameters before each run: from byte `at`
/// of `source` to byte `field` of dispatch `part`'s uniform.
struct DeviceDim {
    source: crate::gpu::Buffer,
    at: u64,
    part: usize,
    field: u64,
}

impl Gemm {
    /// Binds a GEMM, choosing the fastest variant the layout allows.
    pub fn new(
        gpu: &Gpu,
        spec: GemmSpec,
        a: &GpuTensor<f32>,
        b: &GpuTensor<f32>,
        bias: Option<&GpuTensor<f32>>,
        c: &GpuTensor<f32>,
    ) -> Result<Self> {
        let variant = if spec.m <= ROW_VECTOR_MAX_M {
            GemmVariant::RowVector
        } else if spec.fits_vec4() {
            GemmVariant::Vec4
        } else {
            GemmVariant::Strided
        };
        Self::with_variant(gpu, spec, variant, GemmTuning::for_gpu(gpu), a, b, bias, c)
    }

    #[allow(clippy::too_many_arguments)]
    pub fn with_variant(
        gpu: &Gpu,
        spec: GemmSpec,
        variant: GemmVariant,
        tuning: GemmTuning,
        a: &GpuTensor<f32>,
        b: &GpuTensor<f32>,
        bias: Option<&GpuTensor<f32>>,
        c: &GpuTensor<f32>,
    ) -> Result<Self> {
        if spec.bias != bias.is_some() {
            return Err(Error::invalid(
                "GEMM bias",
                if spec.bias {
                    "the spec asks for a bias but none was given"
                } else {
                    "a bias was given but the spec has none (use with_bias)"
                },
            ));
        }
        spec.check((a.len(), b.len(), bias.map_or(0, |t| t.len()), c.len()))?;
        if variant == GemmVariant::Vec4 && !spec.fits_vec4() {
            return Err(Error::invalid(
                "GEMM variant",
                format!("vec4 needs row-major operands with K, N, offsets and strides multiples of 4: {spec:?}"),
            ));
        }
        if variant == GemmVariant::RowVector && spec.m > ROW_VECTOR_MAX_M {
            return Err(Error::invalid(
                "GEMM variant",
                format!(
                    "the row-vector variant computes at most {ROW_VECTOR_MAX_M} rows, not {}",
                    spec.m
                ),
            ));
        }
        // The row-vector kernel's shape is fixed (16 columns × 16 K lanes).
        let (wx, wy) = match variant {
            GemmVariant::RowVector => (1, 1),
            _ => tuning.workgroup,
        };
        let (entry, sources): (_, &'static [&'static str]) = match variant {
            GemmVariant::Strided => ("gemm_strided", &[ERF, COMMON, STRIDED]),
            GemmVariant::Vec4 => ("gemm_vec4", &[ERF, COMMON, VEC4]),
            GemmVariant::RowVector => ("gemm_rowvec", &[ERF, COMMON, ROWVEC]),
        };
        let kernel = gpu.kernel(&KernelDesc {
            label: entry,
            sources,
            entry,
            bindings: BINDINGS,
            constants: vec![("WG_X", wx as f64), ("WG_Y", wy as f64)],
            host: host::gemm,
        })?;
        let (block_rows, block_cols) = variant.block();
        // Rows one dispatch can cover (65535 row blocks on most adapters).
        let max_groups = gpu.limits().max_compute_workgroups_per_dimension.max(1) as usize;
        let rows_per_dispatch = max_groups * block_rows * wy as usize;
        let bias_buffer = bias.map_or(&gpu.placeholder, |t| t.buffer());
        let (mut dispatches, mut params) = (Vec::new(), Vec::new());
        let mut row0 = 0;
        while row0 < spec.m {
            let part = part_of(&spec, row0, rows_per_dispatch.min(spec.m - row0));
            let u = uniform(gpu, "gemm params", &GemmParams::of(&part));
            let grid = [
                groups_for(part.n, block_cols * wx as usize),
                groups_for(part.m, block_rows * wy as usize),
                part.batch as u32,
            ];
            let label = format!("gemm {}x{}x{}", spec.m, spec.k, spec.n);
            let mut dispatch = kernel.dispatch(
                gpu,
                label,
                &[a.buffer(), b.buffer(), bias_buffer, c.buffer(), &u],
                grid,
            )?;
            dispatch.flops = part.flops() as u64;
            dispatches.push(dispatch);
            params.push(u);
            row0 += part.m;
        }
        Ok(Gemm {
            spec,
            variant,
            dispatches,
            params,
            rows_per_part: rows_per_dispatch,
            from_device: Vec::new(),
        })
    }

    /// The most rows one dispatch of a GEMM covers on `gpu` (`Gemm::new` splits
    /// taller products into several).
    pub fn rows_per_dispatch(gpu: &Gpu) -> usize {
        let max_groups = gpu.limits().max_compute_workgroups_per_dimension.max(1) as usize;
        // Strided and Vec4 both compute 4 rows per invocation.
        max_groups * 4 * GemmTuning::for_gpu(gpu).workgroup.1 as usize
    }

    /// Makes M a value the step computes on the device: each `record` first
    /// copies element `index + j` of `rows` into dispatch j's M (a product
    /// taller than one grid is several dispatches over consecutive row
    /// ranges; each reads the rows of its own range, at most its size), so the
    /// product runs over that many rows (at most `spec.m`, which sizes the
    /// grid and the checks). The packed SA edges use it: their count depends
    /// on the cloud (`ops::sa::packed::OffsetsLayout`). `part_rows` is the
    /// size the caller cut the counts by, which must be this product's
    /// (`rows_per_dispatch`) when it has several dispatches.
    pub fn rows_from(
        mut self,
        rows: &GpuTensor<u32>,
        index: usize,
        part_rows: usize,
    ) -> Result<Self> {
        let parts = self.dispatches.len();
        if parts > 1 && part_rows != self.rows_per_part {
            return Err(Error::invalid(
                "GEMM device row count",
                format!(
                    "counts cut into parts of {part_rows} rows; this product's dispatches hold {}",
                    self.rows_per_part
                ),
            ));
        }
        if index + parts > rows.len() {
            return Err(Error::invalid(
                "GEMM device row count",
                format!(
                    "elements {index}..{} (one per dispatch) of a {}-element tensor",
                    index + parts,
                    rows.len()
                ),
            ));
        }
        for j in 0..parts {
            self.from_device.push(DeviceDim {
                source: rows.buffer().clone(),
                at: 4 * (index + j) as u64,
                part: j,
                field: std::mem::offset_of!(GemmParams, m) as u64,
            });
        }
        Ok(self)
    }

    /// Makes K a device value likewise (element `index`, at most `spec.k`,
    /// for every dispatch): the weight gradients of the packed SA edges,
    /// Xᵀ·dY summed over the real edges.
    pub fn depth_from(mut self, depth: &GpuTensor<u32>, index: usize) -> Result<Self> {
        if index >= depth.len() {
            return Err(Error::invalid(
                "GEMM device depth",
                format!("element {index} of a {}-element tensor", depth.len()),
            ));
        }
        for j in 0..self.dispatches.len() {
            self.from_device.push(DeviceDim {
                source: depth.buffer().clone(),
                at: 4 * index as u64,
                part: j,
                field: std::mem::offset_of!(GemmParams, k) as u64,
            });
        }
        Ok(self)
    }

    pub fn spec(&self) -> &GemmSpec {
        &self.spec
    }

    /// Counts its runs (for `counters` and the cost model) as products of
    /// `rows` rows: what a device row count (`rows_from`) was in a step.
    pub fn count_rows(&mut self, rows: usize) {
        let per = 2 * (self.spec.n * self.spec.k * self.spec.batch) as u64;
        let mut left = rows as u64;
        let parts = self.part_rows();
        for (d, p) in self.dispatches.iter_mut().zip(parts) {
            let here = left.min(p as u64);
            d.flops = here * per;
            left -= here;
        }
    }

    /// Rows of each dispatch, in order.
    fn part_rows(&self) -> Vec<usize> {
        let per = self.rows_per_part;
        (0..self.dispatches.len())
            .map(|j| per.min(self.spec.m - j * per))
            .collect()
    }

    pub fn variant(&self) -> GemmVariant {
        self.variant
    }
    pub fn record(&self, rec: &mut Recorder) {
        for d in &self.from_device {
            rec.copy_bytes(&d.source, d.at, &self.params[d.part], d.field, 4);
        }
        for d in &self.dispatches {
            rec.dispatch(d);
        }
    }
}

/// Rows `row0 .. row0 + rows` of `spec` as a spec of their own (A and C
/// start `row0` rows later; B and the bias are shared).
fn part_of(spec: &GemmSpec, row0: usize, rows: usize) -> GemmSpec {
    let mut part = *spec;
    part.m = rows;
    part.a.offset += row0 * spec.a.row_stride;
    part.c.offset += row0 * spec.c.row_stride;
    part
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spans_and_vec4_eligibility() {
        let s = GemmSpec::new(5, 8, 12);
        assert_eq!(s.spans(), (40, 96, 0, 60));
        assert!(s.fits_vec4());
        assert!(!GemmSpec::new(5, 7, 12).fits_vec4());
        assert!(!GemmSpec::new(5, 8, 12).trans_b().fits_vec4());
        let t = GemmSpec::new(3, 4, 5)
            .trans_a()
            .trans_b()
            .batched(2)
            .with_bias();
        // A stored 4×3, B stored 5×4, two batches each.
        assert_eq!(t.spans(), (24, 40, 5, 30));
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
            GemmParams,
            "GemmParams",
            &[ERF, COMMON, STRIDED],
            [
                m, n, k, flags, a_off, a_rs, a_cs, a_bs, b_off, b_rs, b_cs, b_bs, c_off, c_rs,
                c_bs, bias_off, eps
            ]
        );
    }
}
