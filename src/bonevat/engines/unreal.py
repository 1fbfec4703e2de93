"""Unreal Engine 5: a ``.ush`` library whose functions take the bone texture as a parameter, and the
body of the Custom material expression that calls it (World Position Offset and the skinned normal).

What Unreal's import does, as the profile assumes (docs/engines/unreal.md cites each):
the EXR's first scanline is texel row 0; v is kept; UVs are half floats unless "Use Full Precision
UVs" is set (both exact for the packed indices ≤ 2047), and only TEXCOORD_0 and TEXCOORD_1 are read
(no wide11 bakes); vertex colours are 8-bit FColor, which the static-mesh build writes from the glTF's
linear colours through an sRGB encode and the Vertex Color node reads raw. That encode would merge
UNORM8 weights (183 distinct bytes out of 256), so Unreal gets its own copy of the GLB,
``shaders/unreal/<name>.glb``, whose COLOR_0 is pre-linearised (:func:`prelinearized_colors`).
"""

from __future__ import annotations

import numpy as np

from bonevat.engines import Engine
from bonevat.engines.templates_text import render
from bonevat.shaders import specialize

LIBRARY = "Bonevat.ush"
CUSTOM_NODE = "BonevatSkin.custom.hlsl"
COMPRESSION = {"half": "HDR (RGBA16F)", "float": "HDR F32 (RGBA32F)"}


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """The sRGB transfer function's inverse (IEC 61966-2-1), float64."""
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def prelinearized_colors(color: np.ndarray) -> np.ndarray:
    """COLOR_0 for Unreal's copy of the GLB: UNORM16 whose w0..w2 are the sRGB decode of the stored
    UNORM8 bytes, so that the static-mesh build's linear → sRGB FColor conversion stores those bytes
    again and the Vertex Color node reads them unchanged; i0 (alpha, never sRGB-converted) as is."""
    if color.dtype != np.uint8:
        raise ValueError("Unreal keeps 8-bit vertex colours: the bake's weights must be UNORM8")
    out = np.empty(color.shape, np.uint16)
    out[..., :3] = np.round(srgb_to_linear(color[..., :3] / 255.0) * 65535.0)
    out[..., 3] = color[..., 3].astype(np.uint16) * 257
    return out


def files(meta: dict) -> dict[str, str]:
    library = specialize("hlsl", meta)
    compression = COMPRESSION[meta["precision"]]
    return {
        LIBRARY: render("unreal_library.ush", meta, library),
        CUSTOM_NODE: render("unreal_custom_node.hlsl", meta, "", COMPRESSION=compression),
    }


ENGINE = Engine(
    name="unreal",
    title="Unreal Engine",
    row_origin="top",
    uv_v="kept",
    color_bits=8,
    uv_storage="half float (exact for integers up to 2048), or float with Use Full Precision UVs",
    second_index_set=None,
    texture_format=COMPRESSION,
    import_rules=(
        "the bone texture with Compression Settings HDR (or HDR F32 for float bakes), sRGB off, "
        "Mip Gen Settings NoMipmaps (HDR Compressed is BC6H, VectorDisplacementmap 8-bit: both destroy "
        "the transforms)",
        "shaders/unreal/<name>.glb, not the bake's own GLB (its COLOR_0 is pre-linearised for the "
        "static-mesh build's sRGB colour conversion)",
        "the mesh with Generate Lightmap UVs off, or a Destination Lightmap Index other than 1 (the "
        "generated lightmap UVs overwrite UV channel 1, the packed bone indices)",
    ),
    files=files,
    mesh_colors=prelinearized_colors,
)
