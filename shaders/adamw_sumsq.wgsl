// adamw_sumsq.wgsl — grad_sumsq (see adamw.wgsl).

@group(0) @binding(0) var<storage, read> grad: array<f32>;
@group(0) @binding(1) var<storage, read_write> partial: array<f32>;
@group(0) @binding(2) var<uniform> p: AdamWParams;

var<workgroup> red: array<f32, 256>;

@compute @workgroup_size(256)
fn grad_sumsq(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
              @builtin(num_workgroups) nwg: vec3<u32>) {
    var acc = 0.0;
    for (var i = wid.x * 256u + lid.x; i < p.n; i = i + nwg.x * 256u) {
        let g = grad[i];
        acc = acc + g * g;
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
        partial[p.partial_offset + wid.x] = red[0];
    }
}
