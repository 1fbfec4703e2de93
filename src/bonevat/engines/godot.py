"""Godot 4: a ``.gdshader`` (spatial) that skins in ``vertex()``, with MultiMesh ``INSTANCE_CUSTOM``
playback and its time from ``TIME``.

The skinning library is the bake's GLSL library carried into Godot's shading language by
:data:`RULES` (Godot's language is GLSL ES 3.00 with its own declarations), so the math is the one
the lavapipe parity tests run. What Godot's import does, as the profile assumes (docs/engines/godot.md
cites each function, from Godot's current 4.x source): the EXR's first scanline is texel row 0 and
half channels pass through ``Math::make_half_float``, which zeroes subnormals (bonevat writes
none); TEXCOORD_1 becomes UV2 and TEXCOORD_2 CUSTOM0; vertex colours are RGBA8 (UNORM8 weights
survive exactly); normals and tangents are always stored 16-bit octahedral (within 1.3e-4);
vertices are reordered (``SurfaceTool::index``, ``ImporterMesh::optimize_indices``), so a check
against the decoder matches vertices by attributes; the default mesh compression decides per
surface: UV and UV2 in 16 bits scaled by 2·max|v| when either leaves [0, 1] (the packed integers
come back within 0.0625, which the shader's rounding absorbs), positions in 16-bit fractions of the
surface's box; LOD generation merges coincident vertices by position, UVs, normal and (current
master, not 4.4) colour, never CUSTOM0, which a wide11 bake's alpha tag
(:mod:`bonevat.encode.lodsafe`) answers.
"""

from __future__ import annotations

import re

from bonevat.engines import Engine
from bonevat.engines.templates_text import render
from bonevat.shaders import specialize

SHADER = "bonevat.gdshader"

#: GLSL library → Godot shading language: (pattern, replacement, why), applied in order.
RULES = (
    (
        r"\A(?://[^\n]*\n)+\n",
        "",
        "the GLSL header tells a GLSL host how to declare the texture; the .gdshader declares it itself",
    ),
    (
        r"#ifndef BV_ROW_ORIGIN_TOP\n#define BV_ROW_ORIGIN_TOP 1\n#endif\n",
        "",
        "the profile defines the row origin once, above the library",
    ),
    (
        r"mix\((loop \? c\.x : row), (row \+ 1\.0), (a < c\.y)\)",
        r"(\3 ? \2 : (\1))",
        "Godot's mix has no (float, float, bool) form (GLSL's select); its ternary is the same choice",
    ),
)


def to_godot(glsl_library: str) -> str:
    """The GLSL library in Godot's shading language (:data:`RULES`)."""
    text = glsl_library
    for pattern, replacement, _ in RULES:
        text = re.sub(pattern, replacement, text)
    return text


def files(meta: dict) -> dict[str, str]:
    wide = meta["meshes"]["influences"]["layout"] == "wide11"
    library = to_godot(specialize("glsl", meta))
    return {
        SHADER: render(
            "godot_spatial.gdshader", meta, library, UV2_WIDE="CUSTOM0.xy" if wide else "vec2(0.0)"
        )
    }


ENGINE = Engine(
    name="godot",
    title="Godot",
    row_origin="top",
    uv_v="kept",
    color_bits=8,
    uv_storage="32-bit float with Force Disable Compression; compressed, 16 bits scaled per surface by "
    "2·max|v| (UV and UV2 together), within 0.0625 of the packed integers, which the shader rounds",
    second_index_set="CUSTOM0",
    texture_format={"half": "Lossless (RGBAH)", "float": "Lossless (RGBAF)"},
    import_rules=(
        "the GLB with Meshes > Light Baking other than Static Lightmaps (it unwraps a new UV2 over the "
        "packed bone indices); Force Disable Compression keeps the positions exact (the default "
        "compression moves them by up to 1/65535 of each surface's box and normals by up to 3.5e-4); "
        "normals arrive 16-bit octahedral either way (within 1.3e-4)",
        "Meshes > Generate LODs off on Godot 4.4 and older (its LOD merge ignores vertex colours, "
        "which hold the weights, and may give a LOD vertex another vertex's bones); where it "
        "compares colours (current master) it may stay on",
        "the bone texture with Compress > Mode Lossless, Mipmaps off, Detect 3D > Compress To "
        "Disabled (else the first 3D material using it re-imports it VRAM Compressed, BC6H), "
        "HDR as sRGB off",
        "Godot reorders vertices on import: compare with bonevat eval by matching vertices "
        "(position, UV2, colour), not by index",
    ),
    files=files,
)
