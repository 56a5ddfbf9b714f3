// self_collision.wgsl — clearance of each self-collision sphere to the spheres
// it is tested against (pairs from the sphere model, both directions).
//
// One invocation per (sphere i, configuration b); gid.x = i, gid.y = b:
//   out[b·n_spheres + i] = min over j in partners(i) of ‖c_i − c_j‖ − r_i − r_j
// (+3.4e38 when i has no partner). Partners are a CSR list: partner_start[i] ..
// partner_start[i+1] index into partners.
//
// Bindings: 0 spheres       storage read       vec4 [B·stride] (xyz centre, w radius), from place_points
//           1 partner_start storage read       u32 [n_spheres + 1]
//           2 partners      storage read       u32 [...]
//           3 out           storage read_write f32 [B, n_spheres]
//           4 p             uniform            SelfParams

struct SelfParams {
    batch: u32,
    n_spheres: u32,
    sphere_offset: u32,
    sphere_stride: u32,
}

@group(0) @binding(0) var<storage, read> spheres: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> partner_start: array<u32>;
@group(0) @binding(2) var<storage, read> partners: array<u32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;
@group(0) @binding(4) var<uniform> p: SelfParams;

@compute @workgroup_size(64)
fn self_clearance(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    let b = gid.y;
    if (i >= p.n_spheres || b >= p.batch) {
        return;
    }
    let base = p.sphere_offset + b * p.sphere_stride;
    let s = spheres[base + i];
    var best = 3.4e38;
    for (var k = partner_start[i]; k < partner_start[i + 1u]; k = k + 1u) {
        let t = spheres[base + partners[k]];
        best = min(best, distance(s.xyz, t.xyz) - s.w - t.w);
    }
    out[b * p.n_spheres + i] = best;
}
