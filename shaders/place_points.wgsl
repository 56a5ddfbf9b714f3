// place_points.wgsl — see fk.wgsl for the layout; this is its point-placement kernel.
//   out[out_offset + b·out_stride + i] = vec4(frames[b, frame_of[i]] · local[i].xyz, local[i].w)
// Grid: (⌈P/64⌉, B). Bindings: 0 local vec4 [P] · 1 frame_of u32 [P] · 2 frames vec4 [B, F, 3]
// · 3 out vec4 · 4 PlaceParams.

struct PlaceParams {
    batch: u32,
    n_points: u32,
    n_frames: u32,
    out_offset: u32,
    out_stride: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<storage, read> local_points: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> frame_of: array<u32>;
@group(0) @binding(2) var<storage, read> frames: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> out: array<vec4<f32>>;
@group(0) @binding(4) var<uniform> q: PlaceParams;

@compute @workgroup_size(64)
fn place_points(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    let b = gid.y;
    if (i >= q.n_points || b >= q.batch) {
        return;
    }
    let f = (b * q.n_frames + frame_of[i]) * 3u;
    let r0 = frames[f];
    let r1 = frames[f + 1u];
    let r2 = frames[f + 2u];
    let l = local_points[i];
    out[q.out_offset + b * q.out_stride + i] = vec4<f32>(
        dot(r0.xyz, l.xyz) + r0.w,
        dot(r1.xyz, l.xyz) + r1.w,
        dot(r2.xyz, l.xyz) + r2.w,
        l.w,
    );
}
