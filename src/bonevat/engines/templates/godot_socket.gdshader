// bonevat @VERSION@ sockets for Godot 4, bake "@NAME@" (mode @MODE@): a prop that follows one bone of
// the crowd (docs/shaders.md, "Sockets"). Assign it to the prop's material (a ShaderMaterial) and draw
// the prop with a MultiMesh whose instances are the crowd's: the same transforms and the same
// INSTANCE_CUSTOM playback (docs/engines/godot.md), so each prop follows its character's bone.
// bv_bone: the bone's index in bonevat.json's bones (sockets.bones names them); bv_offset: the prop's
// placement in the bone's space. The bone texture goes in bv_bones, imported as for bonevat.gdshader.
shader_type spatial;

uniform sampler2D bv_bones : filter_nearest, repeat_disable;
uniform bool bv_multimesh = true;
uniform vec4 bv_playback = vec4(1.0, 0.0, 0.0, 1.0);  // clip 0 looping, start 0, speed 1
uniform int bv_bone = 0;
uniform mat4 bv_offset = mat4(1.0);

#define BV_ROW_ORIGIN_TOP 1  // Godot's EXR import keeps the first scanline as texel row 0
#define BV_MAT4X3 0  // Godot's shading language has mat2, mat3 and mat4 only
@LIBRARY@

void vertex() {
    vec4 bv_play = bv_multimesh ? INSTANCE_CUSTOM : bv_playback;
    int bv_clip_loop = int(bv_play.x + 0.5);
    mat4 bv_g = bv_bone_transform(bv_bone, bv_clip_loop >> 1, bv_clip_time(TIME - bv_play.y, bv_play.z, bv_play.w),
                                  (bv_clip_loop & 1) == 1) * bv_offset;
    VERTEX = (bv_g * vec4(VERTEX, 1.0)).xyz;
    NORMAL = normalize(mat3(bv_g) * NORMAL);
    TANGENT = normalize(mat3(bv_g) * TANGENT);
}
