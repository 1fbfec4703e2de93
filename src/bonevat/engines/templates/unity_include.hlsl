// bonevat @VERSION@ skinning for Unity (URP / HDRP / built-in), bake "@NAME@" (mode @MODE@).
// Shader Graph: a Custom Function node, Type File, Source this file, Name BonevatSkin, precision
// Single (there is no _half variant: half precision cannot hold the skinned positions).
// Hand-written shaders: #include it after the render pipeline's Core.hlsl and call
// BonevatSkin_float(UnityBuildTexture2DStructNoScale(_BonevatBones), ...) with a
// TEXTURE2D(_BonevatBones) the shader declares. Made for glTFast's import (Unity's glTF package).
// Import the bone texture with sRGB (Color Texture) off, Generate Mip Maps off, Filter Mode Point,
// Compression None, Non-Power of 2 None, Format @UNITY_FORMAT@.
#ifndef BONEVAT_UNITY_INCLUDED
#define BONEVAT_UNITY_INCLUDED
#define BV_TEXTURE_PARAMETER 1
#define BV_ROW_ORIGIN_TOP 0  // Unity stores imported textures bottom-up: the first scanline is the last row
#define BV_UV_FLIP_V 1       // glTFast and UnityGLTF import every TEXCOORD_n as (u, 1 − v)
@LIBRARY@

// glTF space (right-handed) ↔ Unity's (left-handed): glTFast stores positions and normals with x
// negated and tangents with z negated; the bake's transforms are in glTF space, so a vertex is carried
// there and its skinned result back (each mapping is its own inverse).
static const float3 BV_UNITY_MIRROR = float3(-1.0, 1.0, 1.0);
static const float3 BV_UNITY_TANGENT_MIRROR = float3(1.0, 1.0, -1.0);

// Shader Graph entry. Position, Normal, Tangent: Object space; Color: Vertex Color; UV1, UV2: UV1 and
// UV2 channels; Playback: per-instance (clip, start, speed, loop); Time: the Time node's Time (Shader
// Graph re-evaluates it at the previous frame for time-based motion vectors).
void BonevatSkin_float(UnityTexture2D Bones, float3 Position, float3 Normal, float3 Tangent, float4 Color,
                       float2 UV1, float2 UV2, float4 Playback, float Time,
                       out float3 SkinnedPosition, out float3 SkinnedNormal, out float3 SkinnedTangent)
{
    bv_skin(Bones.tex, Position * BV_UNITY_MIRROR, Normal * BV_UNITY_MIRROR, Tangent * BV_UNITY_TANGENT_MIRROR,
            Color, UV1, UV2, (int)(Playback.x + 0.5), bv_clip_time(Time, Playback.y, Playback.z),
            Playback.w > 0.5, SkinnedPosition, SkinnedNormal, SkinnedTangent);
    SkinnedPosition *= BV_UNITY_MIRROR;
    SkinnedNormal *= BV_UNITY_MIRROR;
    SkinnedTangent *= BV_UNITY_TANGENT_MIRROR;
}

// Shader Graph entry with motion vectors: also the vertex at Time − DeltaTime (clip time
// (Time − DeltaTime − start) · speed) and MotionVector = SkinnedPosition − PreviousPosition, the
// object-space offset URP's "Additional Motion Vectors: Custom" takes.
void BonevatSkinMotion_float(UnityTexture2D Bones, float3 Position, float3 Normal, float3 Tangent, float4 Color,
                             float2 UV1, float2 UV2, float4 Playback, float Time, float DeltaTime,
                             out float3 SkinnedPosition, out float3 PreviousPosition, out float3 MotionVector,
                             out float3 SkinnedNormal, out float3 SkinnedTangent)
{
    bv_skin_motion(Bones.tex, Position * BV_UNITY_MIRROR, Normal * BV_UNITY_MIRROR,
                   Tangent * BV_UNITY_TANGENT_MIRROR, Color, UV1, UV2, (int)(Playback.x + 0.5),
                   bv_clip_time(Time, Playback.y, Playback.z), DeltaTime * Playback.z, Playback.w > 0.5,
                   SkinnedPosition, PreviousPosition, SkinnedNormal, SkinnedTangent);
    SkinnedPosition *= BV_UNITY_MIRROR;
    PreviousPosition *= BV_UNITY_MIRROR;
    MotionVector = SkinnedPosition - PreviousPosition;
    SkinnedNormal *= BV_UNITY_MIRROR;
    SkinnedTangent *= BV_UNITY_TANGENT_MIRROR;
}

#ifdef BV_SOCKETS
// Shader Graph entry for a prop that follows a bone (sockets, docs/shaders.md): the bone's transform
// at Time as a Unity object-space matrix, bone space → the character's object space (the glTF mirror
// applied on both sides: S G S, S = diag(-1, 1, 1)). Bone: its index in bonevat.json's bones;
// Playback and Time as BonevatSkin_float's. A prop vertex x is drawn at mul(Transform, float4(x, 1)).
void BonevatBoneTransform_float(UnityTexture2D Bones, float Bone, float4 Playback, float Time,
                                out float4x4 Transform)
{
    float4x4 g = bv_bone_transform(Bones.tex, (uint)(Bone + 0.5), (int)(Playback.x + 0.5),
                                   bv_clip_time(Time, Playback.y, Playback.z), Playback.w > 0.5);
    float4x4 mirror = float4x4(-1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    Transform = mul(mirror, mul(g, mirror));
}
#endif
#endif
