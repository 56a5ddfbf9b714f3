// depth.wgsl — a depth camera on the GPU (spec-world §6): ray-cast the scene
// primitives and the robot's spheres, then back-project (Primitive from
// sdf_common.wgsl).
//
// Camera b: world ← camera rows (x right, y down, z forward) and intrinsics
// (fx, fy, cx, cy). Pixel (u, v)'s ray is R · ((u − cx)/fx, (v − cy)/fy, 1)
// from the camera origin; a hit at parameter s along that unnormalised ray
// has depth z = s (the optical-axis distance).
//
// depth_render: one invocation per (pixel, camera): gid.x = v·W + u, gid.y = b.
//   The nearest hit over the primitives of scene b and (unless the view leaves
//   the robot out) the spheres of view b;
//   depth[b, pixel] = z (0 for none or beyond max_depth), seg = 0 none,
//   1 scene, 2 robot.
//   Bindings: 0 cams Cam [B] · 1 prims Primitive [B, M] · 2 spheres vec4 [B, S]
//             (world centre, radius) · 3 depth f32 [B, H·W] · 4 seg u32 [B, H·W]
//             · 5 p DepthParams
//
// depth_points: one invocation per (pixel, camera). For seg = 1 (the robot is
//   masked out, but it occluded what lies behind it) and 0 < z ≤ max_depth:
//   the world point T · z·((u − cx)/fx, (v − cy)/fy, 1), kept if inside the
//   bounds; points[b, pixel] = (x, y, z, 1), else (0, 0, 0, 0).
//   Bindings: 0 cams · 1 depth · 2 seg · 3 points vec4 [B, H·W] · 4 p DepthParams
//
// depth_mask: for a real camera, which has no segmentation: a point within
//   robot_margin of any robot sphere (at the view's configuration) is the
//   robot and is dropped (w = 0). One invocation per (pixel, camera).
//   Bindings: 0 spheres vec4 [B, S] · 1 points vec4 [B, H·W] · 2 p DepthParams

struct Cam {
    r0: vec4<f32>,
    r1: vec4<f32>,
    r2: vec4<f32>,
    k: vec4<f32>,        // fx, fy, cx, cy
    opts: vec4<u32>,     // x: 1 = the robot is in the picture
}

struct DepthParams {
    batch: u32,
    width: u32,
    height: u32,
    max_prims: u32,
    n_spheres: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
    max_depth: f32,
    robot_margin: f32,   // depth_mask: points this close to a robot sphere are the robot
    _pad4: f32,
    _pad5: f32,
    lo: vec4<f32>,       // crop bounds (xyz)
    hi: vec4<f32>,
}

const NO_HIT: f32 = 3.4e38;

fn pixel_ray(c: Cam, u: u32, v: u32) -> vec3<f32> {
    let d = vec3<f32>((f32(u) - c.k.z) / c.k.x, (f32(v) - c.k.w) / c.k.y, 1.0);
    return vec3<f32>(dot(c.r0.xyz, d), dot(c.r1.xyz, d), dot(c.r2.xyz, d));
}

fn cam_origin(c: Cam) -> vec3<f32> {
    return vec3<f32>(c.r0.w, c.r1.w, c.r2.w);
}

// The first s ≥ 0 where o + s·d enters (or, from inside, leaves) primitive q.
fn primitive_hit(q: Primitive, o: vec3<f32>, d: vec3<f32>) -> f32 {
    let e = o - q.centre.xyz;
    let lo = vec3<f32>(dot(q.inv0.xyz, e), dot(q.inv1.xyz, e), dot(q.inv2.xyz, e));
    let ld = vec3<f32>(dot(q.inv0.xyz, d), dot(q.inv1.xyz, d), dot(q.inv2.xyz, d));
    if (q.info.x == 1u) {
        var t0 = -NO_HIT;
        var t1 = NO_HIT;
        for (var i = 0u; i < 3u; i = i + 1u) {
            let h = q.size[i];
            if (abs(ld[i]) < 1e-12) {
                if (abs(lo[i]) > h) {
                    return NO_HIT;
                }
                continue;
            }
            var a = (-h - lo[i]) / ld[i];
            var b = (h - lo[i]) / ld[i];
            if (a > b) {
                let s = a;
                a = b;
                b = s;
            }
            t0 = max(t0, a);
            t1 = min(t1, b);
        }
        if (t0 > t1 || t1 < 0.0) {
            return NO_HIT;
        }
        return select(t1, t0, t0 >= 0.0);
    }
    // Cylinder along local z: the side and the two caps.
    let r = q.size.x;
    let hh = q.size.y;
    var best = NO_HIT;
    let a = ld.x * ld.x + ld.y * ld.y;
    if (a > 1e-12) {
        let b = 2.0 * (lo.x * ld.x + lo.y * ld.y);
        let c = lo.x * lo.x + lo.y * lo.y - r * r;
        let disc = b * b - 4.0 * a * c;
        if (disc >= 0.0) {
            let sq = sqrt(disc);
            for (var k = 0u; k < 2u; k = k + 1u) {
                let t = (-b + select(-sq, sq, k == 1u)) / (2.0 * a);
                let z = lo.z + t * ld.z;
                if (t >= 0.0 && abs(z) <= hh) {
                    best = min(best, t);
                }
            }
        }
    }
    if (abs(ld.z) > 1e-12) {
        for (var k = 0u; k < 2u; k = k + 1u) {
            let z = select(-hh, hh, k == 1u);
            let t = (z - lo.z) / ld.z;
            let x = lo.x + t * ld.x;
            let y = lo.y + t * ld.y;
            if (t >= 0.0 && x * x + y * y <= r * r) {
                best = min(best, t);
            }
        }
    }
    return best;
}

fn sphere_hit(centre: vec3<f32>, radius: f32, o: vec3<f32>, d: vec3<f32>) -> f32 {
    let oc = o - centre;
    let a = dot(d, d);
    let b = dot(oc, d);
    let c = dot(oc, oc) - radius * radius;
    let disc = b * b - a * c;
    if (disc < 0.0) {
        return NO_HIT;
    }
    let sq = sqrt(disc);
    let t0 = (-b - sq) / a;
    let t1 = (-b + sq) / a;
    if (t0 >= 0.0) {
        return t0;
    }
    if (t1 >= 0.0) {
        return t1;
    }
    return NO_HIT;
}
