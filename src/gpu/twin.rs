//! The twin check: on a wgpu device, every dispatch is also run by its host
//! implementation (its CPU twin) on the same inputs, and the buffers each
//! wrote are compared. `avoid selftest` runs whole workloads (policy steps,
//! a rollout, training steps) this way, so every kernel they use is checked
//! at the shapes and data they really see, on whatever adapter is at hand.
//!
//! While a check is on (`Gpu::start_twin_check`), a recorder runs each
//! dispatch at once: it submits what came before (so the inputs are
//! current), reads every bound buffer, runs the dispatch alone, reads what it
//! wrote, and runs the twin on copies of the inputs. Slow by design.

use std::collections::BTreeMap;
use std::fmt;
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::gpu::context::foreign_buffer;
use crate::gpu::host::HostBuffer;
use crate::gpu::kernel::Bound;
use crate::gpu::readback::PendingRead;
use crate::gpu::{Access, Buffer, Dispatch, Gpu, HostCall, Readback};

/// An output element may differ from its twin by this fraction of the
/// largest magnitude in that output (summation order, fused multiply-adds,
/// a GPU's own exp/erf): a wrong kernel errs by O(1).
pub const DEFAULT_TOLERANCE: f64 = 1e-3;

/// What one (kernel, dispatch label) gave, worst over its calls.
#[derive(Clone, Debug, PartialEq)]
pub struct TwinRow {
    pub kernel: String,
    pub dispatch: String,
    pub workgroups: [u32; 3],
    pub calls: usize,
    /// Output elements compared (the last call's).
    pub elements: usize,
    /// max |gpu − host| / the larger of the output's and the inputs' largest
    /// magnitudes (at least 1e-6).
    pub max_error: f64,
    /// Elements that differ where an exact match is due: integer-like words
    /// (both with a zero exponent: indices, counts, flags) and non-finite values.
    pub exact_mismatches: usize,
    /// Why the twin could not be compared (it panicked, a read failed).
    pub failure: Option<String>,
}

impl TwinRow {
    pub fn passes(&self, tolerance: f64) -> bool {
        self.failure.is_none() && self.exact_mismatches == 0 && self.max_error <= tolerance
    }
}

/// The rows of one check.
#[derive(Clone, Debug, Default)]
pub struct TwinCheck {
    rows: BTreeMap<(String, String), TwinRow>,
}

impl TwinCheck {
    /// The rows, worst first.
    pub fn rows(&self) -> Vec<TwinRow> {
        let mut rows: Vec<TwinRow> = self.rows.values().cloned().collect();
        rows.sort_by(|a, b| {
            let bad = |r: &TwinRow| (r.failure.is_some(), r.exact_mismatches > 0);
            bad(b)
                .cmp(&bad(a))
                .then(b.max_error.total_cmp(&a.max_error))
        });
        rows
    }

    fn add(&mut self, row: TwinRow) {
        let key = (row.kernel.clone(), row.dispatch.clone());
        match self.rows.get_mut(&key) {
            None => {
                self.rows.insert(key, row);
            }
            Some(r) => {
                r.calls += 1;
                r.elements = row.elements;
                r.workgroups = row.workgroups;
                r.max_error = r.max_error.max(row.max_error);
                r.exact_mismatches += row.exact_mismatches;
                if r.failure.is_none() {
                    r.failure = row.failure;
                }
            }
        }
    }
}

/// How one output compares with its twin.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Difference {
    pub elements: usize,
    pub max_error: f64,
    pub exact_mismatches: usize,
}

/// The largest finite magnitude among float-like words (integers read as
/// floats are subnormal; bit patterns past 1e12 are not data either).
pub fn magnitude(bytes: &[u8]) -> f64 {
    bytes
        .chunks_exact(4)
        .map(|w| f32::from_le_bytes([w[0], w[1], w[2], w[3]]).abs())
        .filter(|v| v.is_normal() && *v < 1e12)
        .fold(0.0f32, f32::max) as f64
}

/// Compares two outputs word by word (see [`TwinRow`] for the rules); float
/// differences are divided by `scale` (at least 1e-6).
pub fn compare_words(gpu: &[u8], host: &[u8], scale: f64) -> Difference {
    let words = |b: &[u8]| -> Vec<u32> { bytemuck::pod_collect_to_vec(&b[..b.len() / 4 * 4]) };
    let (g, h) = (words(gpu), words(host));
    let exponent_zero = |w: u32| w & 0x7f80_0000 == 0;
    let scale = scale.max(1e-6);
    let mut d = Difference {
        elements: g.len().min(h.len()),
        ..Difference::default()
    };
    d.exact_mismatches += g.len().abs_diff(h.len());
    for (&gw, &hw) in g.iter().zip(&h) {
        if gw == hw {
            continue;
        }
        let (gv, hv) = (f32::from_bits(gw), f32::from_bits(hw));
        if (exponent_zero(gw) && exponent_zero(hw)) || !gv.is_finite() || !hv.is_finite() {
            if !(gv.is_nan() && hv.is_nan()) {
                d.exact_mismatches += 1;
            }
            continue;
        }
        d.max_error = d.max_error.max((gv as f64 - hv as f64).abs() / scale);
    }
    d
}

/// Reads whole buffers back in one submit. A buffer that cannot be copied
/// from (the zeroed placeholder of absent inputs) reads as zeros.
fn read_buffers(gpu: &Gpu, buffers: &[&wgpu::Buffer], what: &str) -> Result<Vec<Vec<u8>>> {
    let w = gpu
        .wgpu()
        .ok_or_else(|| Error::invalid("twin check", "needs a wgpu device"))?;
    let mut reads = Vec::new();
    let mut end = 0u64;
    for b in buffers
        .iter()
        .filter(|b| b.usage().contains(wgpu::BufferUsages::COPY_SRC))
    {
        let offset = end.div_ceil(256) * 256;
        reads.push(PendingRead {
            source: Buffer::Wgpu((*b).clone()),
            label: what.to_string(),
            offset,
            bytes: b.size(),
        });
        end = offset + b.size();
    }
    let mut readback = Readback::new();
    let mut encoder = w
        .device
        .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(what) });
    let total = readback.encode(gpu, &mut encoder, &reads)?;
    let submission = gpu.submit_buffers(what, vec![encoder.finish()])?;
    let out = readback.collect(gpu, submission, total, what)?;
    let bytes = out.bytes();
    let mut next = reads.iter();
    Ok(buffers
        .iter()
        .map(|b| {
            if b.usage().contains(wgpu::BufferUsages::COPY_SRC) {
                let r = next.next().expect("one read per copyable buffer");
                bytes[r.offset as usize..(r.offset + r.bytes) as usize].to_vec()
            } else {
                vec![0u8; b.size() as usize]
            }
        })
        .collect())
}

/// Runs `d` on the GPU alone and its twin on the same inputs; adds the row
/// to the gpu's check. Everything recorded before `d` has been submitted.
pub(crate) fn check_dispatch(gpu: &Gpu, d: &Dispatch) -> Result<()> {
    let w = gpu
        .wgpu()
        .ok_or_else(|| Error::invalid("twin check", "needs a wgpu device"))?;
    let label = d.label.to_string();
    let kernel = &d.kernel;
    let access = kernel.bindings();
    let (Some(pipeline), Bound::Wgpu(bind_group, buffers)) = (kernel.pipeline(), &d.bound) else {
        return Err(foreign_buffer(&label));
    };
    let all: Vec<&wgpu::Buffer> = buffers.iter().collect();
    let before = read_buffers(gpu, &all, &label)?;
    let mut encoder = w
        .device
        .create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some(&label),
        });
    {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(&label),
            timestamp_writes: None,
        });
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, bind_group, &[]);
        let [x, y, z] = d.workgroups;
        pass.dispatch_workgroups(x, y, z);
    }
    let submission = gpu.submit_buffers(&label, vec![encoder.finish()])?;
    gpu.wait(submission)?;
    let written: Vec<usize> = (0..access.len())
        .filter(|&i| access[i] == Access::ReadWrite)
        .collect();
    let outputs: Vec<&wgpu::Buffer> = written.iter().map(|&i| &buffers[i]).collect();
    let after = read_buffers(gpu, &outputs, &label)?;

    let hosts: Vec<Arc<HostBuffer>> = before
        .iter()
        .zip(buffers)
        .map(|(bytes, b)| Arc::new(HostBuffer::from_bytes(bytes, b.size())))
        .collect();
    let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let call = HostCall::new(&label, &hosts, access, d.workgroups, kernel.constants());
        (kernel.host_fn())(&call);
    }));
    let mut row = TwinRow {
        kernel: kernel.label().to_string(),
        dispatch: label.clone(),
        workgroups: d.workgroups,
        calls: 1,
        elements: 0,
        max_error: 0.0,
        exact_mismatches: 0,
        failure: None,
    };
    match ran {
        Err(panic) => {
            let message = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "panicked".into());
            row.failure = Some(format!("the host twin panicked: {message}"));
        }
        Ok(()) => {
            // Errors are measured against the larger of the output's and the
            // inputs' magnitudes: a sum that cancels (a bias gradient after
            // BatchNorm is ~0) keeps the rounding of its terms, not of itself.
            let inputs = (0..access.len())
                .filter(|&i| access[i] == Access::Read)
                .map(|i| magnitude(&before[i]))
                .fold(0.0, f64::max);
            for (&i, gpu_bytes) in written.iter().zip(&after) {
                let host_bytes = hosts[i].read_bytes(0, hosts[i].size());
                let scale = magnitude(&host_bytes).max(inputs);
                let d = compare_words(gpu_bytes, &host_bytes, scale);
                row.elements += d.elements;
                row.max_error = row.max_error.max(d.max_error);
                row.exact_mismatches += d.exact_mismatches;
            }
        }
    }
    gpu.with_twin_check(|c| c.add(row));
    Ok(())
}

impl fmt::Display for TwinRow {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [x, y, z] = self.workgroups;
        write!(
            f,
            "| {} | {} | {x}×{y}×{z} | {} | {} | {:.2e} | {} |",
            self.kernel,
            self.dispatch,
            self.calls,
            self.elements,
            self.max_error,
            self.exact_mismatches
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bytes(v: &[u32]) -> Vec<u8> {
        bytemuck::cast_slice(v).to_vec()
    }

    #[test]
    fn floats_compare_by_scale_and_integers_exactly() {
        let f = |x: f32| x.to_bits();
        let same = compare_words(
            &bytes(&[f(1.0), 7, f(f32::NAN)]),
            &bytes(&[f(1.0), 7, f(f32::NAN)]),
            1.0,
        );
        assert_eq!(
            same,
            Difference {
                elements: 3,
                max_error: 0.0,
                exact_mismatches: 0
            }
        );
        // 2.0 vs 2.002 at a scale of 4: 5e-4 of it; the scale skips integers.
        let host = bytes(&[f(2.0), f(4.0), 9]);
        assert_eq!(magnitude(&host), 4.0);
        let near = compare_words(&bytes(&[f(2.002), f(4.0), 9]), &host, magnitude(&host));
        assert!(
            (near.max_error - 5e-4).abs() < 1e-6 && near.exact_mismatches == 0,
            "{near:?}"
        );
        // Indices 3 vs 5, a value vs NaN: exact mismatches, whatever the scale.
        let ints = compare_words(
            &bytes(&[3, f(1.0), f(9.0)]),
            &bytes(&[5, f(f32::NAN), f(9.0)]),
            9.0,
        );
        assert_eq!(ints.exact_mismatches, 2, "{ints:?}");
        assert!(!TwinRow {
            kernel: "k".into(),
            dispatch: "d".into(),
            workgroups: [1, 1, 1],
            calls: 1,
            elements: 3,
            max_error: 2e-3,
            exact_mismatches: 0,
            failure: None,
        }
        .passes(DEFAULT_TOLERANCE));
    }
}
