//! Y = X·W + b (X [M, K], W [K, N] as the forward stores it, b [N]) backward,
//! as three GEMMs of the forward's kernel: dX = dY·Wᵀ, dW = Xᵀ·dY and
//! db = 1ᵀ·dY (a row of ones). Parameter gradients can accumulate (several
//! uses of one layer, or gradient accumulation); dX can accumulate into a
//! residual stream's gradient.

use crate::error::Result;
use crate::gpu::gemm::{Gemm, GemmSpec};
use crate::gpu::{Gpu, GpuTensor, Recorder};

/// Where a linear layer's backward reads and writes.
pub struct LinearGrads<'a> {
    pub x: &'a GpuTensor<f32>,
    pub w: &'a GpuTensor<f32>,
    pub dy: &'a GpuTensor<f32>,
    /// None when X needs no gradient (the first layer's input).
    pub dx: Option<&'a GpuTensor<f32>>,
    pub dw: &'a GpuTensor<f32>,
    pub db: Option<&'a GpuTensor<f32>>,
}

pub struct LinearBackward {
    dx: Option<Gemm>,
    dw: Gemm,
    db: Option<Gemm>,
    _ones: Option<GpuTensor<f32>>,
}

impl LinearBackward {
    /// `accumulate_dx` adds into dX; `accumulate_params` adds into dW and db.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        gpu: &Gpu,
        m: usize,
        k: usize,
        n: usize,
        t: LinearGrads,
        accumulate_dx: bool,
        accumulate_params: bool,
    ) -> Result<Self> {
        let acc = |s: GemmSpec, on: bool| if on { s.accumulate() } else { s };
        let dx = match t.dx {
            // dX [M, K] = dY [M, N] · Wᵀ (W stored [K, N]).
            Some(dx) => {
                let spec = acc(GemmSpec::new(m, n, k).trans_b(), accumulate_dx);
                Some(Gemm::new(gpu, spec, t.dy, t.w, None, dx)?)
            }
            None => None,
        };
        // dW [K, N] = Xᵀ (X stored [M, K]) · dY.
        let spec = acc(GemmSpec::new(k, m, n).trans_a(), accumulate_params);
        let dw = Gemm::new(gpu, spec, t.x, t.dy, None, t.dw)?;
        let (db, ones) = match t.db {
            Some(db) => {
                let ones = gpu.filled("ones", &[1, m], 1.0f32)?;
                let spec = acc(GemmSpec::new(1, m, n), accumulate_params);
                (
                    Some(Gemm::new(gpu, spec, &ones, t.dy, None, db)?),
                    Some(ones),
                )
            }
            None => (None, None),
        };
        Ok(LinearBackward {
            dx,
            dw,
            db,
            _ones: ones,
        })
    }

    /// Makes M — the rows of X and dY — a device value (element `count_at`
    /// of `t`, at most the M built with): dW and db sum over that many rows
    /// (`Gemm::depth_from`) and dX computes them, its dispatches reading their
    /// rows from `parts.0` on, cut into parts of `parts.1` rows
    /// (`Gemm::rows_from`; the packed SA edges' `OffsetsLayout`).
    pub fn rows_from(
        mut self,
        t: &GpuTensor<u32>,
        count_at: usize,
        parts: (usize, usize),
    ) -> Result<Self> {
        if let Some(g) = self.dx.take() {
            self.dx = Some(g.rows_from(t, parts.0, parts.1)?);
        }
        self.dw = self.dw.depth_from(t, count_at)?;
        if let Some(g) = self.db.take() {
            self.db = Some(g.depth_from(t, count_at)?);
        }
        Ok(self)
    }

    pub fn record(&self, rec: &mut Recorder) {
        let gemms = self.dx.iter().chain([&self.dw]).chain(self.db.iter());
        for g in gemms {
            g.record(rec);
        }
    }
}

pub mod cpu {
    /// (dX, dW, db) in f64 for row-major X [M, K], W [K, N], dY [M, N].
    pub fn linear_backward(
        x: &[f64],
        w: &[f64],
        dy: &[f64],
        m: usize,
        k: usize,
        n: usize,
    ) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let mut dx = vec![0.0; m * k];
        let mut dw = vec![0.0; k * n];
        let mut db = vec![0.0; n];
        for i in 0..m {
            for j in 0..n {
                let g = dy[i * n + j];
                db[j] += g;
                for c in 0..k {
                    dx[i * k + c] += g * w[c * n + j];
                    dw[c * n + j] += x[i * k + c] * g;
                }
            }
        }
        (dx, dw, db)
    }
}
