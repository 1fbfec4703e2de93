// --- rootpreview ---
// Appended to the preview module for bakes with extracted root motion only (bv_root_motion exists
// there): each instance walks along its clip's curve. The motion at clip time t is the curve of
// the current loop (bv_root_motion) after the n = floor(t / period) loops completed, each the
// clip's displacement Δ, composed as bonevat.decode.root_loops / evaluate_root_motion do.

// Δ composed n times (n ≥ 0): yaw n ψ; ground translation Σ_{k<n} Ry(k ψ) (Δx, Δz), in closed form
// sin(n ψ / 2) / sin(ψ / 2) · Ry((n − 1) ψ / 2) (Δx, Δz) (a geometric series of rotations).
fn preview_root_loops(clip: i32, n: f32) -> vec3<f32> {
    let d = vec3<f32>(BV_ROOT_DX[clip], BV_ROOT_DZ[clip], BV_ROOT_DYAW[clip]);
    let h = 0.5 * d.z;
    var g = n * (1.0 - (n * n - 1.0) * h * h / 6.0);  // the series where n h is small: exact to (n h)⁴
    if (abs(n * h) > 1e-2) {
        g = sin(n * h) / sin(h);
    }
    let c = cos((n - 1.0) * h);
    let s = sin((n - 1.0) * h);
    return vec3<f32>(g * (c * d.x + s * d.y), g * (-s * d.x + c * d.y), n * d.z);
}

// (x, z, yaw) an instance has moved by at clip time t: loops ∘ current loop's curve.
fn preview_root(clip: i32, t: f32, do_loop: bool) -> vec3<f32> {
    let m = bv_root_motion(clip, t, do_loop);
    if (!do_loop || BV_FRAMES[clip] < 2 || BV_PERIOD[clip] <= 0.0) {
        return m;
    }
    let l = preview_root_loops(clip, max(floor(t / BV_PERIOD[clip]), 0.0));
    let c = cos(l.z);
    let s = sin(l.z);
    return vec3<f32>(l.x + c * m.x + s * m.y, l.y - s * m.x + c * m.y, l.z + m.z);
}

// preview_world with the root motion applied: p' = Ry(yaw) p + (x, 0, z), normals by Ry(yaw),
// then the instance's offset.
fn preview_walk_world(v: VertexIn, t: f32) -> BvSkinned {
    let local = bv_clip_time(t, v.playback.y, v.playback.z);
    let do_loop = v.playback.w > 0.5;
    var s = bv_skin(v.position, v.normal, vec3<f32>(1.0, 0.0, 0.0), v.color, v.uv1, v.uv2,
                    i32(v.playback.x), local, do_loop);
    let r = preview_root(i32(v.playback.x), local, do_loop);
    let c = cos(r.z);
    let sn = sin(r.z);
    let p = s.position;
    let n = s.normal;
    s.position = vec3<f32>(c * p.x + sn * p.z + r.x, p.y, -sn * p.x + c * p.z + r.y) + v.offset.xyz;
    s.normal = vec3<f32>(c * n.x + sn * n.z, n.y, -sn * n.x + c * n.z);
    return s;
}

@vertex
fn vs_walk(v: VertexIn) -> VertexOut {
    let s = preview_walk_world(v, view.params.x);
    var out: VertexOut;
    out.clip_position = view.view_proj * vec4<f32>(s.position, 1.0);
    out.normal = s.normal;
    out.tint = v.offset.w;
    return out;
}
