
// --- jointfade ---
// --fade in joint space: while the fade runs, bv_pose_pass (a compute dispatch before the draw)
// writes every fading instance's pose row, slot = its instance index; vs_pose skins from that row.
@group(0) @binding(2) var<storage, read> bv_pose: array<vec4<f32>>;

fn preview_pose_world(v: VertexIn, slot: i32) -> BvSkinned {
    var s = bv_skin_pose(v.position, v.normal, vec3<f32>(1.0, 0.0, 0.0), v.color, v.uv1, v.uv2, slot);
    s.position = s.position + v.offset.xyz;
    return s;
}

@vertex
fn vs_pose(v: VertexIn, @builtin(instance_index) slot: u32) -> VertexOut {
    let s = preview_pose_world(v, i32(slot));
    var out: VertexOut;
    out.clip_position = view.view_proj * vec4<f32>(s.position, 1.0);
    out.normal = s.normal;
    out.tint = v.offset.w;
    return out;
}
