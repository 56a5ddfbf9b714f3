//! What the camera saw, as pictures (`avoid scene --depth`): per problem the
//! depth image (16-bit PNG, millimetres), the segmentation, and the cloud the
//! policy would get (4096 points) beside the true scene.

use std::path::{Path, PathBuf};

use crate::error::Result;
use crate::gpu::Gpu;
use crate::perception::camera::{CameraJitter, DepthCamera};
use crate::perception::depth::{downsample, DepthRig, View, SEG_ROBOT, SEG_SCENE};
use crate::perception::image::save_depth_png;
use crate::render::{save_png, scene_picture, side_by_side, splat_points, Camera, ROBOT, TARGET};
use crate::robot::Robot;
use crate::scene::env::{problem_rng, EnvKind};
use crate::scene::Problem;

/// Writes `problem_NNNN_depth.png`, `_seg.png` and `_cloud.png` for each problem
/// (cameras randomised from `seed` as `eval --observation depth` does).
pub fn depth_pictures(
    gpu: &Gpu,
    robot: &Robot,
    problems: &[Problem],
    seed: u64,
    out: &Path,
) -> Result<Vec<PathBuf>> {
    let max_prims = crate::scene::max_primitives(problems);
    let mut rig = DepthRig::new(
        gpu,
        robot,
        1,
        max_prims,
        Default::default(),
        crate::perception::depth::DEPTH_BOUNDS,
    )?;
    let mut written = Vec::new();
    for (i, p) in problems.iter().enumerate() {
        // The camera and points `observe::Observer` draws for problem i: its rng
        // gives the camera, then the downsampling.
        let mut rng = problem_rng(seed, i as u64);
        let camera = DepthCamera::for_env(
            p.env.unwrap_or(EnvKind::Cubby),
            CameraJitter::default(),
            &mut rng,
        );
        let frame = rig
            .render(
                gpu,
                &[View {
                    camera: camera.pose,
                    obstacles: &p.obstacles,
                    q: Some(&p.start),
                }],
            )?
            .remove(0);
        let k = camera.intrinsics;
        let depth = out.join(format!("problem_{i:04}_depth.png"));
        save_depth_png(&frame.depth, k.width, k.height, &depth)?;
        let seg = image::RgbImage::from_fn(k.width, k.height, |x, y| {
            let c = match frame.seg[(y * k.width + x) as usize] {
                SEG_SCENE => [150, 160, 180],
                SEG_ROBOT => ROBOT.map(|v| (v * 255.0) as u8),
                _ => [20, 20, 24],
            };
            image::Rgb(c)
        });
        let seg_path = out.join(format!("problem_{i:04}_seg.png"));
        save_png(&seg, &seg_path)?;
        let cloud = downsample(&frame.points, 4096, &mut rng)?;
        let view = Camera::overview(480, 360);
        let truth = scene_picture(p)
            .robot(robot, &p.start, ROBOT)?
            .gripper(robot, p.target.matrix(), TARGET)
            .render(&view);
        let cloud_path = out.join(format!("problem_{i:04}_cloud.png"));
        save_png(
            &side_by_side(&[truth, splat_points(&view, &cloud, 2)]),
            &cloud_path,
        )?;
        written.extend([depth, seg_path, cloud_path]);
    }
    Ok(written)
}
