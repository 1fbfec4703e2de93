"""Godot 4's import of a bake, and the rule set that turns its emitted .gdshader into GLSL 4.50 for
lavapipe (Godot itself compiles the shader in tests/test_godot_compile.py; it runs here).

Import steps, as Godot's source does them:
- Texture: the tinyexr loader (modules/tinyexr/image_loader_tinyexr.cpp) writes scanline y to image
  row y, half EXRs as RGBAH, float as RGBAF; Compress > Mode Lossless stores float images as they are
  (editor/import/resource_importer_texture.cpp, _save_ctex). "HDR as sRGB" makes the loader apply
  Color::to_linear to every texel: the destructive case simulated here.
- GLTFDocument (modules/gltf/gltf_document.cpp, _parse_meshes): positions, normals, tangents as
  stored (Godot's axes are glTF's), TEXCOORD_1 → UV2, TEXCOORD_2 → CUSTOM0, COLOR_0 b / 255 with no
  colour-space change; the surface is built with ARRAY_FLAG_COMPRESS_ATTRIBUTES unless the scene
  import sets meshes/force_disable_compression.
- RenderingServer::_surface_set_data (servers/rendering_server.cpp): COLOR always RGBA8 as
  uint8_t(CLAMP(c * 255.0, 0, 255)) (truncation). Compressed: when any UV / UV2 lies outside 0..1,
  uv_scale = 2 · max|v| per axis and each component is stored as
  uint16(CLAMP((v / scale + 0.5) · 65535, 0, 65535)), which the vertex shader decodes as
  (e / 65535 − 0.5) · scale; positions are stored as 16-bit fractions of the surface's AABB, decoded
  as e / 65535 · size + position (the truncation is simulated; normals are left uncompressed here,
  so the compressed case compares positions).
"""

from __future__ import annotations

import re

import numpy as np

from engine_import import Imported, srgb_to_linear, stored_vertices, texture_as_stored


def _quantize_uv(v: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """One UV set through Godot's 16-bit packing and the vertex shader's decode (float32)."""
    v = v.astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        e = np.floor(np.clip(np.nan_to_num((v / scale + 0.5) * 65535.0), 0.0, 65535.0))
    return ((e / np.float32(65535.0) - np.float32(0.5)) * scale).astype(np.float32)


def _quantize_positions(p: np.ndarray, sizes: list[int]) -> np.ndarray:
    out = np.empty_like(p)
    first = 0
    for count in sizes:  # each surface (primitive) has its own AABB
        q = p[first : first + count].astype(np.float64)
        lo, size = q.min(0), q.max(0) - q.min(0)
        with np.errstate(divide="ignore", invalid="ignore"):
            e = np.floor(np.clip(np.nan_to_num((q - lo) / size * 65535.0), 0.0, 65535.0))
        out[first : first + count] = e / 65535.0 * size + lo
        first += count
    return out.astype(np.float32)


def import_bake(files, compression: bool = False, hdr_as_srgb: bool = False) -> Imported:
    verts, color_int = stored_vertices(files)
    tex = texture_as_stored(files)
    steps = ["texture rows in scanline order, Lossless"]
    if hdr_as_srgb:
        rgb = srgb_to_linear(np.clip(tex[..., :3].astype(np.float64), 0.0, None))
        tex = np.concatenate([rgb.astype(tex.dtype), tex[..., 3:]], axis=-1)
        steps.append("HDR as sRGB: Color::to_linear on every texel")
    # COLOR_0: b / 255.0 (double) → Color (float) → uint8 truncation → the GPU's b' / 255
    stored = np.floor(np.clip((color_int / 255.0).astype(np.float32) * 255.0, 0.0, 255.0))
    v = verts.replace(color=stored.astype(np.float32) / np.float32(255.0))
    if compression:
        uv2_max = np.abs(v.uv1).max(0)
        if (uv2_max > 1.0).any():
            v = v.replace(uv1=_quantize_uv(v.uv1, 2.0 * uv2_max))
        sizes = [len(p.positions) for _, prims in files.meshes for p in prims]
        v = v.replace(position=_quantize_positions(v.position, sizes))
        steps.append("mesh compression: UV2 16-bit with uv_scale, positions 16-bit in each AABB")
    return Imported(tex, v, lambda p: np.asarray(p), steps)


#: .gdshader → GLSL 4.50 compute source: (pattern, replacement, why). Every rule must match the
#: emitted shader (tests/test_engines.py checks), so a change to the shader that outdates a rule fails.
RULES = (
    (r"^shader_type spatial;\n", "", "GLSL has no shader type declaration"),
    (
        r"^uniform sampler2D bv_bones\s*:[^;]*;",
        "layout(set = 0, binding = 1) uniform texture2D bv_bones;",
        "the sampler uniform with Godot's hints → the harness's texture (texelFetch needs no sampler)",
    ),
    (r"^uniform (\w+) (\w+) = ([^;]*);", r"\1 \2 = \3;", "other uniforms: globals holding their defaults"),
    (r"\bvoid vertex\(\)", "void godot_vertex()", "Godot's vertex stage → a function the entry calls"),
)
#: Godot's vertex-stage built-ins the shader reads or writes, as GLSL globals (private per invocation).
BUILTINS = (
    "vec3 VERTEX; vec3 NORMAL; vec3 TANGENT; vec4 COLOR; vec2 UV2; vec4 CUSTOM0; vec4 INSTANCE_CUSTOM; "
    "float TIME;"
)
GODOT_ONLY = ("shader_type", "render_mode", "hint_", "filter_nearest", "repeat_disable", "void vertex()")


def to_glsl(gdshader: str) -> tuple[str, list[int]]:
    """The shader's declarations and functions as GLSL, and how often each rule of RULES matched."""
    text, hits = gdshader, []
    for pattern, replacement, _ in RULES:
        text, n = re.subn(pattern, replacement, text, flags=re.M)
        hits.append(n)
    return text, hits


def kernel(gdshader: str) -> str:
    body, _ = to_glsl(gdshader)
    return f"""#version 450
#extension GL_EXT_samplerless_texture_functions : require
layout(local_size_x = 64) in;
// params: (time, count); playback: INSTANCE_CUSTOM
layout(set = 0, binding = 0) uniform Params {{ vec4 params; vec4 playback; }};
layout(set = 0, binding = 2, std430) readonly buffer B0 {{ vec4 in_pos[]; }};
layout(set = 0, binding = 3, std430) readonly buffer B1 {{ vec4 in_nrm[]; }};
layout(set = 0, binding = 4, std430) readonly buffer B2 {{ vec4 in_tan[]; }};
layout(set = 0, binding = 5, std430) readonly buffer B3 {{ vec4 in_col[]; }};
layout(set = 0, binding = 6, std430) readonly buffer B4 {{ vec4 in_uv[]; }};
layout(set = 0, binding = 7, std430) buffer O0 {{ vec4 out_pos[]; }};
layout(set = 0, binding = 8, std430) buffer O1 {{ vec4 out_nrm[]; }};
layout(set = 0, binding = 9, std430) buffer O2 {{ vec4 out_tan[]; }};
{BUILTINS}
{body}
void main() {{
    uint i = gl_GlobalInvocationID.x;
    if (i >= uint(params.y)) return;
    VERTEX = in_pos[i].xyz;
    NORMAL = in_nrm[i].xyz;
    TANGENT = in_tan[i].xyz;
    COLOR = in_col[i];
    UV2 = in_uv[i].xy;
    CUSTOM0 = vec4(in_uv[i].zw, 0.0, 0.0);
    INSTANCE_CUSTOM = playback;
    TIME = params.x;
    godot_vertex();
    out_pos[i] = vec4(VERTEX, 1.0);
    out_nrm[i] = vec4(NORMAL, 0.0);
    out_tan[i] = vec4(TANGENT, in_tan[i].w);
}}
"""
