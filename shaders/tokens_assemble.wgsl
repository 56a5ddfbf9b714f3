// tokens_assemble.wgsl — point_tokens (see tokens.wgsl).

@group(0) @binding(1) var<storage, read> feat: array<f32>;
@group(0) @binding(2) var<storage, read> pos: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> q: array<f32>;
@group(0) @binding(4) var<storage, read> consts: array<f32>;
@group(0) @binding(5) var<storage, read> bounds: array<f32>;
@group(0) @binding(6) var<storage, read_write> tok: array<f32>;

const PI: f32 = 3.14159265358979;

@compute @workgroup_size(64)
fn point_tokens(@builtin(global_invocation_id) gid: vec3<u32>) {
    let d = p.width;
    let t_count = p.points;
    let e = gid.x;
    let b = gid.y;
    if (e >= (t_count + 2u) * d || b >= p.batch) {
        return;
    }
    let t = e / d;
    let c = e % d;
    let out = (b * (t_count + 2u) + t) * d + c;
    if (t == t_count + 1u) {
        tok[out] = consts[d + c];
        return;
    }
    if (t == t_count) {
        var acc = consts[2u * d + c];
        for (var k = 0u; k < p.joints; k = k + 1u) {
            acc = acc + q[b * p.joints + k] * consts[(3u + k) * d + c];
        }
        tok[out] = acc;
        return;
    }
    let two_f = 2u * p.frequencies;
    let coord = c / two_f;
    let f = (c % two_f) / 2u;
    let x = pos[b * t_count + t][coord];
    let lo = bounds[coord];
    let hi = bounds[3u + coord];
    let u = 2.0 * PI * ((x - lo) / (hi - lo) - 0.5);
    let a = u * PI / pow(10000.0, f32(f) / f32(p.frequencies));
    var pe = sin(a);
    if ((c % two_f) % 2u == 1u) {
        pe = cos(a);
    }
    tok[out] = feat[(b * t_count + t) * d + c] + (pe + consts[c]);
}
