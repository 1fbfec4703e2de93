// bonevat crowd preview: the bake's own bv_skin (prepended) on instanced meshes, simply lit.

struct View {
    view_proj: mat4x4<f32>,
    light: vec4<f32>,     // direction towards the light (xyz), ambient (w)
    params: vec4<f32>,    // time, unused...
}

@group(0) @binding(0) var<uniform> view: View;
@group(0) @binding(1) var bv_bones: texture_2d<f32>;

struct VertexIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) color: vec4<f32>,
    @location(3) uv1: vec2<f32>,
    @location(4) uv2: vec2<f32>,
    @location(5) offset: vec4<f32>,    // instance origin (xyz), tint index (w)
    @location(6) playback: vec4<f32>,  // clip, start, speed, loop
}

struct VertexOut {
    @builtin(position) clip_position: vec4<f32>,
    @location(0) normal: vec3<f32>,
    @location(1) tint: f32,
}

// Where the preview puts a vertex of an instance at scene time t: the probe test calls this too.
fn preview_world(v: VertexIn, t: f32) -> BvSkinned {
    let local = bv_clip_time(t, v.playback.y, v.playback.z);
    var s = bv_skin(v.position, v.normal, vec3<f32>(1.0, 0.0, 0.0), v.color, v.uv1, v.uv2,
                    i32(v.playback.x), local, v.playback.w > 0.5);
    s.position = s.position + v.offset.xyz;
    return s;
}

@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    let s = preview_world(v, view.params.x);
    var out: VertexOut;
    out.clip_position = view.view_proj * vec4<f32>(s.position, 1.0);
    out.normal = s.normal;
    out.tint = v.offset.w;
    return out;
}

@fragment
fn fs_main(in: VertexOut) -> @location(0) vec4<f32> {
    let palette = array<vec3<f32>, 4>(vec3<f32>(0.80, 0.55, 0.35), vec3<f32>(0.45, 0.62, 0.80),
                                      vec3<f32>(0.55, 0.75, 0.45), vec3<f32>(0.80, 0.72, 0.45));
    let base = palette[u32(in.tint) % 4u];
    let lambert = max(dot(normalize(in.normal), normalize(view.light.xyz)), 0.0);
    return vec4<f32>(base * (view.light.w + (1.0 - view.light.w) * lambert), 1.0);
}

// --- crossfade ---
// With --fade, each instance carries a third vec4 (clip_b, start_b, fade_start, fade_length): it
// plays its clip, then fades into clip_b over [fade_start, fade_start + fade_length] of scene time;
// the weight ramps in the shader, so the CPU writes nothing per frame.
fn preview_fade_world(v: VertexIn, fade: vec4<f32>, t: f32) -> BvSkinned {
    let w = clamp((t - fade.z) / max(fade.w, 1e-6), 0.0, 1.0);
    var s = bv_skin_blend(v.position, v.normal, vec3<f32>(1.0, 0.0, 0.0), v.color, v.uv1, v.uv2,
                          i32(v.playback.x), bv_clip_time(t, v.playback.y, v.playback.z),
                          i32(fade.x), bv_clip_time(t, fade.y, v.playback.z), w, v.playback.w > 0.5);
    s.position = s.position + v.offset.xyz;
    return s;
}

@vertex
fn vs_fade(v: VertexIn, @location(7) fade: vec4<f32>) -> VertexOut {
    let s = preview_fade_world(v, fade, view.params.x);
    var out: VertexOut;
    out.clip_position = view.view_proj * vec4<f32>(s.position, 1.0);
    out.normal = s.normal;
    out.tint = v.offset.w;
    return out;
}
