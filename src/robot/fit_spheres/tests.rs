//! Unit tests of the sphere fit: cover and bound per shape, meshes, errors,
//! the YAML.

use std::path::{Path, PathBuf};

use glam::{DVec2, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{fit_spheres, SphereFit};
use crate::error::Error;

/// A scratch folder, removed when dropped (also when the test fails).
struct Scratch(PathBuf);
impl Scratch {
    fn new(name: &str) -> Scratch {
        let p =
            std::env::temp_dir().join(format!("avoid-fit-spheres-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        Scratch(p)
    }
}
impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn one_link(collisions: &[&str]) -> String {
    let c: String = collisions
        .iter()
        .map(|c| format!("<collision>{c}</collision>"))
        .collect();
    format!(r#"<robot name="t"><link name="a">{c}</link></robot>"#)
}

fn assert_holds(fit: &SphereFit) {
    assert!(fit.coverage_points > 0);
    assert_eq!(fit.uncovered_points, 0, "worst gap {}", fit.worst_gap);
    assert!(fit.worst_gap <= 1e-12, "{}", fit.worst_gap);
    assert!(
        fit.protrusion_bound <= fit.max_error,
        "bound {} > {}",
        fit.protrusion_bound,
        fit.max_error
    );
    assert!(fit.max_protrusion <= fit.protrusion_bound + 1e-12);
    assert!(fit.holds());
}

/// The test's own check, not the fit's: `n` seeded points from `point`
/// (link frame) lie in some sphere; sphere surface points lie within
/// `max_error` of the shape by the test's own signed distance `sdf`
/// (link frame).
fn check_independently(
    fit: &SphereFit,
    seed: u64,
    n: usize,
    point: impl Fn(&mut ChaCha8Rng) -> DVec3,
    sdf: impl Fn(DVec3) -> f64,
) {
    let spheres = &fit.links[0].spheres;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for _ in 0..n {
        let p = point(&mut rng);
        let covered = spheres
            .iter()
            .any(|s| (p - DVec3::from(s.center)).length() <= s.radius + 1e-12);
        assert!(covered, "{p} not covered");
    }
    for s in spheres {
        for _ in 0..64 {
            let u = DVec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            )
            .normalize_or(DVec3::Z);
            let q = DVec3::from(s.center) + s.radius * u;
            assert!(
                sdf(q) <= fit.max_error + 1e-12,
                "sphere {s:?} reaches {}",
                sdf(q)
            );
        }
    }
}

#[test]
fn a_box_is_covered_within_the_bound() {
    let urdf = one_link(&[r#"<geometry><box size="0.3 0.1 0.05"/></geometry>"#]);
    let fit = fit_spheres(&urdf, Path::new("."), 0.01).unwrap();
    assert_holds(&fit);
    let h = DVec3::new(0.15, 0.05, 0.025);
    check_independently(
        &fit,
        1,
        3000,
        |rng| {
            // Face points, then pushed onto the nearest face.
            let p = DVec3::new(
                rng.random_range(-h.x..h.x),
                rng.random_range(-h.y..h.y),
                rng.random_range(-h.z..h.z),
            );
            let k = rng.random_range(0..3);
            let mut q = p;
            q[k] = h[k].copysign(p[k]);
            q
        },
        |p| {
            let q = p.abs() - h;
            q.max(DVec3::ZERO).length() + q.max_element().min(0.0)
        },
    );
    let n = fit.sphere_count();
    assert!(n < 120, "{n} spheres for one box");
}

#[test]
fn a_cylinder_sphere_and_capsule_are_covered_within_the_bound() {
    for (g, max_n) in [
        (r#"<cylinder radius="0.05" length="0.3"/>"#, 120),
        (r#"<sphere radius="0.07"/>"#, 1),
        (r#"<capsule radius="0.04" length="0.2"/>"#, 60),
    ] {
        let urdf = one_link(&[&format!("<geometry>{g}</geometry>")]);
        let fit = fit_spheres(&urdf, Path::new("."), 0.01).unwrap();
        assert_holds(&fit);
        assert!(fit.sphere_count() <= max_n, "{g}: {}", fit.sphere_count());
    }
    let urdf = one_link(&[r#"<geometry><cylinder radius="0.05" length="0.3"/></geometry>"#]);
    let fit = fit_spheres(&urdf, Path::new("."), 0.01).unwrap();
    check_independently(
        &fit,
        2,
        3000,
        |rng| {
            let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            match rng.random_range(0..3) {
                0 => DVec3::new(
                    0.05 * phi.cos(),
                    0.05 * phi.sin(),
                    rng.random_range(-0.15..0.15),
                ),
                1 => DVec3::new(0.05 * phi.cos(), 0.05 * phi.sin(), 0.15),
                _ => {
                    let r = 0.05 * rng.random::<f64>().sqrt();
                    DVec3::new(r * phi.cos(), r * phi.sin(), -0.15)
                }
            }
        },
        |p| {
            let d = DVec2::new(p.truncate().length() - 0.05, p.z.abs() - 0.15);
            d.max(DVec2::ZERO).length() + d.max_element().min(0.0)
        },
    );
}

#[test]
fn an_offset_rotated_origin_places_the_spheres_in_the_link_frame() {
    let (xyz, rpy) = (DVec3::new(0.2, -0.1, 0.3), [0.4, -0.7, 1.1]);
    let urdf = one_link(&[&format!(
        r#"<origin xyz="{} {} {}" rpy="{} {} {}"/><geometry><box size="0.12 0.08 0.2"/></geometry>"#,
        xyz.x, xyz.y, xyz.z, rpy[0], rpy[1], rpy[2]
    )]);
    let fit = fit_spheres(&urdf, Path::new("."), 0.015).unwrap();
    assert_holds(&fit);
    // The test's own pose: R = Rz(yaw)·Ry(pitch)·Rx(roll).
    let rot = glam::DMat3::from_rotation_z(rpy[2])
        * glam::DMat3::from_rotation_y(rpy[1])
        * glam::DMat3::from_rotation_x(rpy[0]);
    let h = DVec3::new(0.06, 0.04, 0.1);
    check_independently(
        &fit,
        3,
        3000,
        |rng| {
            let mut q = DVec3::new(
                rng.random_range(-h.x..h.x),
                rng.random_range(-h.y..h.y),
                rng.random_range(-h.z..h.z),
            );
            let k = rng.random_range(0..3);
            q[k] = h[k].copysign(q[k]);
            rot * q + xyz
        },
        |p| {
            let q = (rot.transpose() * (p - xyz)).abs() - h;
            q.max(DVec3::ZERO).length() + q.max_element().min(0.0)
        },
    );
}

/// A cube of edge `a` centred at `c`, as 12 outward triangles.
fn cube(a: f64, c: DVec3) -> Vec<[DVec3; 3]> {
    let v = |i: usize| {
        c + 0.5
            * a
            * DVec3::new(
                if i & 1 == 1 { 1.0 } else { -1.0 },
                if i & 2 == 2 { 1.0 } else { -1.0 },
                if i & 4 == 4 { 1.0 } else { -1.0 },
            )
    };
    let quads = [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    quads
        .iter()
        .flat_map(|q| [[v(q[0]), v(q[1]), v(q[2])], [v(q[0]), v(q[2]), v(q[3])]])
        .collect()
}

fn binary_stl(tris: &[[DVec3; 3]]) -> Vec<u8> {
    let mut b = vec![0u8; 80];
    b.extend((tris.len() as u32).to_le_bytes());
    for t in tris {
        b.extend([0f32; 3].iter().flat_map(|x| x.to_le_bytes()));
        for v in t {
            for x in [v.x, v.y, v.z] {
                b.extend((x as f32).to_le_bytes());
            }
        }
        b.extend([0u8; 2]);
    }
    b
}

fn ascii_stl(tris: &[[DVec3; 3]]) -> String {
    let mut s = String::from("solid cube\n");
    for t in tris {
        s.push_str("  facet normal 0 0 0\n    outer loop\n");
        for v in t {
            s.push_str(&format!("      vertex {} {} {}\n", v.x, v.y, v.z));
        }
        s.push_str("    endloop\n  endfacet\n");
    }
    s.push_str("endsolid cube\n");
    s
}

#[test]
fn stl_meshes_binary_and_ascii_are_read_relative_to_the_urdf_and_covered() {
    let dir = Scratch::new("stl");
    let c = DVec3::new(0.01, -0.02, 0.03);
    // Exactly representable in f32, so both files hold the same cube.
    let tris = cube(0.125, DVec3::new(0.0, 0.0, 0.0));
    std::fs::create_dir_all(dir.0.join("meshes")).unwrap();
    std::fs::write(dir.0.join("meshes/cube.stl"), binary_stl(&tris)).unwrap();
    std::fs::write(dir.0.join("meshes/cube_ascii.STL"), ascii_stl(&tris)).unwrap();
    let mut fits = Vec::new();
    for file in ["meshes/cube.stl", "package://robot/meshes/cube_ascii.STL"] {
        let urdf = one_link(&[&format!(
            r#"<origin xyz="{} {} {}"/><geometry><mesh filename="{file}" scale="1 1 2"/></geometry>"#,
            c.x, c.y, c.z
        )]);
        let fit = fit_spheres(&urdf, &dir.0, 0.01).unwrap();
        assert_holds(&fit);
        // The box the scaled cube is: 0.125 × 0.125 × 0.25 about c.
        let h = DVec3::new(0.0625, 0.0625, 0.125);
        check_independently(
            &fit,
            4,
            2000,
            |rng| {
                let mut q = DVec3::new(
                    rng.random_range(-h.x..h.x),
                    rng.random_range(-h.y..h.y),
                    rng.random_range(-h.z..h.z),
                );
                let k = rng.random_range(0..3);
                q[k] = h[k].copysign(q[k]);
                q + c
            },
            |p| {
                let q = (p - c).abs() - h;
                q.max(DVec3::ZERO).length() + q.max_element().min(0.0)
            },
        );
        fits.push(fit.to_curobo_yaml());
    }
    assert_eq!(
        fits[0], fits[1],
        "binary and ASCII STL of one cube fit alike"
    );

    // An open mesh (the cube less one face) has no inside: covered from its surface.
    std::fs::write(dir.0.join("open.stl"), ascii_stl(&tris[2..])).unwrap();
    let urdf = one_link(&[r#"<geometry><mesh filename="open.stl"/></geometry>"#]);
    let fit = fit_spheres(&urdf, &dir.0, 0.02).unwrap();
    assert_holds(&fit);
}

#[test]
fn a_missing_or_unsupported_mesh_is_a_typed_error_naming_it() {
    let dir = Scratch::new("bad-mesh");
    let fit = |file: &str| {
        let urdf = one_link(&[&format!(
            r#"<geometry><mesh filename="{file}"/></geometry>"#
        )]);
        fit_spheres(&urdf, &dir.0, 0.01)
    };
    match fit("nowhere.stl") {
        Err(Error::Io { path, .. }) => assert!(path.ends_with("nowhere.stl"), "{path:?}"),
        other => panic!("{other:?}"),
    }
    std::fs::write(dir.0.join("arm.dae"), "<COLLADA/>").unwrap();
    match fit("arm.dae") {
        Err(Error::Format { what, message }) => {
            assert!(
                what.ends_with("arm.dae") && message.contains("STL"),
                "{what}: {message}"
            )
        }
        other => panic!("{other:?}"),
    }
    std::fs::write(dir.0.join("junk.stl"), [7u8; 100]).unwrap();
    match fit("junk.stl") {
        Err(Error::Format { what, message }) => {
            assert!(
                what.ends_with("junk.stl") && message.contains("not an STL"),
                "{message}"
            )
        }
        other => panic!("{other:?}"),
    }
    std::fs::write(
        dir.0.join("short.stl"),
        "solid x\n vertex 0 0 0\n vertex 1 0 0\nendsolid",
    )
    .unwrap();
    assert!(matches!(fit("short.stl"), Err(Error::Format { .. })));
}

#[test]
fn bad_bounds_and_sizes_are_refused() {
    let urdf = one_link(&[r#"<geometry><box size="0.1 0.1 0.1"/></geometry>"#]);
    for e in [0.0, -0.01, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            fit_spheres(&urdf, Path::new("."), e),
            Err(Error::InvalidArgument { .. })
        ));
    }
    // A big box at a tiny bound would need millions of samples.
    let big = one_link(&[r#"<geometry><box size="2 2 2"/></geometry>"#]);
    assert!(matches!(
        fit_spheres(&big, Path::new("."), 0.001),
        Err(Error::InvalidArgument { .. })
    ));
    let flat = one_link(&[r#"<geometry><box size="0.1 0 0.1"/></geometry>"#]);
    assert!(matches!(
        fit_spheres(&flat, Path::new("."), 0.01),
        Err(Error::Format { .. })
    ));
}

#[test]
fn the_yaml_is_curobo_format_and_reads_back_exactly() {
    let urdf = r#"<robot name="t"><link name="a"><collision><geometry><cylinder radius="0.03" length="0.1"/></geometry></collision></link>
            <link name="nothing"/>
            <link name="b"><collision><origin xyz="0.1 0 0"/><geometry><sphere radius="0.02"/></geometry></collision></link>
            <joint name="j" type="fixed"><parent link="a"/><child link="nothing"/></joint>
            <joint name="k" type="fixed"><parent link="a"/><child link="b"/></joint></robot>"#;
    let fit = fit_spheres(urdf, Path::new("."), 0.01).unwrap();
    assert_holds(&fit);
    let yaml = fit.to_curobo_yaml();
    assert_eq!(
        yaml,
        fit_spheres(urdf, Path::new("."), 0.01)
            .unwrap()
            .to_curobo_yaml()
    );
    let v: serde_yaml::Value = serde_yaml::from_str(&yaml).unwrap();
    let links = v["collision_spheres"].as_mapping().unwrap();
    assert_eq!(
        links.len(),
        2,
        "links without collision geometry are left out"
    );
    for l in &fit.links {
        let read = links[l.link.as_str()].as_sequence().unwrap();
        assert_eq!(read.len(), l.spheres.len());
        for (r, s) in read.iter().zip(&l.spheres) {
            let c: Vec<f64> = r["center"]
                .as_sequence()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            assert_eq!(c, s.center.to_vec());
            assert_eq!(r["radius"].as_f64().unwrap(), s.radius);
        }
    }
    assert_eq!(fit.links[1].spheres[0].center, [0.1, 0.0, 0.0]);
}

#[test]
fn the_ur5e_urdf_is_covered_within_the_bound() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/ur5e");
    let text = std::fs::read_to_string(dir.join("ur5e.urdf")).unwrap();
    for e in [0.01, 0.03] {
        let fit = fit_spheres(&text, &dir, e).unwrap();
        assert_holds(&fit);
        assert_eq!(fit.links.len(), 7, "every link but tool0 has geometry");
    }
}
