//! Pictures of scenes: a small CPU ray caster (obstacles, the robot's spheres
//! at its start configuration, the gripper at the target) writing PNGs.

pub mod raycast;
pub mod trajectory;

use std::path::Path;

use glam::{DMat4, DVec3};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::render::raycast::{Hit, Ray};
use crate::robot::Robot;
use crate::scene::{Obstacles, Primitive};

/// A pinhole camera looking from `eye` at `target`, z up.
#[derive(Clone, Copy, Debug)]
pub struct Camera {
    pub eye: DVec3,
    pub target: DVec3,
    pub vertical_fov_deg: f64,
    pub width: u32,
    pub height: u32,
}

impl Camera {
    /// (forward, right, up, half height, half width) of the view.
    fn basis(&self) -> (DVec3, DVec3, DVec3, f64, f64) {
        let forward = (self.target - self.eye).normalize();
        let right = forward.cross(DVec3::Z).normalize_or(DVec3::Y);
        let up = right.cross(forward);
        let half_h = (self.vertical_fov_deg.to_radians() / 2.0).tan();
        (
            forward,
            right,
            up,
            half_h,
            half_h * self.width as f64 / self.height as f64,
        )
    }

    /// The pixel (x, y) and distance along the view axis of world point `p`,
    /// if it is in front of the camera and inside the image.
    pub fn project(&self, p: DVec3) -> Option<(u32, u32, f64)> {
        let (forward, right, up, half_h, half_w) = self.basis();
        let d = p - self.eye;
        let z = d.dot(forward);
        if z <= 1e-6 {
            return None;
        }
        let u = d.dot(right) / z / half_w;
        let v = d.dot(up) / z / half_h;
        let x = ((u + 1.0) / 2.0 * self.width as f64).floor();
        let y = ((1.0 - v) / 2.0 * self.height as f64).floor();
        let inside = x >= 0.0 && y >= 0.0 && x < self.width as f64 && y < self.height as f64;
        inside.then_some((x as u32, y as u32, z))
    }

    fn ray(&self, px: f64, py: f64) -> Ray {
        let (forward, right, up, half_h, half_w) = self.basis();
        let u = (2.0 * (px + 0.5) / self.width as f64 - 1.0) * half_w;
        let v = (1.0 - 2.0 * (py + 0.5) / self.height as f64) * half_h;
        Ray {
            origin: self.eye,
            dir: (forward + right * u + up * v).normalize(),
        }
    }

    /// Behind and to the left of the robot, above: looks into cubbies and over tables.
    pub fn overview(width: u32, height: u32) -> Self {
        Camera {
            eye: DVec3::new(-0.9, -1.25, 1.45),
            target: DVec3::new(0.55, 0.0, 0.3),
            vertical_fov_deg: 45.0,
            width,
            height,
        }
    }

    /// From behind the robot at shelf height, looking along +x into the workspace.
    pub fn front(width: u32, height: u32) -> Self {
        Camera {
            eye: DVec3::new(-1.15, 0.0, 0.8),
            target: DVec3::new(0.6, 0.0, 0.35),
            vertical_fov_deg: 42.0,
            width,
            height,
        }
    }

    /// Straight-ish down from above the workspace.
    pub fn top(width: u32, height: u32) -> Self {
        Camera {
            eye: DVec3::new(0.35, -0.25, 2.6),
            target: DVec3::new(0.45, 0.0, 0.0),
            vertical_fov_deg: 45.0,
            width,
            height,
        }
    }
}

/// Something the renderer can hit, with its colour.
enum Shape {
    Primitive(Primitive),
    Sphere(DVec3, f64),
}

struct Object {
    shape: Shape,
    colour: [f64; 3],
}

/// What a picture shows.
#[derive(Default)]
pub struct Picture {
    objects: Vec<Object>,
}

pub const OBSTACLE: [f64; 3] = [0.62, 0.66, 0.74];
pub const ROBOT: [f64; 3] = [0.95, 0.55, 0.2];
pub const TARGET: [f64; 3] = [0.25, 0.8, 0.35];
/// Muted colours that tell table-top objects apart from the tables.
pub const OBJECTS: [[f64; 3]; 5] = [
    [0.45, 0.55, 0.85],
    [0.6, 0.45, 0.75],
    [0.4, 0.7, 0.8],
    [0.75, 0.5, 0.6],
    [0.55, 0.6, 0.45],
];

impl Picture {
    pub fn obstacles(self, scene: &Obstacles) -> Self {
        self.obstacles_coloured(scene, |_| OBSTACLE)
    }

    /// Obstacles with a colour per primitive index (in `Obstacles::primitives` order).
    pub fn obstacles_coloured(
        mut self,
        scene: &Obstacles,
        colour: impl Fn(usize) -> [f64; 3],
    ) -> Self {
        for (i, p) in scene.primitives().into_iter().enumerate() {
            self.objects.push(Object {
                shape: Shape::Primitive(p),
                colour: colour(i),
            });
        }
        self
    }

    /// The robot's scene spheres (base included) at configuration `q`.
    pub fn robot(mut self, robot: &Robot, q: &[f64], colour: [f64; 3]) -> Result<Self> {
        let poses = robot.fk(q)?;
        for s in &robot.spheres.scene_all {
            self.objects.push(Object {
                shape: Shape::Sphere(poses[s.frame].transform_point3(s.centre), s.radius),
                colour,
            });
        }
        Ok(self)
    }

    /// The gripper's spheres with its target frame at `pose`.
    pub fn gripper(mut self, robot: &Robot, pose: DMat4, colour: [f64; 3]) -> Self {
        for (c, r) in robot.gripper_spheres(pose) {
            self.objects.push(Object {
                shape: Shape::Sphere(c, r),
                colour,
            });
        }
        self
    }

    fn hit(&self, ray: &Ray) -> Option<(Hit, [f64; 3])> {
        let mut best: Option<(Hit, [f64; 3])> = None;
        for o in &self.objects {
            let h = match &o.shape {
                Shape::Primitive(Primitive::Cuboid(c)) => raycast::cuboid(ray, c),
                Shape::Primitive(Primitive::Cylinder(c)) => raycast::cylinder(ray, c),
                Shape::Sphere(c, r) => raycast::sphere(ray, *c, *r),
            };
            if let Some(h) = h {
                if best.as_ref().is_none_or(|(b, _)| h.t < b.t) {
                    best = Some((h, o.colour));
                }
            }
        }
        best
    }

    /// Renders one view: Lambert shading from a key light and the camera, a
    /// faint floor grid at z = 0 where nothing else is hit, sky gradient behind.
    pub fn render(&self, camera: &Camera) -> image::RgbImage {
        let (w, h) = (camera.width, camera.height);
        let light = DVec3::new(-0.4, -0.6, 1.0).normalize();
        let pixels: Vec<[u8; 3]> = (0..w * h)
            .into_par_iter()
            .map(|i| {
                let ray = camera.ray((i % w) as f64, (i / w) as f64);
                let c = match self.hit(&ray) {
                    Some((hit, colour)) => {
                        let n = if hit.normal.dot(ray.dir) > 0.0 {
                            -hit.normal
                        } else {
                            hit.normal
                        };
                        let shade =
                            0.3 + 0.5 * n.dot(light).max(0.0) + 0.25 * n.dot(-ray.dir).max(0.0);
                        colour.map(|v| v * shade)
                    }
                    None => background(&ray),
                };
                c.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
            })
            .collect();
        image::RgbImage::from_fn(w, h, |x, y| image::Rgb(pixels[(y * w + x) as usize]))
    }
}

fn background(ray: &Ray) -> [f64; 3] {
    if ray.dir.z < -1e-6 {
        let t = -ray.origin.z / ray.dir.z;
        let p = ray.origin + ray.dir * t;
        let line = |v: f64| ((v * 10.0).rem_euclid(1.0) < 0.04) as u8 as f64;
        let fade = (-t / 6.0).exp();
        let g = 0.86 - 0.12 * line(p.x).max(line(p.y)) * fade;
        return [g, g, g * 0.98];
    }
    let s = 0.5 + 0.5 * ray.dir.z;
    [0.80 + 0.1 * s, 0.86 + 0.08 * s, 0.95]
}

/// Points drawn as `size`-pixel squares, nearest in front, over the sky and
/// floor background; colour by height (blue low, yellow high) so the shape reads.
pub fn splat_points(camera: &Camera, points: &[[f32; 3]], size: u32) -> image::RgbImage {
    let (w, h) = (camera.width, camera.height);
    let mut img = image::RgbImage::from_fn(w, h, |x, y| {
        let c = background(&camera.ray(x as f64, y as f64));
        image::Rgb(c.map(|v| (v.clamp(0.0, 1.0) * 255.0) as u8))
    });
    let mut zbuf = vec![f64::INFINITY; (w * h) as usize];
    for p in points {
        let world = DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        let Some((x, y, z)) = camera.project(world) else {
            continue;
        };
        let t = (world.z / 1.2).clamp(0.0, 1.0);
        let colour = image::Rgb([
            (40.0 + 200.0 * t) as u8,
            (90.0 + 120.0 * t) as u8,
            (220.0 - 180.0 * t) as u8,
        ]);
        for dy in 0..size {
            for dx in 0..size {
                let (px, py) = (x + dx, y + dy);
                if px < w && py < h {
                    let i = (py * w + px) as usize;
                    if z < zbuf[i] {
                        zbuf[i] = z;
                        img.put_pixel(px, py, colour);
                    }
                }
            }
        }
    }
    img
}

/// Views side by side in one image.
pub fn side_by_side(views: &[image::RgbImage]) -> image::RgbImage {
    let w: u32 = views.iter().map(|v| v.width()).sum();
    let h = views.iter().map(|v| v.height()).max().unwrap_or(0);
    let mut out = image::RgbImage::new(w, h);
    let mut x0 = 0;
    for v in views {
        for (x, y, p) in v.enumerate_pixels() {
            out.put_pixel(x0 + x, y, *p);
        }
        x0 += v.width();
    }
    out
}

/// Encodes a PNG and writes it atomically.
pub fn save_png(img: &image::RgbImage, path: &Path) -> Result<()> {
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .map_err(|e| Error::Format {
        what: format!("PNG {}", path.display()),
        message: e.to_string(),
    })?;
    crate::fsutil::write_atomic(path, &bytes)
}

/// The standard picture of a problem: the overview, and the front view for
/// cubbies (the top shelf hides them from above) or the top view for tables.
pub fn problem_picture(
    robot: &Robot,
    problem: &crate::scene::Problem,
    width: u32,
    height: u32,
) -> Result<image::RgbImage> {
    let pic = scene_picture(problem)
        .robot(robot, &problem.start, ROBOT)?
        .gripper(robot, problem.target.matrix(), TARGET);
    Ok(two_views(&pic, problem, width, height))
}

/// A problem's obstacles, tabletop objects in their own colours.
pub fn scene_picture(problem: &crate::scene::Problem) -> Picture {
    let tabletop = problem.env == Some(crate::scene::env::EnvKind::Tabletop);
    // On a tabletop the first two primitives are the tables; the rest are objects.
    Picture::default().obstacles_coloured(&problem.obstacles, |i| {
        if tabletop && i >= 2 {
            OBJECTS[i % OBJECTS.len()]
        } else {
            OBSTACLE
        }
    })
}

/// The overview beside the front view (cubbies: the top shelf hides them from
/// above) or the top view (tables).
pub fn two_views(
    pic: &Picture,
    problem: &crate::scene::Problem,
    width: u32,
    height: u32,
) -> image::RgbImage {
    let second = if problem.env == Some(crate::scene::env::EnvKind::Tabletop) {
        Camera::top(width, height)
    } else {
        Camera::front(width, height)
    };
    side_by_side(&[
        pic.render(&Camera::overview(width, height)),
        pic.render(&second),
    ])
}
