"""Unity (URP, HDRP, built-in): one HLSL include holding the library with the texture as a parameter
and ``BonevatSkin_float``, the entry of a Shader Graph Custom Function node.

What Unity's import does, as the profile assumes (docs/engines/unity.md cites each): textures are
stored bottom-up, so the EXR's first scanline is the last texel row; glTFast and UnityGLTF write
every TEXCOORD_n as (u, 1 − v); UVs and colours stay 32-bit floats, so 16-bit weights survive.
"""

from __future__ import annotations

from bonevat.engines import Engine
from bonevat.engines.templates_text import render
from bonevat.shaders import specialize

INCLUDE = "Bonevat.hlsl"
FORMAT = {"half": "RGBA Half", "float": "RGBA Float"}


def files(meta: dict) -> dict[str, str]:
    library = specialize("hlsl", meta)
    return {INCLUDE: render("unity_include.hlsl", meta, library, UNITY_FORMAT=FORMAT[meta["precision"]])}


ENGINE = Engine(
    name="unity",
    title="Unity",
    row_origin="bottom",
    uv_v="flipped",
    color_bits=16,
    uv_storage="32-bit float (glTFast, UnityGLTF)",
    second_index_set="UV2",
    texture_format=FORMAT,
    import_rules=(
        "the bone texture with sRGB (Color Texture) off, Generate Mip Maps off, Filter Mode Point, "
        "Compression None, Non-Power of 2 None (each of the others changes the transforms)",
        "the model with Mesh Compression Off and UV1 / UV2 kept (compression quantises the packed "
        "bone indices)",
    ),
    files=files,
)
