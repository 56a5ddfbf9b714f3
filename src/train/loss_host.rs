//! `train_loss_prepare` and `train_loss_grad` on the host device: the WGSL's
//! f32 math in its order (64 lanes per example, the same tree at the end),
//! rayon over the examples.

use rayon::prelude::*;

use super::LossParams;
use crate::gpu::HostCall;
use crate::robot::MAX_DOF;
use crate::scene::host_sdf::{sdf_grad, HostPrimitive, FAR};

const THREADS: usize = 64;
/// Point match, collision, MAX_DOF joint gradients (as the WGSL's SLOTS).
const SLOTS: usize = 2 + MAX_DOF;
/// Below this much work (examples · points · (prims + 7)) one thread does it all.
const PAR_MIN: usize = 1 << 14;

type V3 = [f32; 3];

fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn xyz(v: &[f32]) -> V3 {
    [v[0], v[1], v[2]]
}

fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// WGSL `sign`: 0 at 0.
fn sign(v: f32) -> f32 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}

pub(super) fn train_loss_prepare(call: &HostCall<'_>) {
    let p: LossParams = call.params(5);
    let (q, delta, sup) = (
        call.input::<f32>(0),
        call.input::<f32>(1),
        call.input::<f32>(2),
    );
    let vars_pred = call.output::<f32>(3);
    let vars_expert = call.output::<f32>(4);
    let batch = (p.batch as usize).min(call.workgroups()[0] as usize * 64);
    let (nv, n) = (p.n_vars as usize, p.dof as usize);
    for b in 0..batch {
        for j in 0..n {
            let half_range = (p.hi[j] - p.lo[j]) / 2.0;
            let s = (q[b * n + j] + delta[b * n + j]).clamp(-1.0, 1.0);
            vars_pred[b * nv + j] = (s + 1.0) * half_range + p.lo[j];
            let t = sup[b * n + j].clamp(-1.0, 1.0);
            vars_expert[b * nv + j] = (t + 1.0) * half_range + p.lo[j];
        }
    }
}

/// The bindings `train_loss_grad` reads.
struct Inputs<'a> {
    p: LossParams,
    frames_pred: &'a [[f32; 4]],
    frames_expert: &'a [[f32; 4]],
    points: &'a [[f32; 4]],
    info: &'a [[u32; 4]],
    prims: &'a [HostPrimitive],
    q: &'a [f32],
    delta: &'a [f32],
}

/// Frame rows (3 × vec4) of frame f of example b.
fn frame<'a>(frames: &'a [[f32; 4]], p: &LossParams, b: usize, f: usize) -> &'a [[f32; 4]] {
    let k = (b * p.n_frames as usize + f) * 3;
    &frames[k..k + 3]
}

fn place(r: &[[f32; 4]], x: V3) -> V3 {
    std::array::from_fn(|k| dot(xyz(&r[k]), x) + r[k][3])
}

/// Example b: its workgroup's 2 + dof sums, then its terms and gradient row.
fn example(inp: &Inputs<'_>, b: usize, terms: &mut [f32], grad: &mut [f32]) {
    let p = &inp.p;
    let mp = p.max_prims as usize;
    let mut red = [[0.0f32; SLOTS]; THREADS];
    for i in 0..p.n_points as usize {
        let acc = &mut red[i % THREADS];
        let [f, mask, _, _] = inp.info[i];
        let x = xyz(&inp.points[i]);
        let x_hat = place(frame(inp.frames_pred, p, b, f as usize), x);
        let xe = place(frame(inp.frames_expert, p, b, f as usize), x);
        let d = [x_hat[0] - xe[0], x_hat[1] - xe[1], x_hat[2] - xe[2]];
        acc[0] = acc[0] + dot(d, d) + d[0].abs() + d[1].abs() + d[2].abs();
        let mut g: V3 = std::array::from_fn(|k| p.w_pm * (2.0 * d[k] + sign(d[k])));
        let (mut best, mut normal) = (FAR, [0.0f32; 3]);
        for prim in &inp.prims[b * mp..(b + 1) * mp] {
            if prim.info[0] != 0 {
                let (n, s) = sdf_grad(prim, x_hat);
                if s < best {
                    best = s;
                    normal = n;
                }
            }
        }
        if best < FAR && p.margin - best > 0.0 {
            acc[1] += p.margin - best;
            g = std::array::from_fn(|k| g[k] - p.w_col * normal[k]);
        }
        for j in 0..p.dof as usize {
            if mask & (1 << j) == 0 {
                continue;
            }
            let c = frame(inp.frames_pred, p, b, p.children[j] as usize);
            let a = p.axes[j];
            let axis = [
                dot(xyz(&c[0]), xyz(&a)),
                dot(xyz(&c[1]), xyz(&a)),
                dot(xyz(&c[2]), xyz(&a)),
            ];
            let rel = [x_hat[0] - c[0][3], x_hat[1] - c[1][3], x_hat[2] - c[2][3]];
            acc[2 + j] += a[3] * dot(g, cross(axis, rel));
        }
    }
    let mut stride = THREADS / 2;
    while stride > 0 {
        let (lo, hi) = red.split_at_mut(stride);
        for (a, b) in lo.iter_mut().zip(&hi[..stride]) {
            for (a, &b) in a.iter_mut().zip(b) {
                *a += b;
            }
        }
        stride /= 2;
    }
    let r = &red[0];
    terms[0] = r[0];
    terms[1] = r[1];
    let n = p.dof as usize;
    for j in 0..n {
        let s = inp.q[b * n + j] + inp.delta[b * n + j];
        let inside = (-1.0..=1.0).contains(&s) || p.straight_through != 0;
        grad[j] = if inside {
            r[2 + j] * (p.hi[j] - p.lo[j]) / 2.0
        } else {
            0.0
        };
    }
}

pub(super) fn train_loss_grad(call: &HostCall<'_>) {
    let p: LossParams = call.params(9);
    let inp = Inputs {
        p,
        frames_pred: call.input(0),
        frames_expert: call.input(1),
        points: call.input(2),
        info: call.input(3),
        prims: call.input(4),
        q: call.input(5),
        delta: call.input(6),
    };
    let batch = (p.batch as usize).min(call.workgroups()[0] as usize);
    let terms = &mut call.output::<f32>(7)[..batch * 2];
    let n = p.dof as usize;
    let grad = &mut call.output::<f32>(8)[..batch * n];
    let work = batch * p.n_points as usize * (p.max_prims as usize + 7);
    if work >= PAR_MIN && batch > 1 {
        terms
            .par_chunks_mut(2)
            .zip(grad.par_chunks_mut(n))
            .enumerate()
            .for_each(|(b, (t, g))| example(&inp, b, t, g));
    } else {
        for (b, (t, g)) in terms.chunks_mut(2).zip(grad.chunks_mut(n)).enumerate() {
            example(&inp, b, t, g);
        }
    }
}
