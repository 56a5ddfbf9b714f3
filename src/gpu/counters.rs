//! Counts of GPU work (dispatches, passes, submits, uploads, readbacks) made by
//! the current thread, so a test or benchmark can check that a recorded step
//! stays within its budget: `let (out, used) = counters::count(|| step());`.
//!
//! Thread-local so that parallel tests sharing one device do not see each
//! other's work; the work of one step is recorded on one thread.

use std::cell::Cell;
use std::fmt;
use std::ops::Sub;

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    /// Compute dispatches recorded.
    pub dispatches: u64,
    /// Compute passes opened.
    pub passes: u64,
    /// Queue submits.
    pub submits: u64,
    /// Host → GPU writes (`write_buffer`, buffers created with contents).
    pub uploads: u64,
    /// GPU → host readbacks (map + copy out).
    pub readbacks: u64,
    /// Bytes of tensors created (a workspace's GPU memory when counted around
    /// its construction; buffers freed meanwhile are not subtracted).
    pub bytes_allocated: u64,
    /// Floating-point operations of the matrix products recorded (GEMMs,
    /// 2·M·N·K·batch each, and attention's QKᵀ and PV):
    /// with a step's time, the GFLOP/s the step achieves in its GEMMs' terms.
    pub gemm_flops: u64,
    /// Buffer-to-buffer copies recorded, and their bytes (what a workspace
    /// whose stages read each other in place would not move).
    pub copies: u64,
    pub bytes_copied: u64,
}

impl Sub for Counts {
    type Output = Counts;
    fn sub(self, o: Counts) -> Counts {
        Counts {
            dispatches: self.dispatches - o.dispatches,
            passes: self.passes - o.passes,
            submits: self.submits - o.submits,
            uploads: self.uploads - o.uploads,
            readbacks: self.readbacks - o.readbacks,
            bytes_allocated: self.bytes_allocated - o.bytes_allocated,
            gemm_flops: self.gemm_flops - o.gemm_flops,
            copies: self.copies - o.copies,
            bytes_copied: self.bytes_copied - o.bytes_copied,
        }
    }
}

impl fmt::Display for Counts {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} dispatches in {} passes, {} submits, {} uploads, {} readbacks",
            self.dispatches, self.passes, self.submits, self.uploads, self.readbacks
        )
    }
}

thread_local! {
    static COUNTS: Cell<Counts> = Cell::new(Counts::default());
    static TRACE: std::cell::RefCell<Option<Vec<DispatchCost>>> = const { std::cell::RefCell::new(None) };
}

/// What one recorded dispatch costs, for the cost model (`bench estimate`).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct DispatchCost {
    pub label: String,
    pub flops: u64,
    /// Storage bytes bound (an upper bound of its memory traffic).
    pub bytes: u64,
    /// Dependent barrier-separated iterations inside a workgroup.
    pub serial: u32,
    pub workgroups: u64,
}

pub(crate) fn trace_dispatch(d: &crate::gpu::Dispatch) {
    TRACE.with(|t| {
        if let Some(v) = t.borrow_mut().as_mut() {
            let [x, y, z] = d.workgroups();
            v.push(DispatchCost {
                label: d.label().to_string(),
                flops: d.flops(),
                bytes: d.bytes(),
                serial: d.serial(),
                workgroups: x as u64 * y as u64 * z as u64,
            });
        }
    });
}

/// Runs `f` and returns every dispatch it recorded on this thread, in order.
pub fn trace<T>(f: impl FnOnce() -> T) -> (T, Vec<DispatchCost>) {
    let outer = TRACE.with(|t| t.borrow_mut().replace(Vec::new()));
    let out = f();
    let traced = TRACE
        .with(|t| std::mem::replace(&mut *t.borrow_mut(), outer))
        .unwrap_or_default();
    (out, traced)
}

fn bump(f: impl FnOnce(&mut Counts)) {
    COUNTS.with(|c| {
        let mut v = c.get();
        f(&mut v);
        c.set(v);
    });
}

pub(crate) fn add_dispatch(flops: u64) {
    bump(|c| {
        c.dispatches += 1;
        c.gemm_flops += flops;
    });
}
pub(crate) fn add_pass() {
    bump(|c| c.passes += 1);
}
pub(crate) fn add_submit() {
    bump(|c| c.submits += 1);
}
pub(crate) fn add_upload() {
    bump(|c| c.uploads += 1);
}
pub(crate) fn add_readback() {
    bump(|c| c.readbacks += 1);
}
pub(crate) fn add_copy(bytes: u64) {
    bump(|c| {
        c.copies += 1;
        c.bytes_copied += bytes;
    });
}
pub(crate) fn add_allocation(bytes: u64) {
    bump(|c| c.bytes_allocated += bytes);
}

/// The totals so far on this thread.
pub fn snapshot() -> Counts {
    COUNTS.with(|c| c.get())
}

/// Runs `f` and returns what it used.
pub fn count<T>(f: impl FnOnce() -> T) -> (T, Counts) {
    let before = snapshot();
    let out = f();
    (out, snapshot() - before)
}
