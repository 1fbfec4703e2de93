"""Unreal Engine 5's import of a bake: the glTF through Epic's GLTFCore reader (used by the Interchange
and GLTFImporter paths) and the static-mesh build; the EXR as a texture asset.

Steps, as Epic's source does them:
- Texture: the EXR's scanlines become texel rows in order (ExrImageWrapper); Compression Settings HDR
  keeps RGBA16F (TC_HDR), HDR F32 RGBA32F (TC_HDR_F32); VectorDisplacementmap stores B8G8R8A8 UNORM
  (TC_VectorDisplacementmap), each channel clamped to 0..1 and rounded to 1/255.
- Positions: FAccessor::GetCoordArray converts glTF's (x, y, z) to (x, z, y) (GLTFAccessor.cpp,
  ConvertVec3), the importer scales metres to centimetres (× 100); normals and tangents swap the same
  way without the scale.
- COLOR_0: GLTFAccessor reads normalised U8 / U16 as value / 255 / 65535 (GetNormalized); the mesh
  description keeps the float; the static-mesh build stores FColor = FLinearColor(c).ToFColor(true)
  (StaticMeshBuilder.cpp, BuildVertexBuffer): R, G, B sRGB-encoded to 8 bits (Color.cpp,
  ToFColorSRGB), A as (int)(A * 255 + 0.5). The Vertex Color node reads the bytes as UNORM (VET_Color
  is B8G8R8A8_UNORM; LocalVertexFactory.ush only swizzles). ToFColorSRGB is a table approximation of
  the sRGB curve that round-trips sRGB bytes exactly and moves bucket boundaries by at most 0.11 %;
  simulated with the exact curve rounded to nearest, which gives the same byte wherever the input
  lies more than 0.28 of a byte from a rounding boundary (every pre-linearised colour: 0.023 at most).
- UVs: FAccessor::GetVec2Array copies (no V flip); only TEXCOORD_0 and TEXCOORD_1 are read
  (GLTFPrimitive); the static mesh stores UVs as FVector2DHalf unless Use Full Precision UVs.
  Generate Lightmap UVs (on by default in the static mesh build settings) writes an unwrap into
  UV channel 1, where TEXCOORD_1 landed: simulated as fractions in 0..1 (the destructive case).
"""

from __future__ import annotations

import numpy as np

from engine_import import Imported, linear_to_srgb, stored_vertices, texture_as_stored

SCALE = np.float32(100.0)
COMPRESSION = ("HDR", "HDR F32", "VectorDisplacementmap")


def _swap(v: np.ndarray) -> np.ndarray:
    return v[:, [0, 2, 1]]


def _vertex_color(color_int: np.ndarray) -> np.ndarray:
    """COLOR_0 integers → what the Vertex Color node returns."""
    linear = color_int.astype(np.float32) / np.float32(np.iinfo(color_int.dtype).max)
    out = np.empty(linear.shape, np.float32)
    out[:, :3] = np.round(linear_to_srgb(linear[:, :3]) * 255.0) / 255.0
    out[:, 3] = np.floor(linear[:, 3] * np.float32(255.0) + np.float32(0.5)) / 255.0
    return out


def import_bake(
    files,
    glb_meshes=None,
    compression: str | None = None,
    full_precision_uvs: bool = False,
    generate_lightmap_uvs: bool = False,
) -> Imported:
    """``files`` (read_bake) as Unreal holds it; ``glb_meshes``: the meshes of the GLB imported (the
    profile's ``shaders/unreal/<name>.glb``), default the bake's own; ``compression``: the texture's
    Compression Settings, default the one the profile asks for (HDR, or HDR F32 for a float bake)."""
    if compression is None:
        compression = "HDR" if files.meta["precision"] == "half" else "HDR F32"
    if glb_meshes is not None:
        files = type(files)(files.folder, files.meta, files.texture, glb_meshes)
    verts, color_int = stored_vertices(files)
    tex = texture_as_stored(files)
    steps = [f"texture rows in scanline order, Compression Settings {compression}"]
    if compression == "VectorDisplacementmap":
        tex = (np.round(np.clip(tex.astype(np.float32), 0.0, 1.0) * 255.0) / 255.0).astype(np.float32)
    elif compression == "HDR F32":
        tex = tex.astype(np.float32)
    elif compression == "HDR":
        tex = tex.astype(np.float16)
    uv = (lambda a: a) if full_precision_uvs else (lambda a: a.astype(np.float16).astype(np.float32))
    v = verts.replace(
        position=_swap(verts.position) * SCALE,
        normal=_swap(verts.normal),
        tangent=np.hstack([_swap(verts.tangent[:, :3]), verts.tangent[:, 3:]]),
        color=_vertex_color(color_int),
        uv1=uv(verts.uv1),
        uv2=np.zeros_like(verts.uv2),  # TEXCOORD_2 is not read
    )
    steps += ["positions (x, z, y) × 100", "COLOR_0 → FColor (sRGB RGB)", "UVs as half floats"]
    if generate_lightmap_uvs:  # the build's lightmap unwrap, written to UV channel 1: fractions of 0..1
        rng = np.random.default_rng(1)
        v = v.replace(uv1=rng.random(v.uv1.shape, dtype=np.float32))
        steps.append("Generate Lightmap UVs into channel 1")
    return Imported(tex, v, lambda p: _swap(np.asarray(p)) / SCALE, steps, lambda d: _swap(np.asarray(d)))


def kernel(library: str, custom_node_body: str) -> str:
    """HLSL compute entry around Unreal's Custom node: the function signature Unreal's material
    translator generates for the node (HLSLMaterialTranslator, CustomExpression: the inputs in
    order, a Texture Object input as ``Texture2D X, SamplerState XSampler``, each additional output
    as an ``inout`` parameter), with the .ush included at global scope as Include File Paths do."""
    return f"""
#define MaterialFloat float
#define MaterialFloat2 float2
#define MaterialFloat3 float3
#define MaterialFloat4 float4
struct FMaterialVertexParameters {{ float3 WorldPosition; }};
// params: (time, count); playback: (clip, start, speed, loop)
cbuffer Params : register(b0) {{ float4 params; float4 playback; }};
Texture2D bone_texture : register(t1);
SamplerState bone_sampler : register(s10);
StructuredBuffer<float4> in_pos : register(t2);
StructuredBuffer<float4> in_nrm : register(t3);
StructuredBuffer<float4> in_tan : register(t4);
StructuredBuffer<float4> in_col : register(t5);
StructuredBuffer<float4> in_uv : register(t6);
RWStructuredBuffer<float4> out_pos : register(u7);
RWStructuredBuffer<float4> out_nrm : register(u8);
{library}
MaterialFloat3 CustomExpression0(FMaterialVertexParameters Parameters, MaterialFloat3 Position,
    MaterialFloat3 Normal, MaterialFloat4 Color, MaterialFloat2 UV1, MaterialFloat2 UV2,
    MaterialFloat4 Playback, MaterialFloat Time, Texture2D bv_bones, SamplerState bv_bonesSampler,
    inout MaterialFloat3 SkinnedNormal)
{{
{custom_node_body}
}}

[numthreads(64, 1, 1)]
void main(uint3 id : SV_DispatchThreadID)
{{
    uint i = id.x;
    if (i >= (uint)params.y)
        return;
    FMaterialVertexParameters parameters;
    parameters.WorldPosition = 0.0;
    float3 normal = 0.0;
    float3 offset = CustomExpression0(parameters, in_pos[i].xyz, in_nrm[i].xyz, in_col[i], in_uv[i].xy,
                                      in_uv[i].zw, playback, params.x, bone_texture, bone_sampler, normal);
    out_pos[i] = float4(in_pos[i].xyz + offset, 1.0);  // World Position Offset added to the vertex
    out_nrm[i] = float4(normal, 0.0);
}}
"""
