// tokens_assemble_backward.wgsl — point_tokens_backward (see tokens_backward.wgsl).

@group(0) @binding(0) var<storage, read> dtok: array<f32>;
@group(0) @binding(1) var<storage, read> q: array<f32>;
@group(0) @binding(2) var<storage, read_write> dconsts: array<f32>;
@group(0) @binding(3) var<uniform> p: TokBackParams;

@compute @workgroup_size(64)
fn point_tokens_backward(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    let r = gid.y;
    if (c >= p.width || r >= 3u + p.joints) {
        return;
    }
    let t = p.points;
    let row = (t + 2u) * p.width;
    var acc = 0.0;
    for (var b = 0u; b < p.batch; b = b + 1u) {
        if (r == 0u) {
            for (var k = 0u; k < t; k = k + 1u) {
                acc = acc + dtok[b * row + k * p.width + c];
            }
        } else if (r == 1u) {
            acc = acc + dtok[b * row + (t + 1u) * p.width + c];
        } else if (r == 2u) {
            acc = acc + dtok[b * row + t * p.width + c];
        } else {
            acc = acc + q[b * p.joints + (r - 3u)] * dtok[b * row + t * p.width + c];
        }
    }
    dconsts[r * p.width + c] = dconsts[r * p.width + c] + acc;
}
