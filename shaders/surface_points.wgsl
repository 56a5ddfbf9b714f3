// surface_points.wgsl — fresh obstacle surface points for every training
// sample (spec-world §3.4), written straight into the sample's cloud.
//
// One invocation per (point p < n_points, example b). Primitive m of scene b
// takes points offsets[b, m] … offsets[b, m + 1] − 1 (the host allocates them
// by surface area, as the released code). Random numbers u_k =
// uniform01(seed, (b·n_points + p)·8 + k) (hash.wgsl). Cuboid (half extents
// h): a face by area (weights h_y·h_z, h_x·h_z, h_x·h_y), u = (2u₀−1, 2u₁−1,
// 2u₂−1)⊙h with the face's coordinate set to ±h (sign by u₄). Cylinder (r,
// half height a): pick = u₃·A, A = 2πr·2a + 2πr²; the bottom cap if pick <
// πr², the top if pick ≥ A − πr² (radius u₁·r, centre-heavy as released),
// else the side at height (2u₂−1)·a; angle (2u₀−1)π. World = R·u + c.
// out[offset + b·stride + p] = (world, label).
// Bindings: 0 prims Primitive [B, M] · 1 offsets u32 [B, M + 1]
//   · 2 out vec4 · 3 p SurfaceParams

struct SurfaceParams {
    batch: u32,
    max_prims: u32,
    n_points: u32,
    offset: u32,
    stride: u32,
    seed: u32,
    label: f32,
    _pad: u32,
}

@group(0) @binding(0) var<storage, read> prims: array<Primitive>;
@group(0) @binding(1) var<storage, read> offsets: array<u32>;
@group(0) @binding(2) var<storage, read_write> out: array<vec4<f32>>;
@group(0) @binding(3) var<uniform> p: SurfaceParams;

const PI: f32 = 3.14159265358979;

@compute @workgroup_size(64)
fn surface_points(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    let b = gid.y;
    if (i >= p.n_points || b >= p.batch) {
        return;
    }
    let o = b * (p.max_prims + 1u);
    var m = 0u;
    while (m + 1u < p.max_prims && offsets[o + m + 1u] <= i) {
        m = m + 1u;
    }
    let q = prims[b * p.max_prims + m];
    let base = (b * p.n_points + i) * 8u;
    let u0 = uniform01(p.seed, base);
    let u1 = uniform01(p.seed, base + 1u);
    let u2 = uniform01(p.seed, base + 2u);
    let u3 = uniform01(p.seed, base + 3u);
    let u4 = uniform01(p.seed, base + 4u);
    var u = vec3<f32>(0.0);
    if (q.info.x == 1u) {
        let h = q.size.xyz;
        u = vec3<f32>(2.0 * u0 - 1.0, 2.0 * u1 - 1.0, 2.0 * u2 - 1.0) * h;
        let w = vec3<f32>(h.y * h.z, h.x * h.z, h.x * h.y);
        let pick = u3 * (w.x + w.y + w.z);
        let sign = select(-1.0, 1.0, u4 < 0.5);
        if (pick < w.x) {
            u.x = sign * h.x;
        } else if (pick < w.x + w.y) {
            u.y = sign * h.y;
        } else {
            u.z = sign * h.z;
        }
    } else {
        let r = q.size.x;
        let a = q.size.y;
        let cap = PI * r * r;
        let total = 2.0 * PI * r * (2.0 * a) + 2.0 * cap;
        let pick = u3 * total;
        let angle = (2.0 * u0 - 1.0) * PI;
        if (pick < cap || pick >= total - cap) {
            let z = select(a, -a, pick < cap);
            let rho = u1 * r;
            u = vec3<f32>(rho * cos(angle), rho * sin(angle), z);
        } else {
            u = vec3<f32>(r * cos(angle), r * sin(angle), (2.0 * u2 - 1.0) * a);
        }
    }
    out[p.offset + b * p.stride + i] = vec4<f32>(to_world(q, u) + q.centre.xyz, p.label);
}
