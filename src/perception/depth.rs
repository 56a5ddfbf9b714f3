//! Synthetic depth frames on the GPU (`shaders/depth*.wgsl`): for B views at
//! once, FK places the robot's spheres at each view's configuration, the
//! renderer ray-casts the scene primitives and those spheres into depth and
//! segmentation images, and back-projection turns the scene pixels into world
//! points cropped to the workspace — the robot masked out but still occluding.
//! One submit and one readback per batch of frames. With CPU twins.

use bytemuck::{Pod, Zeroable};
use glam::DMat4;
use rand::seq::index::sample;
use rand::Rng;

use crate::error::{Error, Result};
use crate::gpu::{
    groups_for, uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc, Readback, Recorder,
};
use crate::perception::camera::{Intrinsics, MAX_DEPTH_M};
use crate::robot::kinematics::{FkStep, GpuPointSet, GpuRobot};
use crate::robot::Robot;
use crate::scene::collision::GpuScenes;
use crate::scene::Obstacles;

/// The workspace the depth points are cropped to (MπFormer's pc_bounds).
pub const DEPTH_BOUNDS: [[f32; 3]; 2] = [[-1.5, -1.5, -0.1], [1.5, 1.5, 1.5]];

mod host;

const SDF_COMMON: &str = include_str!("../../shaders/sdf_common.wgsl");
const COMMON: &str = include_str!("../../shaders/depth.wgsl");
const RENDER: &str = include_str!("../../shaders/depth_render.wgsl");
const POINTS: &str = include_str!("../../shaders/depth_points.wgsl");
const MASK: &str = include_str!("../../shaders/depth_mask.wgsl");

/// Points of a real camera this close to a robot sphere are taken for the robot.
pub const ROBOT_MARGIN_M: f32 = 0.02;

/// Segmentation values.
pub const SEG_NONE: u32 = 0;
pub const SEG_SCENE: u32 = 1;
pub const SEG_ROBOT: u32 = 2;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct GpuCam {
    rows: [[f32; 4]; 3],
    k: [f32; 4],
    opts: [u32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct DepthParams {
    batch: u32,
    width: u32,
    height: u32,
    max_prims: u32,
    n_spheres: u32,
    _pad0: [u32; 3],
    max_depth: f32,
    robot_margin: f32,
    _pad1: [f32; 2],
    lo: [f32; 4],
    hi: [f32; 4],
}

/// One view to render: where the camera is, what it sees, where the robot is.
#[derive(Clone, Copy, Debug)]
pub struct View<'a> {
    /// World ← camera (x right, y down, z forward).
    pub camera: DMat4,
    pub obstacles: &'a Obstacles,
    /// The robot's configuration while the frame is taken (radians), or None
    /// to leave the robot out of the picture.
    pub q: Option<&'a [f64]>,
}

/// One frame of a real depth camera: its pose, its depth image (row-major
/// [H, W], metres along the optical axis, 0 = no return) and the robot's
/// configuration when it was taken (to cut the robot out).
#[derive(Clone, Copy, Debug)]
pub struct CameraFrame<'a> {
    pub camera: DMat4,
    pub depth: &'a [f32],
    pub q: &'a [f64],
}

/// One rendered frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Row-major [H, W] depth along the optical axis (m); 0 = no return.
    pub depth: Vec<f32>,
    /// Row-major [H, W]: SEG_NONE, SEG_SCENE or SEG_ROBOT.
    pub seg: Vec<u32>,
    /// The scene pixels back-projected into the world, inside the bounds, in pixel order.
    pub points: Vec<[f32; 3]>,
}

fn cam(pose: DMat4, k: &Intrinsics, robot: bool) -> GpuCam {
    GpuCam {
        rows: crate::robot::kinematics::pose_rows(pose),
        k: [k.fx as f32, k.fy as f32, k.cx as f32, k.cy as f32],
        opts: [robot as u32, 0, 0, 0],
    }
}

/// Renders batches of depth frames.
pub struct DepthRig {
    pub batch: usize,
    /// FK input for views without the robot (not drawn).
    neutral: Vec<f64>,
    pub intrinsics: Intrinsics,
    pub bounds: [[f32; 3]; 2],
    cams: GpuTensor<GpuCam>,
    scenes: GpuScenes,
    fk: FkStep,
    depth: GpuTensor<f32>,
    seg: GpuTensor<u32>,
    points: GpuTensor<f32>,
    place: Dispatch,
    render: Dispatch,
    project: Dispatch,
    mask: Dispatch,
    readback: Readback,
    _keep: (GpuPointSet, GpuTensor<f32>),
}

impl DepthRig {
    /// `bounds`: [lo xyz, hi xyz] the points are cropped to.
    pub fn new(
        gpu: &Gpu,
        robot: &Robot,
        batch: usize,
        max_prims: usize,
        intrinsics: Intrinsics,
        bounds: [[f32; 3]; 2],
    ) -> Result<Self> {
        if batch == 0 || intrinsics.width == 0 || intrinsics.height == 0 {
            return Err(Error::invalid(
                "depth rig",
                "needs views and a non-empty image",
            ));
        }
        let pixels = (intrinsics.width * intrinsics.height) as usize;
        let gr = GpuRobot::new(gpu, robot)?;
        let fk = gr.arm_fk(gpu, batch)?;
        let scenes = GpuScenes::new(gpu, batch, max_prims.max(1))?;
        let local = gr.upload_spheres(gpu, &robot.spheres.scene_all)?;
        let ns = local.len();
        let world = gpu.zeros::<f32>("depth robot spheres", &[batch, ns, 4]);
        let place = gr.place(gpu, &fk, &local, &world, 0, ns)?;
        let cams = gpu.zeros::<GpuCam>("depth cameras", &[batch]);
        let depth = gpu.zeros::<f32>("depth", &[batch, pixels]);
        let seg = gpu.zeros::<u32>("segmentation", &[batch, pixels]);
        let points = gpu.zeros::<f32>("depth points", &[batch, pixels, 4]);
        let [lo, hi] = bounds;
        let params = uniform(
            gpu,
            "depth params",
            &DepthParams {
                batch: batch as u32,
                width: intrinsics.width,
                height: intrinsics.height,
                max_prims: scenes.max_prims as u32,
                n_spheres: ns as u32,
                _pad0: [0; 3],
                max_depth: MAX_DEPTH_M,
                robot_margin: ROBOT_MARGIN_M,
                _pad1: [0.0; 2],
                lo: [lo[0], lo[1], lo[2], 0.0],
                hi: [hi[0], hi[1], hi[2], 0.0],
            },
        );
        let grid = [groups_for(pixels, 64), batch as u32, 1];
        let render_kernel = gpu.kernel(&KernelDesc::plain(
            "depth_render",
            &[SDF_COMMON, COMMON, RENDER],
            &[
                Access::Read,
                Access::Read,
                Access::Read,
                Access::ReadWrite,
                Access::ReadWrite,
                Access::Uniform,
            ],
            host::depth_render,
        ))?;
        let render = render_kernel.dispatch(
            gpu,
            "depth_render",
            &[
                cams.buffer(),
                scenes.prims.buffer(),
                world.buffer(),
                depth.buffer(),
                seg.buffer(),
                &params,
            ],
            grid,
        )?;
        let points_kernel = gpu.kernel(&KernelDesc::plain(
            "depth_points",
            &[SDF_COMMON, COMMON, POINTS],
            &[
                Access::Read,
                Access::Read,
                Access::Read,
                Access::ReadWrite,
                Access::Uniform,
            ],
            host::depth_points,
        ))?;
        let project = points_kernel.dispatch(
            gpu,
            "depth_points",
            &[
                cams.buffer(),
                depth.buffer(),
                seg.buffer(),
                points.buffer(),
                &params,
            ],
            grid,
        )?;
        let mask_kernel = gpu.kernel(&KernelDesc::plain(
            "depth_mask",
            &[SDF_COMMON, COMMON, MASK],
            &[Access::Read, Access::ReadWrite, Access::Uniform],
            host::depth_mask,
        ))?;
        let mask = mask_kernel.dispatch(
            gpu,
            "depth_mask",
            &[world.buffer(), points.buffer(), &params],
            grid,
        )?;
        Ok(DepthRig {
            batch,
            neutral: robot.neutral.clone(),
            intrinsics,
            bounds,
            cams,
            scenes,
            fk,
            depth,
            seg,
            points,
            place,
            render,
            project,
            mask,
            readback: Readback::new(),
            _keep: (local, world),
        })
    }

    /// Renders up to `batch` views (one submit, one readback).
    pub fn render(&mut self, gpu: &Gpu, views: &[View]) -> Result<Vec<Frame>> {
        let b = self.batch;
        if views.is_empty() || views.len() > b {
            return Err(Error::shape(
                "depth views",
                format!("1 to {b}"),
                views.len(),
            ));
        }
        let pick = |i: usize| &views[i.min(views.len() - 1)];
        let cams: Vec<GpuCam> = (0..b)
            .map(|i| cam(pick(i).camera, &self.intrinsics, pick(i).q.is_some()))
            .collect();
        let scenes: Vec<&Obstacles> = (0..b).map(|i| pick(i).obstacles).collect();
        let mut q = Vec::with_capacity(b * self.neutral.len());
        for i in 0..b {
            crate::robot::pose::check_rigid(pick(i).camera, &format!("view {i} camera pose"))?;
            let at = pick(i).q.unwrap_or(&self.neutral);
            q.extend(at.iter().map(|&v| v as f32));
        }
        gpu.write(&self.cams, &cams)?;
        self.scenes.set(gpu, &scenes)?;
        self.fk.set_configurations(gpu, &q)?;
        let mut rec = Recorder::new(gpu, "depth frames");
        self.fk.record(&mut rec);
        rec.dispatch(&self.place);
        rec.dispatch(&self.render);
        rec.dispatch(&self.project);
        let (td, ts, tp) = (
            rec.read(&self.depth),
            rec.read(&self.seg),
            rec.read(&self.points),
        );
        let out = rec.run_and_read(&mut self.readback)?;
        let (depth, seg, points) = (out.get(&td), out.get(&ts), out.get(&tp));
        let n = (self.intrinsics.width * self.intrinsics.height) as usize;
        Ok((0..views.len())
            .map(|i| Frame {
                depth: depth[i * n..(i + 1) * n].to_vec(),
                seg: seg[i * n..(i + 1) * n].to_vec(),
                points: points[i * n * 4..(i + 1) * n * 4]
                    .chunks(4)
                    .filter(|p| p[3] != 0.0)
                    .map(|p| [p[0], p[1], p[2]])
                    .collect(),
            })
            .collect())
    }
}

impl DepthRig {
    /// The scene points of real depth frames: back-projected, cropped, and
    /// with every point within `ROBOT_MARGIN_M` of the robot's spheres (at
    /// each frame's configuration) removed. One submit, one readback.
    pub fn observe(&mut self, gpu: &Gpu, frames: &[CameraFrame]) -> Result<Vec<Vec<[f32; 3]>>> {
        let b = self.batch;
        let n = (self.intrinsics.width * self.intrinsics.height) as usize;
        if frames.is_empty() || frames.len() > b {
            return Err(Error::shape(
                "depth frames",
                format!("1 to {b}"),
                frames.len(),
            ));
        }
        let pick = |i: usize| &frames[i.min(frames.len() - 1)];
        let mut depth = Vec::with_capacity(b * n);
        let mut q = Vec::with_capacity(b * self.neutral.len());
        for (i, f) in frames.iter().enumerate() {
            if f.depth.len() != n {
                return Err(Error::shape(
                    format!("frame {i} depth image"),
                    format!(
                        "{} × {} pixels (the intrinsics)",
                        self.intrinsics.width, self.intrinsics.height
                    ),
                    f.depth.len(),
                ));
            }
            if let Some(k) = f.depth.iter().position(|v| !v.is_finite() || *v < 0.0) {
                return Err(Error::invalid(
                    format!("frame {i} depth image"),
                    format!("pixel {k} is {}", f.depth[k]),
                ));
            }
            crate::robot::pose::check_rigid(f.camera, &format!("frame {i} camera pose"))?;
        }
        for i in 0..b {
            depth.extend_from_slice(pick(i).depth);
            q.extend(pick(i).q.iter().map(|&v| v as f32));
        }
        let cams: Vec<GpuCam> = (0..b)
            .map(|i| cam(pick(i).camera, &self.intrinsics, true))
            .collect();
        gpu.write(&self.cams, &cams)?;
        gpu.write(&self.depth, &depth)?;
        gpu.write(&self.seg, &vec![SEG_SCENE; b * n])?;
        self.fk.set_configurations(gpu, &q)?;
        let mut rec = Recorder::new(gpu, "depth observation");
        self.fk.record(&mut rec);
        rec.dispatch(&self.place);
        rec.dispatch(&self.project);
        rec.dispatch(&self.mask);
        let tp = rec.read(&self.points);
        let points = rec.run_and_read(&mut self.readback)?.get(&tp);
        Ok((0..frames.len())
            .map(|i| {
                points[i * n * 4..(i + 1) * n * 4]
                    .chunks(4)
                    .filter(|p| p[3] != 0.0)
                    .map(|p| [p[0], p[1], p[2]])
                    .collect()
            })
            .collect())
    }
}

/// `n` of `points` uniformly at random without replacement (MπNets' rule);
/// when fewer are visible, all of them and the rest drawn again at random.
pub fn downsample(points: &[[f32; 3]], n: usize, rng: &mut impl Rng) -> Result<Vec<[f32; 3]>> {
    if points.is_empty() {
        return Err(Error::invalid(
            "depth cloud",
            "no scene point is visible inside the workspace bounds",
        ));
    }
    if points.len() >= n {
        return Ok(sample(rng, points.len(), n)
            .into_iter()
            .map(|i| points[i])
            .collect());
    }
    let mut out = points.to_vec();
    out.extend((points.len()..n).map(|_| points[rng.random_range(0..points.len())]));
    Ok(out)
}

pub mod cpu {
    use glam::{DMat4, DVec3};

    use super::{SEG_NONE, SEG_ROBOT, SEG_SCENE};
    use crate::perception::camera::{Intrinsics, MAX_DEPTH_M};
    use crate::render::raycast::{cuboid, cylinder, sphere, Ray};
    use crate::scene::{Obstacles, Primitive};

    /// The twin of depth_render, in f64: (depth, seg) for one view with the
    /// robot's spheres given in the world (centre, radius).
    pub fn render(
        k: &Intrinsics,
        pose: DMat4,
        scene: &Obstacles,
        spheres: &[(DVec3, f64)],
    ) -> (Vec<f32>, Vec<u32>) {
        let origin = pose.w_axis.truncate();
        let n = (k.width * k.height) as usize;
        let (mut depth, mut seg) = (vec![0.0f32; n], vec![SEG_NONE; n]);
        let prims = scene.primitives();
        for v in 0..k.height {
            for u in 0..k.width {
                let d_cam = k.ray(u as f64, v as f64);
                let d = pose.transform_vector3(d_cam);
                let len = d.length();
                let ray = Ray {
                    origin,
                    dir: d / len,
                };
                let mut best = (f64::INFINITY, SEG_NONE);
                for p in &prims {
                    let hit = match p {
                        Primitive::Cuboid(c) => cuboid(&ray, c),
                        Primitive::Cylinder(c) => cylinder(&ray, c),
                    };
                    if let Some(h) = hit {
                        if h.t < best.0 {
                            best = (h.t, SEG_SCENE);
                        }
                    }
                }
                for &(c, r) in spheres {
                    if let Some(h) = sphere(&ray, c, r) {
                        if h.t < best.0 {
                            best = (h.t, SEG_ROBOT);
                        }
                    }
                }
                // Unit-ray distance → depth along the optical axis (d_cam.z = 1).
                let z = best.0 / len;
                let i = (v * k.width + u) as usize;
                if z.is_finite() && z <= MAX_DEPTH_M as f64 {
                    depth[i] = z as f32;
                    seg[i] = best.1;
                }
            }
        }
        (depth, seg)
    }

    /// The twin of depth_mask: `points` without those within `margin` of a sphere.
    pub fn mask(points: &[[f32; 3]], spheres: &[(DVec3, f64)], margin: f64) -> Vec<[f32; 3]> {
        points
            .iter()
            .filter(|p| {
                let p = DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                spheres.iter().all(|&(c, r)| p.distance(c) >= r + margin)
            })
            .copied()
            .collect()
    }

    /// The twin of depth_points: world points of the scene pixels inside `bounds`, in pixel order.
    pub fn points(
        k: &Intrinsics,
        pose: DMat4,
        depth: &[f32],
        seg: &[u32],
        bounds: [[f32; 3]; 2],
    ) -> Vec<[f32; 3]> {
        let mut out = Vec::new();
        for v in 0..k.height {
            for u in 0..k.width {
                let i = (v * k.width + u) as usize;
                let z = depth[i] as f64;
                if seg[i] != SEG_SCENE || z <= 0.0 || z > MAX_DEPTH_M as f64 {
                    continue;
                }
                let w = pose.transform_point3(k.ray(u as f64, v as f64) * z);
                let inside =
                    (0..3).all(|c| w[c] >= bounds[0][c] as f64 && w[c] <= bounds[1][c] as f64);
                if inside {
                    out.push([w.x as f32, w.y as f32, w.z as f32]);
                }
            }
        }
        out
    }
}

/// How a visible cloud becomes the policy's n points.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Downsample {
    /// Uniformly at random without replacement (MπNets' rule).
    Uniform,
    /// One point per cubic voxel of this edge (m) first — the point nearest the
    /// voxel's centroid — then uniformly to n: even density near and far.
    Voxel(f32),
}

/// One point per occupied voxel of edge `size`: the member nearest the voxel's centroid.
pub fn voxel_filter(points: &[[f32; 3]], size: f32) -> Vec<[f32; 3]> {
    use std::collections::BTreeMap;
    let key = |p: &[f32; 3]| p.map(|v| (v / size).floor() as i64);
    let mut cells: BTreeMap<[i64; 3], Vec<[f32; 3]>> = BTreeMap::new();
    for p in points {
        cells.entry(key(p)).or_default().push(*p);
    }
    cells
        .into_values()
        .map(|members| {
            let n = members.len() as f32;
            let c = [0, 1, 2].map(|i| members.iter().map(|p| p[i]).sum::<f32>() / n);
            let d2 = |p: &[f32; 3]| (0..3).map(|i| (p[i] - c[i]).powi(2)).sum::<f32>();
            *members
                .iter()
                .min_by(|a, b| d2(a).total_cmp(&d2(b)))
                .expect("a cell has a member")
        })
        .collect()
}

/// A depth camera feeding a policy: each real frame becomes exactly `n`
/// obstacle points (back-projected, cropped, robot cut out, downsampled).
pub struct DepthObserver {
    pub rig: DepthRig,
    pub n: usize,
    pub downsample: Downsample,
    rng: rand_chacha::ChaCha8Rng,
}

impl DepthObserver {
    pub fn new(
        gpu: &Gpu,
        robot: &Robot,
        intrinsics: Intrinsics,
        n: usize,
        downsample: Downsample,
        seed: u64,
    ) -> Result<Self> {
        use rand::SeedableRng;
        Ok(DepthObserver {
            rig: DepthRig::new(gpu, robot, 1, 1, intrinsics, DEPTH_BOUNDS)?,
            n,
            downsample,
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(seed),
        })
    }

    /// The obstacle points of one frame (`Observation::obstacle_points`):
    /// exactly `n`, repeating visible points at random when fewer are seen
    /// (a policy takes a fixed count).
    pub fn observe(&mut self, gpu: &Gpu, frame: CameraFrame) -> Result<Vec<[f32; 3]>> {
        let seen = self.visible(gpu, frame)?;
        downsample(&seen, self.n, &mut self.rng)
    }

    /// At most `n` of the frame's points, none repeated: all of them when
    /// fewer are visible (what `avoid depth-cloud` writes).
    pub fn observe_at_most(&mut self, gpu: &Gpu, frame: CameraFrame) -> Result<Vec<[f32; 3]>> {
        let seen = self.visible(gpu, frame)?;
        downsample(&seen, self.n.min(seen.len()), &mut self.rng)
    }

    /// The cropped, robot-free points of a frame, voxel-filtered if asked.
    fn visible(&mut self, gpu: &Gpu, frame: CameraFrame) -> Result<Vec<[f32; 3]>> {
        let seen = self.rig.observe(gpu, &[frame])?.remove(0);
        match self.downsample {
            Downsample::Uniform => Ok(seen),
            Downsample::Voxel(size) if size > 0.0 => Ok(voxel_filter(&seen, size)),
            Downsample::Voxel(size) => Err(Error::invalid(
                "voxel size",
                format!("{size} m is not positive"),
            )),
        }
    }
}

/// Each `#[repr(C)]` struct here against the WGSL struct it mirrors.
#[cfg(test)]
mod wgsl_layout {
    use super::*;
    use crate::gpu::layout::assert_mirrors_wgsl;

    #[test]
    fn structs_mirror_the_wgsl() {
        assert_mirrors_wgsl!(GpuCam, "Cam", &[SDF_COMMON, COMMON, RENDER], [rows => ["r0", "r1", "r2"], k, opts]);
        assert_mirrors_wgsl!(
            DepthParams,
            "DepthParams",
            &[SDF_COMMON, COMMON, RENDER],
            [
                batch,
                width,
                height,
                max_prims,
                n_spheres,
                max_depth,
                robot_margin,
                lo,
                hi
            ]
        );
    }
}
