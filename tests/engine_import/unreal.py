"""Unreal Engine's import of a bake, by either glTF importer: Interchange (Unreal 5's default) or the
legacy glTF Importer plugin (Unreal 4.26 / 4.27 / 5.0); the static-mesh build; the EXR as a texture.

Steps, as Epic's source does them (versions: the mirrors read, docs/engines/unreal.md):
- Texture: the EXR's scanlines become texel rows in order (ExrImageWrapper); Compression Settings HDR
  keeps RGBA16F (TC_HDR), HDR F32 RGBA32F (TC_HDR_F32); VectorDisplacementmap stores B8G8R8A8 UNORM
  (TC_VectorDisplacementmap), each channel clamped to 0..1 and rounded to 1/255.
- Positions: FAccessor::GetCoordArray converts glTF's (x, y, z) to (x, z, y) (GLTFAccessor.cpp,
  ConvertVec3), the importer scales metres to centimetres (× 100); normals and tangents swap the same
  way without the scale.
- COLOR_0 read: GLTFAccessor.cpp GetNormalized reads U8 as P / 255.0f and U16 as P / 65535.0f
  (float32; 5.8 and the UE4-era reader alike).
- COLOR_0 into the mesh description: Interchange's GLTFMeshFactory.cpp FMeshFactoryImpl::
  ImportPrimitive applies UE::Geometry::LinearColors::SRGBToLinear to R, G, B of every vertex
  colour (GeometryCore Util/ColorConstants.h: c <= 0.04045f ? c / 12.92f : powf((c + 0.055f) /
  1.055f, 2.4f), float32; alpha untouched) — present in the 5.2-era, 5.4.2, 5.5.0, 5.6.1 and 5.8.0
  mirrors. The legacy plugin's own GLTFCore (UE4-era and 5.0, Editor/GLTFImporter/Source/GLTFCore)
  copies the colour as read.
- Static-mesh build: StaticMeshBuilder.cpp BuildVertexBuffer stores FLinearColor(c).ToFColor(true).
  Unreal 5 (Color.h: ToFColor(true) is ToFColorSRGB; Color.cpp): R, G, B through the table converter
  stbir__linear_to_srgb_uchar_fast (input clamped to [2^-13, 1 − ulp], 104-entry table indexed by
  the float's bits, linear interpolation on 8 more mantissa bits), simulated bit for bit
  (:func:`to_fcolor_srgb_ue5`); A as (uint8)(0.5f + A · 255.f). Unreal 4 (Color.cpp ToFColor):
  every channel clamped to 0..1, R, G, B through the sRGB curve in float32 (x <= 0.0031308f ?
  x · 12.92f : powf(x, 1 / 2.4f) · 1.055f − 0.055f), then each channel floor(x · 255.999f).
  The Vertex Color node reads the bytes as UNORM (VET_Color is B8G8R8A8_UNORM).
  numpy's float32 power follows the C library's powf; where Unreal's compiler's powf differs by an
  ulp or two, the results cannot move: every byte's value lies tens of thousands of ulps inside
  its converter's bucket (tests/test_engines.py measures the margin).
- UVs: FAccessor::GetVec2Array copies (no V flip). Interchange reads TEXCOORD_0..7 from 5.6 on
  (GLTFAccessor.h SupportedTexCoordNum = TEXCOORD_7 − TEXCOORD_0 + 1, FPrimitive::HasTexCoords;
  5.6.1 and 5.8.0), TEXCOORD_0 and TEXCOORD_1 only before (GLTFMesh.h FPrimitive takes InTexCoord0,
  InTexCoord1; 5.4.2 and 5.5.0), as does the legacy plugin; a set not read reaches the Custom
  node's TexCoord[2] as nothing: zeros here. The static mesh stores UVs as FVector2DHalf unless
  Use Full Precision UVs. Generate Lightmap UVs (on by default in the static mesh build settings)
  writes an unwrap into UV channel 1, where TEXCOORD_1 landed: simulated as fractions in 0..1
  (the destructive case).
"""

from __future__ import annotations

import numpy as np

from engine_import import Imported, stored_vertices, texture_as_stored

SCALE = np.float32(100.0)
COMPRESSION = ("HDR", "HDR F32", "VectorDisplacementmap")
IMPORTERS = ("interchange", "legacy")
F32 = np.float32

# stb_image_resize's public-domain fp32 → sRGB8 table, as Unreal's Color.cpp carries it for
# stbir__linear_to_srgb_uchar_fast (each entry: bias >> 9 in the high 16 bits, scale in the low)
# fmt: off
_STB_FP32_TO_SRGB8 = np.array(
    [
        0x0073000D, 0x007A000D, 0x0080000D, 0x0087000D, 0x008D000D, 0x0094000D, 0x009A000D, 0x00A1000D,
        0x00A7001A, 0x00B4001A, 0x00C1001A, 0x00CE001A, 0x00DA001A, 0x00E7001A, 0x00F4001A, 0x0101001A,
        0x010E0033, 0x01280033, 0x01410033, 0x015B0033, 0x01750033, 0x018F0033, 0x01A80033, 0x01C20033,
        0x01DC0067, 0x020F0067, 0x02430067, 0x02760067, 0x02AA0067, 0x02DD0067, 0x03110067, 0x03440067,
        0x037800CE, 0x03DF00CE, 0x044600CE, 0x04AD00CE, 0x051400CE, 0x057B00C5, 0x05DD00BC, 0x063B00B5,
        0x06970158, 0x07420142, 0x07E30130, 0x087B0120, 0x090B0112, 0x09940106, 0x0A1700FC, 0x0A9500F2,
        0x0B0F01CB, 0x0BF401AE, 0x0CCB0195, 0x0D950180, 0x0E56016E, 0x0F0D015E, 0x0FBC0150, 0x10630143,
        0x11070264, 0x1238023E, 0x1357021D, 0x14660201, 0x156601E9, 0x165A01D3, 0x174401C0, 0x182401AF,
        0x18FE0331, 0x1A9602FE, 0x1C1502D2, 0x1D7E02AD, 0x1ED4028D, 0x201A0270, 0x21520256, 0x227D0240,
        0x239F0443, 0x25C003FE, 0x27BF03C4, 0x29A10392, 0x2B6A0367, 0x2D1D0341, 0x2EBE031F, 0x304D0300,
        0x31D105B0, 0x34A80555, 0x37520507, 0x39D504C5, 0x3C37048B, 0x3E7C0458, 0x40A8042A, 0x42BD0401,
        0x44C20798, 0x488E071E, 0x4C1C06B6, 0x4F76065D, 0x52A50610, 0x55AC05CC, 0x5892058F, 0x5B590559,
        0x5E0C0A23, 0x631C0980, 0x67DB08F6, 0x6C55087F, 0x70940818, 0x74A007BD, 0x787D076C, 0x7C330723,
    ],
    np.uint64,
)
# fmt: on
_MIN_BITS = np.uint64((127 - 13) << 23)  # 2^-13, the table's lowest input
_ALMOST_ONE = np.uint32(0x3F7FFFFF)  # 1 − ulp, its highest


def is_unreal4(version: str) -> bool:
    return version.startswith("4.")


def reads_texcoord2(importer: str, version: str) -> bool:
    """Whether the import carries TEXCOORD_2 to UV channel 2: Interchange from 5.6 on."""
    if importer != "interchange":
        return False
    major, minor = (int(x) for x in version.split("."))
    return (major, minor) >= (5, 6)


def srgb_to_linear_ue(c: np.ndarray) -> np.ndarray:
    """UE::Geometry::LinearColors::SRGBToLinear on one channel, in float32 as the source computes it."""
    c = np.asarray(c, F32)
    curve = np.power((c + F32(0.055)) / F32(1.055), F32(2.4))
    return np.where(c <= F32(0.04045), c / F32(12.92), curve).astype(F32)


def to_fcolor_srgb_ue5(x: np.ndarray) -> np.ndarray:
    """Unreal 5's ToFColorSRGB on R, G or B: the byte stbir__linear_to_srgb_uchar_fast returns."""
    x = np.asarray(x, F32)
    low, high = _MIN_BITS.astype(np.uint32).view(F32), _ALMOST_ONE.view(F32)
    f = np.minimum(np.where(x > low, x, low), high).astype(F32)  # NaN and ≤ 2^-13 → 2^-13
    bits = f.view(np.uint32).astype(np.uint64)
    tab = _STB_FP32_TO_SRGB8[(bits - _MIN_BITS) >> np.uint64(20)]
    bias = (tab >> np.uint64(16)) << np.uint64(9)
    scale = tab & np.uint64(0xFFFF)
    t = (bits >> np.uint64(12)) & np.uint64(0xFF)
    return ((bias + scale * t) >> np.uint64(16)).astype(np.int64)


def to_fcolor_srgb_ue4(x: np.ndarray) -> np.ndarray:
    """Unreal 4's ToFColor(true) on R, G or B: floor(255.999 · sRGB(clamp(x))) in float32."""
    x = np.clip(np.asarray(x, F32), F32(0.0), F32(1.0))
    encoded = np.where(
        x <= F32(0.0031308), x * F32(12.92), np.power(x, F32(1.0) / F32(2.4)) * F32(1.055) - F32(0.055)
    ).astype(F32)
    return np.floor(encoded * F32(255.999)).astype(np.int64)


def vertex_color_bytes(color_int: np.ndarray, importer: str, version: str) -> np.ndarray:
    """COLOR_0 integers (V, 4) → the FColor bytes the static mesh holds, by ``importer`` of ``version``."""
    read = color_int.astype(F32) / F32(np.iinfo(color_int.dtype).max)  # GetNormalized
    rgb, alpha = read[:, :3], read[:, 3]
    if importer == "interchange":
        rgb = srgb_to_linear_ue(rgb)  # FMeshFactoryImpl::ImportPrimitive
    out = np.empty(read.shape, np.int64)
    if is_unreal4(version):
        out[:, :3] = to_fcolor_srgb_ue4(rgb)
        out[:, 3] = np.floor(np.clip(alpha, F32(0), F32(1)) * F32(255.999)).astype(np.int64)
    else:
        out[:, :3] = to_fcolor_srgb_ue5(rgb)
        out[:, 3] = (F32(0.5) + np.clip(alpha, F32(0), F32(1)) * F32(255.0)).astype(np.int64)
    return out


def _swap(v: np.ndarray) -> np.ndarray:
    return v[:, [0, 2, 1]]


def import_bake(
    files,
    importer: str = "interchange",
    version: str = "5.8",
    glb_meshes=None,
    compression: str | None = None,
    full_precision_uvs: bool = False,
    generate_lightmap_uvs: bool = False,
) -> Imported:
    """``files`` (read_bake) as Unreal ``version`` holds it after ``importer`` read ``glb_meshes``
    (the meshes of the GLB imported; default the bake's own); ``compression``: the texture's
    Compression Settings, default the one the profile asks for (HDR, or HDR F32 for a float bake)."""
    if importer not in IMPORTERS:
        raise ValueError(importer)
    if compression is None:
        compression = "HDR" if files.meta["precision"] == "half" else "HDR F32"
    if glb_meshes is not None:
        files = type(files)(files.folder, files.meta, files.texture, glb_meshes)
    verts, color_int = stored_vertices(files)
    tex = texture_as_stored(files)
    steps = [f"texture rows in scanline order, Compression Settings {compression}"]
    if compression == "VectorDisplacementmap":
        tex = (np.round(np.clip(tex.astype(F32), 0.0, 1.0) * 255.0) / 255.0).astype(F32)
    elif compression == "HDR F32":
        tex = tex.astype(F32)
    elif compression == "HDR":
        tex = tex.astype(np.float16)
    uv = (lambda a: a) if full_precision_uvs else (lambda a: a.astype(np.float16).astype(F32))
    uv2 = uv(verts.uv2) if reads_texcoord2(importer, version) else np.zeros_like(verts.uv2)
    v = verts.replace(
        position=_swap(verts.position) * SCALE,
        normal=_swap(verts.normal),
        tangent=np.hstack([_swap(verts.tangent[:, :3]), verts.tangent[:, 3:]]),
        color=vertex_color_bytes(color_int, importer, version).astype(F32) / F32(255.0),
        uv1=uv(verts.uv1),
        uv2=uv2,
    )
    steps += [
        "positions (x, z, y) × 100",
        f"COLOR_0 through {importer} {version} and the static-mesh build's sRGB FColor",
        "UVs as half floats" + ("" if reads_texcoord2(importer, version) else ", TEXCOORD_2 not read"),
    ]
    if generate_lightmap_uvs:  # the build's lightmap unwrap, written to UV channel 1: fractions of 0..1
        rng = np.random.default_rng(1)
        v = v.replace(uv1=rng.random(v.uv1.shape, dtype=F32))
        steps.append("Generate Lightmap UVs into channel 1")
    return Imported(tex, v, lambda p: _swap(np.asarray(p)) / SCALE, steps, lambda d: _swap(np.asarray(d)))


def kernel(library: str, custom_node_body: str) -> str:
    """HLSL compute entry around Unreal's Custom node: the function signature Unreal's material
    translator generates for the node (HLSLMaterialTranslator, CustomExpression: the inputs in
    order, a Texture Object input as ``Texture2D X, SamplerState XSampler``, each additional output
    as an ``inout`` parameter), with the .ush included at global scope as Include File Paths do.
    UV2 is fed the imported UV channel 2 (a TexCoord[2] node), which the profile's wide11 bakes read."""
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
