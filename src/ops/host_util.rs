//! Small helpers shared by the backward kernels' host versions: split sums
//! that vectorise, and column sums over many rows in fixed chunks (the
//! partials summed in chunk order, so results do not depend on the threads).

use std::cell::RefCell;

use rayon::prelude::*;

pub(super) use crate::gpu::host::lanes::{sum, sum_sq_dev};

/// Below this many elements a pass runs on the calling thread.
pub(super) const PAR_MIN: usize = 1 << 15;

thread_local! {
    /// The chunks' partial sums, grown once per thread, reused.
    static PARTIALS: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// Rows per chunk for column sums over `rows` rows of `width` values: at
/// least ~PAR_MIN values a chunk, at most 64 chunks. Returns (rows per chunk, chunks).
pub(super) fn chunking(rows: usize, width: usize) -> (usize, usize) {
    let per = PAR_MIN.div_ceil(width.max(1)).max(rows.div_ceil(64)).max(1);
    (per, rows.div_ceil(per).max(1))
}

/// Runs `part(k, partial)` for chunks k in 0..chunks (in parallel when more
/// than one), each into a zeroed partial of `len` values, then hands the
/// partials' sum (in chunk order) to `done`.
pub(super) fn chunk_sums<P, D>(chunks: usize, len: usize, part: P, done: D)
where
    P: Fn(usize, &mut [f32]) + Sync,
    D: FnOnce(&[f32]),
{
    if chunks == 0 || len == 0 {
        return;
    }
    let run = |buf: &mut Vec<f32>| {
        buf.clear();
        buf.resize(chunks * len, 0.0);
        if chunks == 1 {
            part(0, &mut buf[..]);
        } else {
            buf.par_chunks_mut(len)
                .enumerate()
                .for_each(|(k, p)| part(k, p));
        }
        let (total, rest) = buf.split_at_mut(len);
        for p in rest.chunks_exact(len) {
            for (a, b) in total.iter_mut().zip(p) {
                *a += b;
            }
        }
        done(total);
    };
    PARTIALS.with(|cell| match cell.try_borrow_mut() {
        Ok(mut buf) => run(&mut buf),
        // Re-entered from a job this thread stole meanwhile: a buffer of its own.
        Err(_) => run(&mut Vec::new()),
    })
}
