// adamw_finish.wgsl — grad_norm_finish (see adamw.wgsl).

@group(0) @binding(0) var<storage, read_write> partial: array<f32>;
@group(0) @binding(1) var<uniform> p: AdamWParams;

var<workgroup> red: array<f32, 256>;

@compute @workgroup_size(256)
fn grad_norm_finish(@builtin(local_invocation_id) lid: vec3<u32>) {
    var acc = 0.0;
    for (var k = lid.x; k < p.n_partials; k = k + 256u) {
        acc = acc + partial[k];
    }
    red[lid.x] = acc;
    workgroupBarrier();
    for (var s = 128u; s > 0u; s = s / 2u) {
        if (lid.x < s) {
            red[lid.x] = red[lid.x] + red[lid.x + s];
        }
        workgroupBarrier();
    }
    if (lid.x == 0u) {
        var scale = 1.0;
        if (p.max_norm > 0.0) {
            scale = min(1.0, p.max_norm / (sqrt(red[0]) + 1e-6));
        }
        partial[p.n_partials] = scale;
    }
}
