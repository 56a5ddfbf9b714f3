//! The ROPE correction kernels on the host device: `hinge_grad` (loss and
//! gradient per configuration, `shaders/hinge_grad.wgsl` over
//! `sdf_common.wgsl`) and `hinge_update` (`shaders/hinge_update.wgsl`), in f32
//! with the WGSL's formulas, one configuration per unit of work.

use rayon::prelude::*;

use super::{HingeParams, UpdateParams};
use crate::gpu::HostCall;
use crate::robot::MAX_DOF;
use crate::scene::host_sdf::{dot3, sdf_grad, HostPrimitive as Prim, FAR};

/// Configurations covered by a 1-D grid of 64-wide groups, within `batch`.
fn covered(call: &HostCall<'_>, batch: u32) -> usize {
    (call.workgroups()[0] as usize * 64).min(batch as usize)
}

/// hinge_grad: out[b] = (loss, ∂loss/∂q[0..dof]) for each configuration b.
pub(super) fn hinge_grad(call: &HostCall<'_>) {
    let p: HingeParams = call.params(5);
    let frames = call.input::<[f32; 4]>(0);
    let spheres = call.input::<[f32; 4]>(1);
    let info = call.input::<[u32; 4]>(2);
    let prims = call.input::<Prim>(3);
    let out = call.output::<f32>(4);
    let batch = covered(call, p.batch);
    if batch == 0 {
        return;
    }
    let (ns, nf, mp) = (
        p.n_spheres as usize,
        p.n_frames as usize,
        p.max_prims as usize,
    );
    let spheres = &spheres[..ns];
    let dof = p.dof as usize;
    let info = &info[..ns];
    let one = |b: usize, row: &mut [f32]| {
        let frame = |f: usize, r: usize| &frames[(b * nf + f) * 3 + r];
        let scene = &prims[b * mp..(b + 1) * mp];
        let mut loss = 0.0f32;
        let mut grad = [0.0f32; MAX_DOF];
        let grad = &mut grad[..dof];
        for (s, inf) in spheres.iter().zip(info) {
            let (f, mask) = (inf[0] as usize, inf[1]);
            let sc = [s[0], s[1], s[2]];
            let (r0, r1, r2) = (frame(f, 0), frame(f, 1), frame(f, 2));
            let c = [
                dot3(r0, sc) + r0[3],
                dot3(r1, sc) + r1[3],
                dot3(r2, sc) + r2[3],
            ];
            let mut best = FAR;
            let mut normal = [0.0f32; 3];
            for q in scene {
                if q.info[0] != 0 {
                    let (g, d) = sdf_grad(q, c);
                    if d < best {
                        best = d;
                        normal = g;
                    }
                }
            }
            if best >= FAR {
                continue;
            }
            let violation = p.margin - (best - s[3]);
            if violation <= 0.0 {
                continue;
            }
            loss += violation;
            for (j, gj) in grad.iter_mut().enumerate() {
                if mask & (1 << j) == 0 {
                    continue;
                }
                let child = p.children[j] as usize;
                let (q0, q1, q2) = (frame(child, 0), frame(child, 1), frame(child, 2));
                let k = &p.axes[j];
                let kx = [k[0], k[1], k[2]];
                let axis = [dot3(q0, kx), dot3(q1, kx), dot3(q2, kx)];
                let r = [c[0] - q0[3], c[1] - q1[3], c[2] - q2[3]];
                let cr = [
                    axis[1] * r[2] - axis[2] * r[1],
                    axis[2] * r[0] - axis[0] * r[2],
                    axis[0] * r[1] - axis[1] * r[0],
                ];
                let dp = [k[3] * cr[0], k[3] * cr[1], k[3] * cr[2]];
                *gj -= normal[0] * dp[0] + normal[1] * dp[1] + normal[2] * dp[2];
            }
        }
        row[0] = loss;
        row[1..].copy_from_slice(grad);
    };
    let w = 1 + dof;
    let out = &mut out[..batch * w];
    // ~60 flops per sphere–primitive pair; threads pay from a few thousand pairs.
    if batch * ns * mp < 2048 {
        out.chunks_mut(w)
            .enumerate()
            .for_each(|(b, row)| one(b, row));
    } else {
        out.par_chunks_mut(w)
            .enumerate()
            .for_each(|(b, row)| one(b, row));
    }
}

/// hinge_update: one optimiser step per configuration, clamped, written to
/// s and to the FK variables. Tiny (dof joints × B): serial.
pub(super) fn hinge_update(call: &HostCall<'_>) {
    let p: UpdateParams = call.params(4);
    let g_all = call.input::<f32>(0);
    let s = call.output::<f32>(1);
    let state = call.output::<f32>(2);
    let vars = call.output::<f32>(3);
    let batch = covered(call, p.batch);
    let (nv, dof) = (p.n_vars as usize, p.dof as usize);
    let (sw, w) = (super::state_width(dof), 1 + dof);
    for b in 0..batch {
        let st = &mut state[b * sw..(b + 1) * sw];
        let t = st[dof] + 1.0;
        if p.mode == 1 {
            st[dof] = t;
        }
        // Only the Adam branch uses them; pow as the WGSL's, per configuration.
        let (c1, c2) = if p.mode != 0 {
            (1.0 - p.beta1.powf(t), 1.0 - p.beta2.powf(t))
        } else {
            (1.0, 1.0)
        };
        for j in 0..dof {
            let g = g_all[b * w + 1 + j];
            let mut x = s[b * dof + j];
            if p.mode == 0 {
                x -= p.lr * g / (g.abs() + p.eps);
            } else {
                let m = p.beta1 * st[j] + (1.0 - p.beta1) * g;
                let v = p.beta2 * st[dof + 1 + j] + (1.0 - p.beta2) * g * g;
                st[j] = m;
                st[dof + 1 + j] = v;
                let m_hat = m / c1;
                let v_hat = v / c2;
                x = x * (1.0 - p.lr * p.weight_decay) - p.lr * m_hat / (v_hat.sqrt() + p.eps);
            }
            // WGSL clamp(x, lo, hi) = min(max(x, lo), hi) (no panic when lo > hi).
            x = x.max(p.lo[j]).min(p.hi[j]);
            s[b * dof + j] = x;
            vars[b * nv + j] = x;
        }
    }
}
