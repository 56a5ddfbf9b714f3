//! The FK kernels on the host device: `fk_frames` and `place_points` with the
//! same bindings, parameters and f32 formulas (same composition order) as
//! `shaders/fk.wgsl` and `shaders/place_points.wgsl`, split over
//! configurations with rayon when the batch is big enough.

use rayon::prelude::*;

use super::{FkParams, GpuJoint, PlaceParams, POSE_FLOATS};
use crate::gpu::HostCall;

/// Three rows of [R | t], as the WGSL `Pose`.
type Pose = [[f32; 4]; 3];

/// Words per `Joint` of fk.wgsl.
const JOINT_WORDS: usize = std::mem::size_of::<GpuJoint>() / 4;

/// Configurations per rayon task (each is ~1k flops per joint chain).
const FK_CHUNK: usize = 16;
/// Points per rayon task in place_points (~20 flops each).
const PLACE_CHUNK: usize = 2048;

/// a · b as fk.wgsl's `compose`: row i = a_i0·b_0 + a_i1·b_1 + a_i2·b_2 + a_i3·(0,0,0,1),
/// summed left to right.
#[inline(always)]
fn compose(a: &Pose, b: &Pose) -> Pose {
    const T: [f32; 4] = [0.0, 0.0, 0.0, 1.0];
    let row = |r: &[f32; 4]| -> [f32; 4] {
        std::array::from_fn(|c| r[0] * b[0][c] + r[1] * b[1][c] + r[2] * b[2][c] + r[3] * T[c])
    };
    [row(&a[0]), row(&a[1]), row(&a[2])]
}

/// Rodrigues rotation about unit axis k by v, as fk.wgsl's `rotation`.
#[inline(always)]
fn rotation(k: [f32; 3], v: f32) -> Pose {
    let (s, c) = v.sin_cos();
    let u = 1.0 - c;
    let [x, y, z] = k;
    [
        [c + x * x * u, x * y * u - z * s, x * z * u + y * s, 0.0],
        [y * x * u + z * s, c + y * y * u, y * z * u - x * s, 0.0],
        [z * x * u - y * s, z * y * u + x * s, c + z * z * u, 0.0],
    ]
}

#[inline(always)]
fn translation(d: [f32; 3]) -> Pose {
    [
        [1.0, 0.0, 0.0, d[0]],
        [0.0, 1.0, 0.0, d[1]],
        [0.0, 0.0, 1.0, d[2]],
    ]
}

#[inline(always)]
fn load(s: &[f32], at: usize) -> Pose {
    std::array::from_fn(|r| std::array::from_fn(|c| s[at + 4 * r + c]))
}

#[inline(always)]
fn store(s: &mut [f32], at: usize, t: &Pose) {
    for r in 0..3 {
        s[at + 4 * r..at + 4 * r + 4].copy_from_slice(&t[r]);
    }
}

/// fk_frames: one configuration per invocation b < batch (grid x · 64 covers it).
pub(super) fn fk_frames(call: &HostCall<'_>) {
    let p: FkParams = call.params(4);
    let words = call.input::<u32>(0);
    let vars = call.input::<f32>(1);
    let roots = call.input::<f32>(2);
    let frames = call.output::<f32>(3);
    let batch = (p.batch as usize).min(call.workgroups()[0] as usize * 64);
    let nf = p.n_frames as usize;
    let n_vars = p.n_vars as usize;
    let (j0, j1) = (p.joint_begin as usize, p.joint_end as usize);
    if batch == 0 || nf == 0 {
        return;
    }
    let joints: &[GpuJoint] = bytemuck::cast_slice(&words[..j1.max(j0) * JOINT_WORDS]);
    let joints = &joints[j0..j1.max(j0)];
    let offset: Pose = p.root_offset;
    let per = nf * POSE_FLOATS;

    // One configuration's frames (`f`: its [n_frames, 12] slice). Frames
    // outside the subtree keep whatever the buffer holds, as on the GPU.
    let one = |b: usize, f: &mut [f32]| {
        let root = load(roots, b * POSE_FLOATS);
        store(
            f,
            p.root_frame as usize * POSE_FLOATS,
            &compose(&root, &offset),
        );
        let v_row = &vars[b * n_vars..];
        for joint in joints {
            let mut local: Pose = joint.origin;
            let [parent, child, kind, var] = joint.info;
            if kind != 0 {
                let v = joint.axis[3] * v_row[var as usize] + joint.extra[0];
                let k = [joint.axis[0], joint.axis[1], joint.axis[2]];
                local = if kind == 1 {
                    compose(&local, &rotation(k, v))
                } else {
                    compose(&local, &translation([k[0] * v, k[1] * v, k[2] * v]))
                };
            }
            let world = compose(&load(f, parent as usize * POSE_FLOATS), &local);
            store(f, child as usize * POSE_FLOATS, &world);
        }
    };
    let frames = &mut frames[..batch * per];
    if batch <= FK_CHUNK {
        for (b, f) in frames.chunks_mut(per).enumerate() {
            one(b, f);
        }
    } else {
        frames
            .par_chunks_mut(per * FK_CHUNK)
            .enumerate()
            .for_each(|(c, block)| {
                for (k, f) in block.chunks_mut(per).enumerate() {
                    one(c * FK_CHUNK + k, f);
                }
            });
    }
}

/// place_points: out[out_offset + b·out_stride + i] = frame(b, frame_of[i]) · local[i],
/// for i < n_points, b < batch (as far as the (⌈P/64⌉, B) grid reaches).
pub(super) fn place_points(call: &HostCall<'_>) {
    let q: PlaceParams = call.params(4);
    let local = call.input::<f32>(0);
    let frame_of = call.input::<u32>(1);
    let frames = call.input::<f32>(2);
    let out = call.shared::<f32>(3);
    let [gx, gy, _] = call.workgroups();
    let n = (q.n_points as usize).min(gx as usize * 64);
    let batch = (q.batch as usize).min(gy as usize);
    if n == 0 || batch == 0 {
        return;
    }
    let nf = q.n_frames as usize;
    let (off, stride) = (q.out_offset as usize, q.out_stride as usize);

    // Points i0..i0+len of configuration b.
    let span = |b: usize, i0: usize, len: usize| {
        // SAFETY: configuration b's points i0..i0+len land at off + b·stride + i,
        // disjoint across (b, chunk) since stride ≥ n_points when batch > 1
        // (checked when binding).
        let dst = unsafe { out.slice(4 * (off + b * stride + i0), 4 * len) };
        let fbase = b * nf;
        for (k, o) in dst.chunks_exact_mut(4).enumerate() {
            let i = i0 + k;
            let r = &frames[(fbase + frame_of[i] as usize) * POSE_FLOATS..][..POSE_FLOATS];
            let l = &local[4 * i..4 * i + 4];
            o[0] = r[0] * l[0] + r[1] * l[1] + r[2] * l[2] + r[3];
            o[1] = r[4] * l[0] + r[5] * l[1] + r[6] * l[2] + r[7];
            o[2] = r[8] * l[0] + r[9] * l[1] + r[10] * l[2] + r[11];
            o[3] = l[3];
        }
    };
    if batch * n <= PLACE_CHUNK {
        for b in 0..batch {
            span(b, 0, n);
        }
    } else if n >= PLACE_CHUNK {
        // Long point sets: split each configuration's points.
        let chunks = n.div_ceil(PLACE_CHUNK);
        (0..batch * chunks).into_par_iter().for_each(|t| {
            let (b, c) = (t / chunks, t % chunks);
            let i0 = c * PLACE_CHUNK;
            span(b, i0, PLACE_CHUNK.min(n - i0));
        });
    } else {
        // Short point sets: several configurations per task.
        let per = PLACE_CHUNK / n;
        (0..batch.div_ceil(per)).into_par_iter().for_each(|t| {
            for b in t * per..((t + 1) * per).min(batch) {
                span(b, 0, n);
            }
        });
    }
}
