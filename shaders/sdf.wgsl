// sdf.wgsl — signed distance of points to batched scenes of primitives.
//
// points_sdf: one invocation per (point i, configuration b); gid.x = i, gid.y = b.
//   out[b·n_points + i] = min over primitives m of scene s = b / configs_per_scene of
//   sdf_m(points[point_offset + b·point_stride + i].xyz) − points[…].w
// (w is a sphere's radius, 0 for a plain point, so out is the clearance).
// Padding primitives (kind 0) are skipped; with none left the result is +3.4e38.
//
// Bindings: 0 prims  storage read       Primitive [n_scenes, max_prims]
//           1 points storage read       vec4 [...]
//           2 out    storage read_write f32 [B, n_points]
//           3 p      uniform            SdfParams (mirrors src/scene/collision.rs)
// Primitive, primitive_sdf and FAR come from sdf_common.wgsl.

struct SdfParams {
    batch: u32,
    n_points: u32,
    max_prims: u32,
    configs_per_scene: u32,
    point_offset: u32,
    point_stride: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<storage, read> prims: array<Primitive>;
@group(0) @binding(1) var<storage, read> points: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;
@group(0) @binding(3) var<uniform> p: SdfParams;

@compute @workgroup_size(64)
fn points_sdf(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    let b = gid.y;
    if (i >= p.n_points || b >= p.batch) {
        return;
    }
    let pt = points[p.point_offset + b * p.point_stride + i];
    let base = (b / p.configs_per_scene) * p.max_prims;
    var best = FAR;
    for (var m = 0u; m < p.max_prims; m = m + 1u) {
        let q = prims[base + m];
        if (q.info.x != 0u) {
            best = min(best, primitive_sdf(q, pt.xyz));
        }
    }
    if (best < FAR) {
        best = best - pt.w;
    }
    out[b * p.n_points + i] = best;
}
