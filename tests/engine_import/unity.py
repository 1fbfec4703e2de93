"""Unity's import of a bake: the glTF through glTFast (com.unity.cloud.gltfast, Unity's glTF package),
the EXR as a texture asset.

Steps, as the sources do them:
- Texture: Unity addresses textures from the lower-left corner (Texture2D.GetPixel: "The lower left
  corner is (0, 0)") and shows imported images upright, so the EXR's first scanline is texel row
  H − 1; Format RGBA Half / RGBA Float with Compression None keeps the texels.
- glTFast (Runtime/Scripts/Jobs.cs): positions and normals x → −x (ConvertVector3FloatToFloat*Job),
  tangents z → −z (ConvertTangentsFloatToFloatInterleavedJob), every TEXCOORD_n (u, 1 − v)
  (ConvertUVsFloatToFloatInterleavedJob, run for each UV set by VertexBufferTexCoords), stored as
  Float32; COLOR_0 UNORM8 → float b / 255 (ConvertColorsRgbaUInt8ToRGBAFloatJob), kept linear.
- UnityGLTF (KhronosGroup/UnityGLTF, ImporterMeshes.cs) in a project whose colour space is Gamma
  converts COLOR_0 with Color.gamma (linear → sRGB of R, G, B): a destructive case simulated here.
- Player Settings > Other Settings > Optimization > Vertex Compression
  (PlayerSettings.vertexChannelCompressionMask; Unity Manual 6000.0-6000.3, "Configure vertex
  compression") stores the chosen channels of a mesh as FP16 instead of FP32, but only for a mesh
  with Read/Write disabled, not skinned, with Mesh Compression Off, not eligible for dynamic
  batching, on a platform with FP16 vertex data. glTFast's meshes are readable (glTFast 6.14,
  MeshGenerator.CreateMeshResultAsync: ``new Mesh``, never UploadMeshData(true)), so it does not
  apply to them as glTFast makes them; a bake's mesh saved or re-imported as a non-readable asset
  gets it. The default ("Mixed") compresses every channel but Position and TexCoord1. glTFast puts
  TEXCOORD_n in TexCoord{n} (VertexBufferTexCoords.AddDescriptors) and COLOR_0 in Color as
  Float32 (VertexBufferColors.AddDescriptors). Simulated as float32 → float16 round to nearest:
  the second destructive case (the weights in COLOR and the normals).
"""

from __future__ import annotations

import numpy as np

from engine_import import Imported, linear_to_srgb, stored_vertices, texture_as_stored

MIRROR = np.array([-1.0, 1.0, 1.0], np.float32)
TANGENT_MIRROR = np.array([1.0, 1.0, -1.0, 1.0], np.float32)


#: Unity's vertex channels (VertexChannelCompressionFlags) that the default Vertex Compression
#: ("Mixed") stores as FP16: every channel but Position and TexCoord1.
DEFAULT_VERTEX_COMPRESSION = frozenset(
    {"Normal", "Tangent", "Color", *(f"TexCoord{i}" for i in range(8) if i != 1)}
)
#: the Unity channel of each array of :class:`engine_import.Vertices` glTFast fills
CHANNELS = {
    "position": "Position",
    "normal": "Normal",
    "tangent": "Tangent",
    "color": "Color",
    "uv1": "TexCoord1",
    "uv2": "TexCoord2",
}


def vertex_compression_channels(vertex_compression) -> frozenset[str]:
    """``True``: the default mask; a set of Unity channel names; ``False`` / None: none."""
    if vertex_compression is True:
        return DEFAULT_VERTEX_COMPRESSION
    return frozenset(vertex_compression or ())


def import_bake(files, gamma_colour_space_unitygltf: bool = False, vertex_compression=False) -> Imported:
    """``vertex_compression``: the Player's Vertex Compression on a non-readable copy of the mesh,
    ``True`` for Unity's default channels or a set of channel names (:data:`CHANNELS`' values)."""
    verts, _ = stored_vertices(files)
    tex = np.ascontiguousarray(texture_as_stored(files)[::-1])
    flip = np.array([0.0, 1.0], np.float32)
    color = verts.color
    steps = ["texture rows bottom-up", "glTFast: x mirrored, (u, 1 − v), colours b / 255"]
    if gamma_colour_space_unitygltf:
        color = np.hstack([linear_to_srgb(color[:, :3]), color[:, 3:]])
        steps.append("UnityGLTF in a Gamma project: COLOR_0 RGB through Color.gamma")
    v = verts.replace(
        position=verts.position * MIRROR,
        normal=verts.normal * MIRROR,
        tangent=verts.tangent * TANGENT_MIRROR,
        color=color,
        uv1=flip - verts.uv1 * np.array([-1.0, 1.0], np.float32),
        uv2=flip - verts.uv2 * np.array([-1.0, 1.0], np.float32),
    )
    fp16 = vertex_compression_channels(vertex_compression)
    if fp16:
        v = v.replace(
            **{k: getattr(v, k).astype(np.float16) for k, channel in CHANNELS.items() if channel in fp16}
        )
        steps.append(f"Vertex Compression: {', '.join(sorted(fp16 & set(CHANNELS.values())))} as FP16")
    return Imported(tex, v, lambda p: np.asarray(p) * MIRROR, steps)


_CALL = (
    "BonevatSkin_float(bones, input.positionOS, input.normalOS, input.tangentOS.xyz, input.color,\n"
    "                      input.uv1, input.uv2, playback, params.x,\n"
    "                      output.positionOS, output.normalOS, output.tangentOS);"
)
_MOTION_CALL = (
    "float3 motion;\n"
    "    BonevatSkinMotion_float(bones, input.positionOS, input.normalOS, input.tangentOS.xyz, input.color,\n"
    "                            input.uv1, input.uv2, playback, params.x, params.z, output.positionOS,\n"
    "                            output.previousOS, motion, output.normalOS, output.tangentOS);"
)


def kernel(include: str, motion: bool = False) -> str:
    """HLSL compute entry around the Unity include, as a URP vertex function calls the Shader Graph
    entry. Stand-ins for what the render pipeline's Core.hlsl brings: TEXTURE2D / SAMPLER as
    com.unity.render-pipelines.core's API/D3D11.hlsl defines them, UnityTexture2D as its
    ShaderLibrary/Texture.hlsl declares it. ``motion``: the vertex function calls the motion-vector
    entry instead (delta time in the uniform's z) and writes the previous position to binding 10."""
    call = _MOTION_CALL if motion else _CALL
    return f"""
#define TEXTURE2D(textureName) Texture2D textureName
#define SAMPLER(samplerName) SamplerState samplerName
struct UnityTexture2D {{
    TEXTURE2D(tex);
    SAMPLER(samplerstate);
    float4 texelSize;
    float4 scaleTranslate;
    float4 hdrDecode;
}};
// params: (time, count); playback: (clip, start, speed, loop)
cbuffer Params : register(b0) {{ float4 params; float4 playback; }};
TEXTURE2D(_BonevatBones) : register(t1);
SAMPLER(sampler_BonevatBones) : register(s10);
StructuredBuffer<float4> in_pos : register(t2);
StructuredBuffer<float4> in_nrm : register(t3);
StructuredBuffer<float4> in_tan : register(t4);
StructuredBuffer<float4> in_col : register(t5);
StructuredBuffer<float4> in_uv : register(t6);
RWStructuredBuffer<float4> out_pos : register(u7);
RWStructuredBuffer<float4> out_nrm : register(u8);
RWStructuredBuffer<float4> out_tan : register(u9);
{"RWStructuredBuffer<float4> out_prev : register(u10);" if motion else ""}
{include}
struct Attributes {{
    float3 positionOS; float3 normalOS; float4 tangentOS; float4 color; float2 uv1; float2 uv2;
}};
struct Varyings {{ float3 positionOS; float3 normalOS; float3 tangentOS; float3 previousOS; }};

Varyings vert(Attributes input)
{{
    UnityTexture2D bones;
    bones.tex = _BonevatBones;
    bones.samplerstate = sampler_BonevatBones;
    bones.texelSize = 0.0;
    bones.scaleTranslate = float4(1.0, 1.0, 0.0, 0.0);
    bones.hdrDecode = 0.0;
    Varyings output;
    output.previousOS = 0.0;
    {call}
    return output;
}}

[numthreads(64, 1, 1)]
void main(uint3 id : SV_DispatchThreadID)
{{
    uint i = id.x;
    if (i >= (uint)params.y)
        return;
    Attributes input;
    input.positionOS = in_pos[i].xyz;
    input.normalOS = in_nrm[i].xyz;
    input.tangentOS = in_tan[i];
    input.color = in_col[i];
    input.uv1 = in_uv[i].xy;
    input.uv2 = in_uv[i].zw;
    Varyings output = vert(input);
    out_pos[i] = float4(output.positionOS, 1.0);
    out_nrm[i] = float4(output.normalOS, 0.0);
    out_tan[i] = float4(output.tangentOS, in_tan[i].w);
    {"out_prev[i] = float4(output.previousOS, 1.0);" if motion else ""}
}}
"""
