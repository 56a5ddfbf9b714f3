//! The sampling kernels on the host device: `fps` and `ball_query` over the
//! same bindings and parameters as `shaders/fps.wgsl` and
//! `shaders/ball_query.wgsl`, with the indices of the CPU twins exactly.
//!
//! Both build spatial blocks over each level's sources (`super::kd`) and skip
//! the blocks that provably cannot change the answer; FPS runs one example
//! per task (its picks are sequential), ball query one task per 64 centres.

use std::cell::RefCell;

use rayon::prelude::*;

use super::kd::{self, BallScratch, FpsScratch, Tree};
use super::{BallParams, FpsParams, MAX_LEVELS};
use crate::gpu::HostCall;
use crate::model::ball_query::EMPTY;

/// Centres per ball-query task.
const CENTRES_PER_TASK: usize = 64;

thread_local! {
    static FPS: RefCell<(Tree, FpsScratch)> = RefCell::new(Default::default());
    /// Ball query: the trees of every (example, level), kept by the calling thread.
    static TREES: RefCell<Vec<Tree>> = const { RefCell::new(Vec::new()) };
    static BALL: RefCell<BallScratch> = RefCell::new(Default::default());
}

pub(super) fn fps(call: &HostCall<'_>) {
    let p: FpsParams = call.params(7);
    let pos = call.input::<[f32; 4]>(0);
    let work = call.shared::<[f32; 4]>(1);
    let idx = call.shared::<u32>(2);
    let starts = call.input::<u32>(3);
    let centres = [call.shared::<[f32; 4]>(4), call.shared(5), call.shared(6)];
    // One workgroup per example.
    let examples = call.workgroups()[0] as usize;
    let (n0, batch) = (p.n0 as usize, p.batch as usize);
    let levels = (p.levels as usize).min(MAX_LEVELS);
    let run = |b: usize| {
        FPS.with(|s| {
            let (tree, scratch) = &mut *s.borrow_mut();
            let mut prev: &[[f32; 4]] = &pos[b * n0..(b + 1) * n0];
            for l in 0..levels {
                let k = p.k[l] as usize;
                if k == 0 {
                    return;
                }
                let src = prev;
                let n = src.len();
                // SAFETY: example b's own blocks (centres b·k.., indices
                // idx_offset + b·k.., scratch b·n0..): no other task touches them.
                let (dst, out, wk) = unsafe {
                    (
                        centres[l].slice(b * k, k),
                        idx.slice(p.idx_offset[l] as usize + b * k, k),
                        work.slice(b * n0, n),
                    )
                };
                tree.build(src, kd::FPS_LEAF);
                kd::fps_level(
                    tree,
                    src,
                    p.init_dist,
                    p.skip_r2,
                    starts[l * batch + b],
                    k,
                    scratch,
                    |s, i| {
                        out[s] = i;
                        dst[s] = src[i as usize];
                    },
                    // The kernel's scratch as it leaves it: sources and running distances.
                    |i, d| {
                        let q = src[i];
                        wk[i] = [q[0], q[1], q[2], d];
                    },
                );
                prev = dst;
            }
        })
    };
    if examples > 1 {
        (0..examples).into_par_iter().for_each(run);
    } else {
        (0..examples).for_each(run);
    }
}

pub(super) fn ball_query(call: &HostCall<'_>) {
    let p: BallParams = call.params(6);
    let pos = call.input::<[f32; 4]>(0);
    let centres = [call.input::<[f32; 4]>(1), call.input(2), call.input(3)];
    let nbr = call.shared::<u32>(4);
    let count = call.shared::<u32>(5);
    let [gx, gy, _] = call.workgroups();
    let batch = p.batch.min(gy) as usize;
    let levels = (p.levels as usize).min(MAX_LEVELS);
    let (n0, slots) = (p.n0 as usize, p.max_neighbours as usize);
    // gid.x runs over the levels' centres back to back: level l answers the
    // first `live[l]` of its centres the grid reaches (all of them as bound).
    let mut live = [0usize; MAX_LEVELS];
    let mut before = 0;
    for (live, &k) in live.iter_mut().zip(&p.k).take(levels) {
        *live = (k as usize).min((gx as usize * 64).saturating_sub(before));
        before += k as usize;
    }
    let sources = |b: usize, l: usize| -> &[[f32; 4]] {
        if l == 0 {
            &pos[b * n0..(b + 1) * n0]
        } else {
            let n = p.k[l - 1] as usize;
            &centres[l - 1][b * n..(b + 1) * n]
        }
    };
    let tasks_of = |l: usize| live[l].div_ceil(CENTRES_PER_TASK);
    let per_example: usize = (0..levels).map(tasks_of).sum();
    let tasks = batch * per_example;
    if tasks == 0 {
        return;
    }
    TREES.with(|t| {
        let mut trees = t.borrow_mut();
        let units = batch * levels;
        if trees.len() < units {
            trees.resize_with(units, Tree::default);
        }
        let trees = &mut trees[..units];
        let build = |(u, tree): (usize, &mut Tree)| {
            let (b, l) = (u / levels, u % levels);
            if live[l] > 0 {
                tree.build(sources(b, l), kd::BALL_LEAF);
            }
        };
        if units > 1 {
            trees.par_iter_mut().enumerate().for_each(build);
        } else {
            trees.iter_mut().enumerate().for_each(build);
        }
        let trees: &[Tree] = trees;
        let run = |task: usize| {
            let b = task / per_example;
            let (mut l, mut chunk) = (0, task % per_example);
            while chunk >= tasks_of(l) {
                chunk -= tasks_of(l);
                l += 1;
            }
            let k = p.k[l] as usize;
            let i0 = chunk * CENTRES_PER_TASK;
            let i1 = (i0 + CENTRES_PER_TASK).min(live[l]);
            let first = b * k + i0;
            // SAFETY: centres i0..i1 of (b, l) own these lists and counts; the
            // levels' blocks are disjoint, so no other task writes them.
            let (lists, counts) = unsafe {
                (
                    nbr.slice(p.nbr_offset[l] as usize + first * slots, (i1 - i0) * slots),
                    count.slice(p.count_offset[l] as usize + first, i1 - i0),
                )
            };
            let (tree, r2) = (&trees[b * levels + l], p.r2[l]);
            BALL.with(|s| {
                let s = &mut *s.borrow_mut();
                for ((c, list), cnt) in centres[l][first..b * k + i1]
                    .iter()
                    .zip(lists.chunks_exact_mut(slots))
                    .zip(counts.iter_mut())
                {
                    *cnt = kd::ball(tree, [c[0], c[1], c[2]], r2, list, EMPTY, s);
                }
            });
        };
        if tasks > 1 {
            (0..tasks).into_par_iter().for_each(run);
        } else {
            run(0);
        }
    });
}
