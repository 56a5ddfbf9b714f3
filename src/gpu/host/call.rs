//! `HostCall`: what a host kernel sees of one dispatch — its bound buffers as
//! typed slices, its uniform parameters, its grid.

use std::cell::Cell;
use std::marker::PhantomData;
use std::sync::Arc;

use bytemuck::Pod;

use crate::gpu::host::HostBuffer;
use crate::gpu::Access;

/// One dispatch on the host. Bindings are numbered as in the WGSL.
///
/// `input` gives a shared slice, `output` an exclusive one; each read-write
/// binding may be taken once per call (taking it twice panics: a bug in the
/// host kernel, not bad input). Binding checked that no read-write buffer is
/// bound twice, so inputs and outputs never alias.
pub struct HostCall<'a> {
    pub(crate) label: &'a str,
    pub(crate) buffers: &'a [Arc<HostBuffer>],
    pub(crate) access: &'a [Access],
    pub(crate) workgroups: [u32; 3],
    pub(crate) constants: &'a [(&'static str, f64)],
    taken: Cell<u64>,
}

impl<'a> HostCall<'a> {
    pub(crate) fn new(
        label: &'a str,
        buffers: &'a [Arc<HostBuffer>],
        access: &'a [Access],
        workgroups: [u32; 3],
        constants: &'a [(&'static str, f64)],
    ) -> Self {
        HostCall {
            label,
            buffers,
            access,
            workgroups,
            constants,
            taken: Cell::new(0),
        }
    }

    /// The dispatch's label (for messages).
    pub fn label(&self) -> &str {
        self.label
    }

    /// The grid the dispatch was bound with.
    pub fn workgroups(&self) -> [u32; 3] {
        self.workgroups
    }

    /// A pipeline-overridable constant's value, if the kernel set one.
    pub fn constant(&self, name: &str) -> Option<f64> {
        self.constants
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, v)| *v)
    }

    fn buffer(&self, binding: usize) -> &'a HostBuffer {
        match self.buffers.get(binding) {
            Some(b) => b,
            None => panic!(
                "host kernel {} asked for binding {binding} of {}",
                self.label,
                self.buffers.len()
            ),
        }
    }

    /// The uniform (or any binding) read as one `P` from its first bytes.
    pub fn params<P: Pod>(&self, binding: usize) -> P {
        let b = self.buffer(binding);
        let size = std::mem::size_of::<P>();
        // A binding shorter than P (never the case for a uniform made from P)
        // reads as zeros past its end.
        let n = size.min(b.size() as usize);
        let mut out = P::zeroed();
        // SAFETY: n bytes are in bounds of both; no output of this call aliases b.
        unsafe {
            std::ptr::copy_nonoverlapping(
                b.base(),
                bytemuck::bytes_of_mut(&mut out).as_mut_ptr(),
                n,
            )
        };
        out
    }

    /// A read-only binding as a slice of `T` (its whole padded length).
    pub fn input<T: Pod>(&self, binding: usize) -> &'a [T] {
        let b = self.buffer(binding);
        check_element::<T>(self.label, b);
        // SAFETY: words are 4-byte aligned and T's alignment is at most 4
        // (checked); no output of this call aliases this buffer (checked when binding).
        unsafe {
            std::slice::from_raw_parts(
                b.base() as *const T,
                b.size() as usize / std::mem::size_of::<T>(),
            )
        }
    }

    /// A read-write binding as an exclusive slice of `T`.
    #[allow(clippy::mut_from_ref)]
    pub fn output<T: Pod>(&self, binding: usize) -> &'a mut [T] {
        let view = self.shared::<T>(binding);
        // SAFETY: taken once per call (checked in `shared`), not aliased.
        unsafe { std::slice::from_raw_parts_mut(view.ptr, view.len) }
    }

    /// A read-write binding for writes scattered across threads: each index
    /// must be written by one thread only (as a GPU kernel's invocations).
    pub fn shared<T: Pod>(&self, binding: usize) -> SharedOut<'a, T> {
        if self.access.get(binding) != Some(&Access::ReadWrite) {
            panic!(
                "host kernel {} writes binding {binding}, which is not read_write",
                self.label
            );
        }
        let bit = 1u64 << binding;
        if self.taken.get() & bit != 0 {
            panic!("host kernel {} took binding {binding} twice", self.label);
        }
        self.taken.set(self.taken.get() | bit);
        let b = self.buffer(binding);
        check_element::<T>(self.label, b);
        SharedOut {
            ptr: b.base() as *mut T,
            len: b.size() as usize / std::mem::size_of::<T>(),
            _life: PhantomData,
        }
    }
}

fn check_element<T>(label: &str, b: &HostBuffer) {
    let size = std::mem::size_of::<T>();
    if std::mem::align_of::<T>() > 4 || size == 0 || !(b.size() as usize).is_multiple_of(size) {
        panic!(
            "host kernel {label}: element of {size} bytes (align {}) does not tile a buffer of {} bytes",
            std::mem::align_of::<T>(),
            b.size()
        );
    }
}

/// A raw view of an output for parallel scattered writes.
#[derive(Clone, Copy)]
pub struct SharedOut<'a, T> {
    ptr: *mut T,
    len: usize,
    _life: PhantomData<&'a mut [T]>,
}

// SAFETY: users promise disjoint indices per thread (see `shared`).
unsafe impl<T: Send> Send for SharedOut<'_, T> {}
unsafe impl<T: Send> Sync for SharedOut<'_, T> {}

impl<'a, T: Copy> SharedOut<'a, T> {
    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The first element's address, for kernels that hand rows to a library (sgemm).
    pub fn as_mut_ptr(&self) -> *mut T {
        self.ptr
    }

    /// Reads element `i`.
    ///
    /// # Safety
    /// No other thread writes `i` meanwhile.
    pub unsafe fn get(&self, i: usize) -> T {
        assert!(i < self.len, "host kernel read past its output");
        *self.ptr.add(i)
    }

    /// Writes element `i`.
    ///
    /// # Safety
    /// No other thread reads or writes `i` meanwhile.
    pub unsafe fn set(&self, i: usize, v: T) {
        assert!(i < self.len, "host kernel wrote past its output");
        *self.ptr.add(i) = v;
    }

    /// The elements `start..start + len` as an exclusive slice.
    ///
    /// # Safety
    /// No other thread touches that range while the slice lives.
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn slice(&self, start: usize, len: usize) -> &'a mut [T] {
        assert!(start + len <= self.len, "host kernel slice past its output");
        std::slice::from_raw_parts_mut(self.ptr.add(start), len)
    }
}
