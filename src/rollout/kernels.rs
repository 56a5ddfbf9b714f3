//! The per-step bookkeeping kernels of a batched rollout (`shaders/rollout*.wgsl`):
//! `advance` turns Δq̃ into the candidate next state (and its radians for FK and
//! the trajectory); `status` judges the checked state (reaching, collisions)
//! and commits it. With CPU twins.

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::{groups_for, uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc};
use crate::robot::{JointLimits, MAX_DOF};

const COMMON: &str = include_str!("../../shaders/rollout.wgsl");
const ADVANCE: &str = include_str!("../../shaders/rollout_advance.wgsl");
const STATUS: &str = include_str!("../../shaders/rollout_status.wgsl");

/// "No index yet" in [`Status`].
pub const NONE: u32 = u32::MAX;

/// The official reaching rule (spec-models §6.4): strictly within 1 cm and 15°.
pub const REACH_POSITION_M: f32 = 0.01;
pub const REACH_ANGLE_DEG: f32 = 15.0;

/// Per-problem rollout state (the `Status` struct of rollout.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct Status {
    /// Index of the newest state in the trajectory.
    pub steps: u32,
    pub first_reach: u32,
    pub scene_hit: u32,
    pub self_hit: u32,
    pub first_scene: u32,
    /// ROPE: still rolling out.
    pub running: u32,
    pub _pad: [u32; 2],
}

impl Status {
    /// Before the start state is checked.
    pub fn fresh(running: bool) -> Self {
        Status {
            steps: 0,
            first_reach: NONE,
            scene_hit: 0,
            self_hit: 0,
            first_scene: NONE,
            running: running as u32,
            _pad: [0; 2],
        }
    }
}

/// How `status` treats a checked state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StatusMode {
    /// Every state becomes current; collisions count up to the first reaching state.
    Evaluation,
    /// A problem stops at its first scene collision (keeping the preceding
    /// state) or at reaching.
    Rope,
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct Params {
    batch: u32,
    mode: u32,
    initial: u32,
    n_vars: u32,
    n_frames: u32,
    target_frame: u32,
    traj_len: u32,
    /// The arm's joints (at most MAX_DOF: the length of `lo`, `hi`).
    dof: u32,
    pos_tol: f32,
    ang_tol_deg: f32,
    _pad1: [u32; 2],
    lo: [f32; MAX_DOF],
    hi: [f32; MAX_DOF],
}

/// What the kernels need to know besides their buffers.
#[derive(Clone, Debug)]
pub struct StepShape {
    pub batch: usize,
    pub mode: StatusMode,
    pub n_vars: usize,
    pub n_frames: usize,
    pub target_frame: usize,
    /// States per trajectory (start included).
    pub traj_len: usize,
    pub limits: JointLimits,
}

fn params(gpu: &Gpu, s: &StepShape, initial: bool) -> Result<crate::gpu::Buffer> {
    let dof = s.limits.dof();
    crate::robot::check_dof("rollout step joints", dof)?;
    if s.batch == 0 || s.traj_len < 2 || s.n_vars < dof {
        return Err(Error::invalid(
            "rollout step",
            format!(
                "needs a batch, at least 2 states and the {dof} joints among the FK variables; got batch {}, {} states, {} variables",
                s.batch,
                s.traj_len,
                s.n_vars
            ),
        ));
    }
    let mut lo = [0.0f32; MAX_DOF];
    let mut hi = [0.0f32; MAX_DOF];
    for j in 0..dof {
        lo[j] = s.limits.lower[j] as f32;
        hi[j] = s.limits.upper[j] as f32;
    }
    let u = |v: usize| v as u32;
    Ok(uniform(
        gpu,
        "rollout params",
        &Params {
            batch: u(s.batch),
            mode: (s.mode == StatusMode::Rope) as u32,
            initial: initial as u32,
            n_vars: u(s.n_vars),
            n_frames: u(s.n_frames),
            target_frame: u(s.target_frame),
            traj_len: u(s.traj_len),
            dof: u(dof),
            pos_tol: REACH_POSITION_M,
            ang_tol_deg: REACH_ANGLE_DEG,
            _pad1: [0; 2],
            lo,
            hi,
        },
    ))
}

/// The buffers both kernels work on.
pub struct StepBuffers<'a> {
    /// [B, dof] the policy's output Δq̃.
    pub delta: &'a GpuTensor<f32>,
    /// [B, dof] the current normalised state (the policy's input).
    pub qn: &'a GpuTensor<f32>,
    /// [B, dof] the candidate next state.
    pub cand: &'a GpuTensor<f32>,
    /// [B, n_vars] FK variables (radians; fingers untouched).
    pub vars: &'a GpuTensor<f32>,
    /// [B, T, dof] radians.
    pub traj: &'a GpuTensor<f32>,
    pub status: &'a GpuTensor<Status>,
    /// [B, n_frames, 12] FK frames of the checked state.
    pub frames: &'a GpuTensor<f32>,
    /// [B, 12] target poses.
    pub targets: &'a GpuTensor<f32>,
    /// [2, B] collision flags: scene, then self.
    pub flags: &'a GpuTensor<u32>,
}

fn check_sizes(s: &StepShape, b: &StepBuffers) -> Result<()> {
    let (n, dof) = (s.batch, s.limits.dof());
    let ok = b.delta.len() >= n * dof
        && b.qn.len() >= n * dof
        && b.cand.len() >= n * dof
        && b.vars.len() >= n * s.n_vars
        && b.traj.len() >= n * s.traj_len * dof
        && b.status.len() >= n
        && b.frames.len() >= n * s.n_frames * 12
        && b.targets.len() >= n * 12
        && b.flags.len() >= 2 * n
        && s.target_frame < s.n_frames;
    if ok {
        Ok(())
    } else {
        Err(Error::shape(
            "rollout step buffers",
            format!(
                "batch {n}, {} vars, {} frames, {} states",
                s.n_vars, s.n_frames, s.traj_len
            ),
            "smaller buffers",
        ))
    }
}

/// Binds advance.
pub fn advance(gpu: &Gpu, s: &StepShape, b: &StepBuffers) -> Result<Dispatch> {
    check_sizes(s, b)?;
    let kernel = gpu.kernel(&KernelDesc::plain(
        "rollout_advance",
        &[COMMON, ADVANCE],
        &[
            Access::Read,
            Access::ReadWrite,
            Access::ReadWrite,
            Access::ReadWrite,
            Access::ReadWrite,
            Access::ReadWrite,
            Access::Uniform,
        ],
        host_advance,
    ))?;
    let p = params(gpu, s, false)?;
    kernel.dispatch(
        gpu,
        "rollout advance",
        &[
            b.delta.buffer(),
            b.qn.buffer(),
            b.cand.buffer(),
            b.vars.buffer(),
            b.traj.buffer(),
            b.status.buffer(),
            &p,
        ],
        [groups_for(s.batch, 64), 1, 1],
    )
}

/// Binds status; `initial` judges the start state (no step taken, nothing committed).
pub fn status(gpu: &Gpu, s: &StepShape, b: &StepBuffers, initial: bool) -> Result<Dispatch> {
    check_sizes(s, b)?;
    let kernel = gpu.kernel(&KernelDesc::plain(
        "rollout_status",
        &[COMMON, STATUS],
        &[
            Access::Read,
            Access::Read,
            Access::Read,
            Access::Read,
            Access::ReadWrite,
            Access::ReadWrite,
            Access::Uniform,
        ],
        host_status,
    ))?;
    let p = params(gpu, s, initial)?;
    kernel.dispatch(
        gpu,
        if initial {
            "rollout status (start)"
        } else {
            "rollout status"
        },
        &[
            b.frames.buffer(),
            b.targets.buffer(),
            b.flags.buffer(),
            b.cand.buffer(),
            b.qn.buffer(),
            b.status.buffer(),
            &p,
        ],
        [groups_for(s.batch, 64), 1, 1],
    )
}

/// The problems a dispatch of `p.batch` over `call`'s grid covers (a few
/// hundred, a few joints each: too little work for threads).
fn host_batch(call: &crate::gpu::HostCall<'_>, p: &Params) -> usize {
    (p.batch as usize).min(call.workgroups()[0] as usize * 64)
}

/// rollout_advance on the host (see rollout.wgsl).
fn host_advance(call: &crate::gpu::HostCall<'_>) {
    let p: Params = call.params(6);
    let delta = call.input::<f32>(0);
    let qn = call.output::<f32>(1);
    let cand = call.output::<f32>(2);
    let vars = call.output::<f32>(3);
    let traj = call.output::<f32>(4);
    let status = call.output::<u32>(5);
    let batch = host_batch(call, &p);
    let status: &[Status] = bytemuck::cast_slice(&status[..batch * 8]);
    let (n_vars, t_len, dof) = (p.n_vars as usize, p.traj_len as usize, p.dof as usize);
    for (b, st) in status.iter().enumerate() {
        if p.mode == 1 && st.running == 0 {
            continue;
        }
        let slot = (st.steps as usize + 1).min(t_len - 1);
        let r = b * dof..(b + 1) * dof;
        let tr = &mut traj[(b * t_len + slot) * dof..][..dof];
        let vr = &mut vars[b * n_vars..][..dof];
        for (j, ((c, (&q, &d)), (v, t))) in cand[r.clone()]
            .iter_mut()
            .zip(qn[r.clone()].iter().zip(&delta[r]))
            .zip(vr.iter_mut().zip(tr.iter_mut()))
            .enumerate()
        {
            let s = (q + d).clamp(-1.0, 1.0);
            *c = s;
            let (lo, hi) = (p.lo[j], p.hi[j]);
            let rad = (s + 1.0) / 2.0 * (hi - lo) + lo;
            *v = rad;
            *t = rad;
        }
    }
}

/// rollout_status on the host (see rollout.wgsl).
fn host_status(call: &crate::gpu::HostCall<'_>) {
    let p: Params = call.params(6);
    let frames = call.input::<f32>(0);
    let targets = call.input::<f32>(1);
    let flags = call.input::<u32>(2);
    let cand = call.input::<f32>(3);
    let qn = call.output::<f32>(4);
    let status = call.output::<u32>(5);
    let batch = host_batch(call, &p);
    let status: &mut [Status] = bytemuck::cast_slice_mut(&mut status[..batch * 8]);
    let nb = p.batch as usize;
    // The f32 reaching rule of rollout_status.wgsl's `reaches`.
    let reaches = |b: usize| {
        let f = &frames[(b * p.n_frames as usize + p.target_frame as usize) * 12..][..12];
        let t = &targets[b * 12..][..12];
        let e = [f[3] - t[3], f[7] - t[7], f[11] - t[11]];
        let dot = |r: usize| f[r] * t[r] + f[r + 1] * t[r + 1] + f[r + 2] * t[r + 2];
        let tr = dot(0) + dot(4) + dot(8);
        let ang = ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
        (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt() < p.pos_tol && ang.abs() < p.ang_tol_deg
    };
    for (b, out) in status.iter_mut().enumerate() {
        let mut st = *out;
        if p.mode == 1 && st.running == 0 {
            continue;
        }
        if p.initial == 0 {
            st.steps = (st.steps + 1).min(p.traj_len - 1);
        }
        let t = st.steps;
        let scene = flags[b] != 0;
        let self_hit = flags[nb + b] != 0;
        let reached = reaches(b);
        let mut commit = p.initial == 0;
        if p.mode == 0 {
            if st.first_reach == NONE {
                if scene {
                    st.scene_hit = 1;
                    if st.first_scene == NONE {
                        st.first_scene = t;
                    }
                }
                if self_hit {
                    st.self_hit = 1;
                }
                if reached {
                    st.first_reach = t;
                }
            }
        } else {
            if scene {
                st.scene_hit = 1;
                st.first_scene = t;
                st.running = 0;
                commit = false;
            } else if reached {
                st.first_reach = t;
                st.running = 0;
            }
            if self_hit {
                st.self_hit = 1;
            }
        }
        if commit {
            let dof = p.dof as usize;
            qn[b * dof..(b + 1) * dof].copy_from_slice(&cand[b * dof..(b + 1) * dof]);
        }
        *out = st;
    }
}

pub mod cpu {
    use super::{Status, StatusMode, NONE, REACH_ANGLE_DEG, REACH_POSITION_M};
    use crate::robot::JointLimits;

    /// advance for one problem: (cand, radians) from the state and Δq̃, or None
    /// when a ROPE problem is inactive.
    pub fn advance(
        qn: &[f32],
        delta: &[f32],
        limits: &JointLimits,
        st: &Status,
        mode: StatusMode,
    ) -> Option<(Vec<f32>, Vec<f32>)> {
        if mode == StatusMode::Rope && st.running == 0 {
            return None;
        }
        let cand: Vec<f32> = (0..limits.dof())
            .map(|j| (qn[j] + delta[j]).clamp(-1.0, 1.0))
            .collect();
        let rad = (0..limits.dof())
            .map(|j| {
                let (lo, hi) = (limits.lower[j] as f32, limits.upper[j] as f32);
                (cand[j] + 1.0) / 2.0 * (hi - lo) + lo
            })
            .collect();
        Some((cand, rad))
    }

    /// The reaching rule on 3×4 pose rows (FK frame, target), in f64.
    pub fn reaches(frame: &[f32], target: &[f32]) -> bool {
        let at = |m: &[f32], r: usize, c: usize| m[r * 4 + c] as f64;
        let pos = (0..3)
            .map(|r| (at(frame, r, 3) - at(target, r, 3)).powi(2))
            .sum::<f64>()
            .sqrt();
        let tr: f64 = (0..3)
            .flat_map(|r| (0..3).map(move |c| (r, c)))
            .map(|(r, c)| at(frame, r, c) * at(target, r, c))
            .sum();
        let ang = ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
        pos < REACH_POSITION_M as f64 && ang.abs() < REACH_ANGLE_DEG as f64
    }

    /// status for one problem: the new status and whether the candidate is committed.
    pub fn status(
        st: &Status,
        reached: bool,
        scene: bool,
        self_hit: bool,
        mode: StatusMode,
        initial: bool,
        traj_len: u32,
    ) -> Option<(Status, bool)> {
        if mode == StatusMode::Rope && st.running == 0 {
            return None;
        }
        let mut st = *st;
        if !initial {
            st.steps = (st.steps + 1).min(traj_len - 1);
        }
        let t = st.steps;
        let mut commit = !initial;
        match mode {
            StatusMode::Evaluation => {
                if st.first_reach == NONE {
                    if scene {
                        st.scene_hit = 1;
                        if st.first_scene == NONE {
                            st.first_scene = t;
                        }
                    }
                    if self_hit {
                        st.self_hit = 1;
                    }
                    if reached {
                        st.first_reach = t;
                    }
                }
            }
            StatusMode::Rope => {
                if scene {
                    st.scene_hit = 1;
                    st.first_scene = t;
                    st.running = 0;
                    commit = false;
                } else if reached {
                    st.first_reach = t;
                    st.running = 0;
                }
                if self_hit {
                    st.self_hit = 1;
                }
            }
        }
        Some((st, commit))
    }
}

/// Each `#[repr(C)]` struct here against the WGSL struct it mirrors.
#[cfg(test)]
mod wgsl_layout {
    use super::*;
    use crate::gpu::layout::assert_mirrors_wgsl;

    #[test]
    fn structs_mirror_the_wgsl() {
        assert_mirrors_wgsl!(
            Status,
            "Status",
            &[COMMON, ADVANCE],
            [
                steps,
                first_reach,
                scene_hit,
                self_hit,
                first_scene,
                running
            ]
        );
        assert_mirrors_wgsl!(Params, "Params", &[COMMON, ADVANCE], [batch, mode, initial, n_vars, n_frames, target_frame, traj_len, dof, pos_tol, ang_tol_deg, lo => ["lo0", "lo1"], hi => ["hi0", "hi1"]]);
    }
}
