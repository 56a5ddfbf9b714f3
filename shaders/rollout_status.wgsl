// rollout_status.wgsl — status (see rollout.wgsl).

@group(0) @binding(0) var<storage, read> frames: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> targets: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> flags: array<u32>;
@group(0) @binding(3) var<storage, read> cand: array<f32>;
@group(0) @binding(4) var<storage, read_write> qn: array<f32>;
@group(0) @binding(5) var<storage, read_write> status: array<Status>;
@group(0) @binding(6) var<uniform> p: Params;

fn reaches(b: u32) -> bool {
    let f = (b * p.n_frames + p.target_frame) * 3u;
    let t = b * 3u;
    let e = vec3<f32>(frames[f].w, frames[f + 1u].w, frames[f + 2u].w)
        - vec3<f32>(targets[t].w, targets[t + 1u].w, targets[t + 2u].w);
    // tr(R_e R_tᵀ) = Σ_ij Re_ij Rt_ij: the rows' dot products.
    let tr = dot(frames[f].xyz, targets[t].xyz) + dot(frames[f + 1u].xyz, targets[t + 1u].xyz)
        + dot(frames[f + 2u].xyz, targets[t + 2u].xyz);
    let ang = degrees(acos(clamp((tr - 1.0) / 2.0, -1.0, 1.0)));
    return length(e) < p.pos_tol && abs(ang) < p.ang_tol_deg;
}

@compute @workgroup_size(64)
fn rollout_status(@builtin(global_invocation_id) gid: vec3<u32>) {
    let b = gid.x;
    if (b >= p.batch) {
        return;
    }
    var st = status[b];
    if (p.mode == 1u && st.running == 0u) {
        return;
    }
    if (p.initial == 0u) {
        st.steps = min(st.steps + 1u, p.traj_len - 1u);
    }
    let t = st.steps;
    let scene = flags[b] != 0u;
    let self_hit = flags[p.batch + b] != 0u;
    let reached = reaches(b);
    var commit = p.initial == 0u;
    if (p.mode == 0u) {
        if (st.first_reach == NONE) {
            if (scene) {
                st.scene_hit = 1u;
                if (st.first_scene == NONE) {
                    st.first_scene = t;
                }
            }
            if (self_hit) {
                st.self_hit = 1u;
            }
            if (reached) {
                st.first_reach = t;
            }
        }
    } else {
        if (scene) {
            st.scene_hit = 1u;
            st.first_scene = t;
            st.running = 0u;
            commit = false;
        } else if (reached) {
            st.first_reach = t;
            st.running = 0u;
        }
        if (self_hit) {
            st.self_hit = 1u;
        }
    }
    if (commit) {
        for (var j = 0u; j < p.dof; j = j + 1u) {
            qn[b * p.dof + j] = cand[b * p.dof + j];
        }
    }
    status[b] = st;
}
