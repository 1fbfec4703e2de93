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

Playback (:func:`playback_color`): the Compatibility renderer stores a MultiMesh's custom data as
half floats (``Math::make_half_float``, truncating; unpacked with ``unpackHalf2x16``), Forward+ and
Mobile as float32. One layout serves both: (clip · 2 + loop, start's coarse part, its remainder,
speed). The coarse part is a multiple of a power-of-two step (2 s below 4096 s) with at most 11
significant bits, exact in half; the remainder lies in [0, step) and loses under step · 2⁻¹¹ to the
truncation, so start is kept within :data:`START_BOUND` below 4096 s, at any TIME.
"""

from __future__ import annotations

import math
import re
from importlib import resources

from bonevat.engines import Engine
from bonevat.engines.templates_text import render
from bonevat.shaders import specialize

SHADER = "bonevat.gdshader"
#: written for a bake with mesh LODs: bonevat.json's switch distances as visibility ranges
LODS_SCRIPT = "bonevat_lods.gd"
#: the prop shader of sockets (a bake whose metadata holds the bones' bind matrices)
SOCKET_SHADER = "bonevat_socket.gdshader"

#: the coarse start's step below 4096 s (2048 steps: a half float holds every integer up to 2048)
START_STEP = 2.0
#: how far the start the shader sees lies from the one given, for |start| < 4096 s, on every
#: renderer: the remainder (< 2 s) truncated to a half keeps 11 significant bits (< 2 · 2⁻¹¹), after
#: its float32 rounding in Color (< 2 · 2⁻²⁴)
START_BOUND = START_STEP * (2.0**-11 + 2.0**-24)
#: the speed the Compatibility renderer plays is the half truncation of the one given: within this
#: fraction of it (exact where the speed has at most 11 significant bits: 1, 1.25, 0.5, …)
SPEED_REL_BOUND = 2.0**-10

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


def playback_color(clip: int, start: float, speed: float, loop: bool) -> tuple[float, float, float, float]:
    """The four values of ``INSTANCE_CUSTOM`` (or ``bv_playback``) for an instance playing ``clip``
    from ``start`` (seconds of the shader's TIME) at ``speed``: what docs/engines/godot.md's
    GDScript ``bonevat_playback`` computes, in the same double arithmetic. The step doubles per
    binade past 4096 s so the coarse part keeps 11 significant bits (start then within
    |start| · 2⁻²¹); |start| must stay below 32768 s and clip below 1024."""
    if not 0 <= clip < 1024 or not abs(start) < 32768.0:
        raise ValueError(f"playback: clip {clip} must lie in [0, 1024) and |start| {start} below 32768 s")
    step = START_STEP
    while abs(start) >= step * 2048.0:
        step *= 2.0
    coarse = math.floor(start / step) * step
    return float(clip * 2 + int(loop)), coarse, start - coarse, float(speed)


def files(meta: dict) -> dict[str, str]:
    wide = meta["meshes"]["influences"]["layout"] == "wide11"
    library = to_godot(specialize("glsl", meta))
    out = {
        SHADER: render(
            "godot_spatial.gdshader", meta, library, UV2_WIDE="CUSTOM0.xy" if wide else "vec2(0.0)"
        )
    }
    if meta.get("mesh_lods"):
        out[LODS_SCRIPT] = lods_script()
    if "bv_bone_transform" in library:
        out[SOCKET_SHADER] = render("godot_socket.gdshader", meta, library)
    return out


def lods_script() -> str:
    """The GDScript helper that sets each LOD node's visibility range from bonevat.json."""
    return resources.files("bonevat.engines").joinpath("templates", "godot_lods.gd").read_text()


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
