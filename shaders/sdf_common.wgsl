// sdf_common.wgsl — the primitive layout and signed distances shared by
// sdf.wgsl (clearances) and hinge.wgsl (the ROPE correction loss).
//
// primitive_sdf(q, x): signed distance of x to primitive q (negative inside).
// primitive_sdf_grad(q, x): (∇sdf, sdf) — the gradient in world axes, exact
//   wherever the distance is differentiable: outside, the direction from the
//   nearest surface point; inside, the normal of the nearest face (cuboid) or
//   of the side or cap (cylinder).

struct Primitive {
    centre: vec4<f32>,   // xyz
    size: vec4<f32>,     // cuboid: half extents; cylinder: (radius, half height, 0)
    inv0: vec4<f32>,     // rows of Rᵀ (world → local rotation)
    inv1: vec4<f32>,
    inv2: vec4<f32>,
    info: vec4<u32>,     // x = kind: 0 none (padding), 1 cuboid, 2 cylinder
}

const FAR: f32 = 3.4e38;

fn primitive_sdf(q: Primitive, x: vec3<f32>) -> f32 {
    let d = x - q.centre.xyz;
    let u = vec3<f32>(dot(q.inv0.xyz, d), dot(q.inv1.xyz, d), dot(q.inv2.xyz, d));
    if (q.info.x == 1u) {
        let e = abs(u) - q.size.xyz;
        return length(max(e, vec3<f32>(0.0))) + min(max(e.x, max(e.y, e.z)), 0.0);
    }
    let e = vec2<f32>(length(u.xy) - q.size.x, abs(u.z) - q.size.y);
    return length(max(e, vec2<f32>(0.0))) + min(max(e.x, e.y), 0.0);
}


// Local offset u = Rᵀ (x − centre) and back: a local vector g in world axes is
// g.x·col0(R) + … and the columns of R are the rows of Rᵀ stored in inv0..2.
fn to_world(q: Primitive, g: vec3<f32>) -> vec3<f32> {
    return g.x * q.inv0.xyz + g.y * q.inv1.xyz + g.z * q.inv2.xyz;
}

fn sign_of(v: f32) -> f32 {
    return select(-1.0, 1.0, v >= 0.0);
}

fn primitive_sdf_grad(q: Primitive, x: vec3<f32>) -> vec4<f32> {
    let d = x - q.centre.xyz;
    let u = vec3<f32>(dot(q.inv0.xyz, d), dot(q.inv1.xyz, d), dot(q.inv2.xyz, d));
    if (q.info.x == 1u) {
        let e = abs(u) - q.size.xyz;
        let s = vec3<f32>(sign_of(u.x), sign_of(u.y), sign_of(u.z));
        let outside = max(e, vec3<f32>(0.0));
        let len = length(outside);
        if (len > 0.0) {
            return vec4<f32>(to_world(q, s * outside / len), len);
        }
        // Inside: the face nearest (largest e).
        var g = vec3<f32>(s.x, 0.0, 0.0);
        var m = e.x;
        if (e.y > m) {
            g = vec3<f32>(0.0, s.y, 0.0);
            m = e.y;
        }
        if (e.z > m) {
            g = vec3<f32>(0.0, 0.0, s.z);
            m = e.z;
        }
        return vec4<f32>(to_world(q, g), m);
    }
    let rho = length(u.xy);
    let radial = select(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(u.x / rho, u.y / rho, 0.0), rho > 0.0);
    let axial = vec3<f32>(0.0, 0.0, sign_of(u.z));
    let e = vec2<f32>(rho - q.size.x, abs(u.z) - q.size.y);
    let outside = max(e, vec2<f32>(0.0));
    let len = length(outside);
    if (len > 0.0) {
        return vec4<f32>(to_world(q, (outside.x * radial + outside.y * axial) / len), len);
    }
    if (e.x > e.y) {
        return vec4<f32>(to_world(q, radial), e.x);
    }
    return vec4<f32>(to_world(q, axial), e.y);
}
