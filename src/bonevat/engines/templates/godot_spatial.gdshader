// bonevat @VERSION@ skinning for Godot 4, bake "@NAME@" (mode @MODE@). Assign it to the material of the
// encoded GLB's meshes (a ShaderMaterial; copy your own fragment() below vertex()).
// Import the GLB with Meshes > Force Disable Compression on, the bone texture (<name>.exr) with
// Compress > Mode Lossless, Mipmaps off; the bone texture goes in the bv_bones parameter.
// Playback: a MultiMesh with use_custom_data, per instance INSTANCE_CUSTOM = (clip * 2 + loop, start's
// coarse part, start's remainder, speed), made by bonevat_playback() (docs/engines/godot.md): Godot's
// Compatibility renderer keeps custom data as half floats, and the split keeps start within 1 ms up
// to 4096 s. A lone MeshInstance3D sets bv_playback (the same four values) and bv_multimesh = false.
// start and TIME are seconds of the engine's shader clock (it wraps at
// rendering/limits/time/time_rollover_secs).
shader_type spatial;

uniform sampler2D bv_bones : filter_nearest, repeat_disable;
uniform bool bv_multimesh = true;
uniform vec4 bv_playback = vec4(1.0, 0.0, 0.0, 1.0);  // clip 0 looping, start 0, speed 1

#define BV_ROW_ORIGIN_TOP 1  // Godot's EXR import keeps the first scanline as texel row 0
#define BV_MAT4X3 0  // Godot's shading language has mat2, mat3 and mat4 only
@LIBRARY@

void vertex() {
    vec4 bv_play = bv_multimesh ? INSTANCE_CUSTOM : bv_playback;
    int bv_clip_loop = int(bv_play.x + 0.5);
    vec3 bv_p;
    vec3 bv_n;
    vec3 bv_t;
    bv_skin(VERTEX, NORMAL, TANGENT, COLOR, UV2, @UV2_WIDE@, bv_clip_loop >> 1,
            bv_clip_time(TIME - bv_play.y, bv_play.z, bv_play.w), (bv_clip_loop & 1) == 1, bv_p, bv_n, bv_t);
    VERTEX = bv_p;
    NORMAL = bv_n;
    TANGENT = bv_t;
}
