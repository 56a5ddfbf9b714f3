//! The host device: the same tensors, kernels and recorded steps as the wgpu
//! device, run natively on the CPU.
//!
//! A tensor is a [`HostBuffer`] (4-byte words, padded like a GPU buffer); a
//! kernel is its WGSL plus a [`HostFn`] with the same bindings and parameter
//! struct; a dispatch runs the host function over the bound buffers; copies
//! are memcpy. A [`crate::gpu::Recorder`] on the host keeps its commands and
//! runs them in order at submit, as a GPU queue would, so writes made with
//! `Gpu::write` between recording and submitting are seen exactly as on wgpu.
//! Host functions run in parallel inside themselves (rayon over workgroups,
//! rows or examples), never across dispatches.

mod call;
pub mod lanes;
mod ops;

pub use call::{HostCall, SharedOut};
pub(crate) use ops::{run_ops, HostOp};

/// What a kernel runs on the host: one call per dispatch, over all its workgroups.
pub type HostFn = fn(&HostCall<'_>);

/// Host memory standing in for a GPU buffer: zeroed 4-byte words.
///
/// Interior mutability without locks, as a GPU buffer has: a dispatch writes
/// its read-write bindings while others only read, and the binding step
/// refuses a read-write buffer bound twice (see [`HostCall`]).
pub struct HostBuffer {
    /// The words, owned (from `Box<[u32]>`, freed in `Drop`); written through
    /// shared references, hence a raw pointer rather than the box itself.
    ptr: *mut u32,
    words: usize,
}

impl Drop for HostBuffer {
    fn drop(&mut self) {
        // SAFETY: `ptr`/`words` came from `Box::into_raw` of a `[u32]` of that length.
        unsafe {
            drop(Box::from_raw(std::ptr::slice_from_raw_parts_mut(
                self.ptr, self.words,
            )))
        }
    }
}

// SAFETY: access goes through `HostCall` (one writer per buffer per dispatch,
// checked when binding) and through the recorder, which runs one command at a
// time; that is the discipline a GPU queue imposes on its buffers too.
unsafe impl Sync for HostBuffer {}
unsafe impl Send for HostBuffer {}

impl HostBuffer {
    /// A zeroed buffer of at least `bytes` bytes (whole words).
    pub fn zeroed(bytes: u64) -> Self {
        let words = (bytes as usize).div_ceil(4);
        let boxed: Box<[u32]> = vec![0u32; words].into_boxed_slice();
        HostBuffer {
            ptr: Box::into_raw(boxed) as *mut u32,
            words,
        }
    }

    /// A buffer holding `bytes`, zero-padded to `size` bytes.
    pub fn from_bytes(bytes: &[u8], size: u64) -> Self {
        let b = HostBuffer::zeroed(size.max(bytes.len() as u64));
        b.write_bytes(0, bytes);
        b
    }

    pub fn size(&self) -> u64 {
        (self.words * 4) as u64
    }

    fn base(&self) -> *mut u8 {
        self.ptr as *mut u8
    }

    /// Copies `data` in at byte `offset` (clamped to the buffer).
    pub(crate) fn write_bytes(&self, offset: u64, data: &[u8]) {
        let size = self.size() as usize;
        let start = (offset as usize).min(size);
        let n = data.len().min(size - start);
        // SAFETY: in bounds; no kernel runs while the host writes (one command at a time).
        unsafe { std::ptr::copy_nonoverlapping(data.as_ptr(), self.base().add(start), n) }
    }

    /// Copies `len` bytes out from byte `offset` (clamped to the buffer).
    pub(crate) fn read_bytes(&self, offset: u64, len: u64) -> Vec<u8> {
        let size = self.size() as usize;
        let start = (offset as usize).min(size);
        let n = (len as usize).min(size - start);
        let mut out = vec![0u8; n];
        // SAFETY: in bounds, see write_bytes.
        unsafe { std::ptr::copy_nonoverlapping(self.base().add(start), out.as_mut_ptr(), n) }
        out
    }

    /// Copies `bytes` from `src` at `src_offset` to `dst` at `dst_offset`.
    pub(crate) fn copy(
        src: &HostBuffer,
        src_offset: u64,
        dst: &HostBuffer,
        dst_offset: u64,
        bytes: u64,
    ) {
        let n = (bytes as usize)
            .min(src.size().saturating_sub(src_offset) as usize)
            .min(dst.size().saturating_sub(dst_offset) as usize);
        if n == 0 {
            return;
        }
        // SAFETY: both ranges are in bounds; `copy` (memmove) allows src == dst.
        unsafe {
            std::ptr::copy(
                src.base().add(src_offset as usize),
                dst.base().add(dst_offset as usize),
                n,
            )
        }
    }

    /// Zeroes `bytes` bytes from `offset` (clamped).
    pub(crate) fn clear(&self, offset: u64, bytes: u64) {
        let size = self.size() as usize;
        let start = (offset as usize).min(size);
        let n = (bytes as usize).min(size - start);
        // SAFETY: in bounds.
        unsafe { std::ptr::write_bytes(self.base().add(start), 0, n) }
    }
}

/// The host's worker threads (rayon's pool: `RAYON_NUM_THREADS` or `--threads`).
pub fn threads() -> usize {
    rayon::current_num_threads()
}

/// The fallback arm of a kernel family's per-entry match (`host_for(entry)`):
/// every static entry has its own host function, so this is unreachable; it
/// panics naming the kernel rather than computing nothing. Also the host of a
/// test-only kernel that must never run on the host (bad WGSL).
pub fn no_host_kernel(call: &HostCall<'_>) {
    panic!("kernel {} has no host implementation", call.label());
}
