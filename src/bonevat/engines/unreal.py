"""Unreal Engine: a ``.ush`` library whose functions take the bone texture as a parameter, and the
body of the Custom material expression that calls it (World Position Offset and the skinned normal).

Unreal has had two glTF importers, and they treat COLOR_0 (the weights) differently
(docs/engines/unreal.md cites each line):

- **Interchange** (Unreal 5's glTF import): GLTFCore's ``FMeshFactoryImpl::ImportPrimitive``
  decodes every vertex colour from sRGB to linear before the static-mesh build encodes it back to
  8-bit sRGB, so the bake's own UNORM8 bytes come back unchanged and the bake's GLB is the one to
  import. Unreal 5.6 and later read TEXCOORD_2 (wide11 bakes, > 128 bones); 5.5 and earlier read
  TEXCOORD_0 and TEXCOORD_1 only.
- **The legacy glTF Importer plugin** (Unreal 4.26, 4.27, 5.0): copies COLOR_0 as linear floats
  into the same sRGB encode, which would merge weight bytes (183 distinct of 256); it gets its own
  copy of the GLB, ``shaders/unreal/<name>.legacy-importer.glb``, whose COLOR_0 is pre-linearised
  (:func:`legacy_importer_colors`). It reads TEXCOORD_0 and TEXCOORD_1 only.

No single GLB serves both, and no shader can tell them apart: the two map the same stored bytes to
different ones, each merging some. So ``--engine unreal`` (no version) writes what serves both —
the bake's GLB for Interchange and the legacy copy — and ``--engine unreal:5.4`` (or ``:legacy``,
``:interchange``) writes what that version's importer needs and checks the bake against it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from bonevat.engines import Engine, MeshCopy
from bonevat.engines.templates_text import render
from bonevat.shaders import specialize

LIBRARY = "Bonevat.ush"
CUSTOM_NODE = "BonevatSkin.custom.hlsl"
COMPRESSION = {"half": "HDR (RGBA16F)", "float": "HDR F32 (RGBA32F)"}
LEGACY_SUFFIX = ".legacy-importer"

#: Unreal versions bonevat knows → (how its glTF import treats COLOR_0: ``interchange`` decodes it
#: from sRGB, ``legacy`` copies it; whether it reads TEXCOORD_2). ``interchange`` alone is the
#: current Unreal 5, ``legacy`` the glTF Importer plugin; 5.1 is not listed (its source was not
#: found), 5.3 and 5.7 follow the versions either side (docs/engines/unreal.md)
VERSIONS = {
    "4.26": ("legacy", False),
    "4.27": ("legacy", False),
    "5.0": ("legacy", False),
    "5.2": ("interchange", False),
    "5.3": ("interchange", False),
    "5.4": ("interchange", False),
    "5.5": ("interchange", False),
    "5.6": ("interchange", True),
    "5.7": ("interchange", True),
    "5.8": ("interchange", True),
    "interchange": ("interchange", True),
    "legacy": ("legacy", False),
}


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """The sRGB transfer function's inverse (IEC 61966-2-1), float64."""
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def legacy_importer_colors(color: np.ndarray) -> np.ndarray:
    """COLOR_0 for the legacy importer's copy of the GLB: UNORM16 whose w0..w2 are chosen so that
    the static-mesh build's linear → sRGB conversion returns the bake's UNORM8 byte b again, with
    either of Unreal's converters: Unreal 4's ``floor(255.999 · srgb(x))`` keeps b for sRGB values
    in [b / 255.999, (b + 1) / 255.999), Unreal 5's table converter for values within about half a
    byte of b / 255. The value taken is the sRGB decode of the middle of the two ranges' overlap,
    (b / 255.999 + (b + 0.5) / 255) / 2 (0.49 of a byte wide at its narrowest), rounded to
    UNORM16; 0 and 255 map to 0 and 1. The alpha (i0, which no build converts) is kept as b · 257.
    tests/test_engines.py replays both converters on all 256 bytes."""
    if color.dtype != np.uint8:
        raise ValueError("Unreal keeps 8-bit vertex colours: the bake's weights must be UNORM8")
    b = np.arange(256, dtype=np.float64)
    target = np.minimum((b / 255.999 + (b + 0.5) / 255.0) / 2.0, 1.0)
    target[0], target[255] = 0.0, 1.0
    table = np.round(srgb_to_linear(target) * 65535.0).astype(np.uint16)
    out = np.empty(color.shape, np.uint16)
    out[..., :3] = table[color[..., :3]]
    out[..., 3] = color[..., 3].astype(np.uint16) * 257
    return out


def files(meta: dict) -> dict[str, str]:
    library = specialize("hlsl", meta)
    compression = COMPRESSION[meta["precision"]]
    if meta["meshes"]["influences"]["layout"] == "wide11":
        uv2 = "Texture Coordinate, Coordinate Index 2 (float2: the third index set, TEXCOORD_2)"
    else:
        uv2 = "a Constant2Vector (0, 0) (float2; this bake's indices fit UV1)"
    return {
        LIBRARY: render("unreal_library.ush", meta, library),
        CUSTOM_NODE: render("unreal_custom_node.hlsl", meta, "", COMPRESSION=compression, UV2=uv2),
    }


_LEGACY_COPY = MeshCopy(
    suffix=LEGACY_SUFFIX,
    colors=legacy_importer_colors,
    importer="legacy",
    layouts=("compact7",),
    why_not="the legacy glTF Importer reads TEXCOORD_0 and TEXCOORD_1 only, and this skeleton's indices "
    "need TEXCOORD_2 (import the bake's own GLB with Interchange, Unreal 5.6 or later)",
)

_TEXTURE_RULE = (
    "the bone texture with Compression Settings HDR (or HDR F32 for float bakes), sRGB off, Mip Gen "
    "Settings NoMipmaps (HDR Compressed is BC6H, VectorDisplacementmap 8-bit: both destroy the transforms)"
)
_LIGHTMAP_RULE = (
    "the mesh with Generate Lightmap UVs off, or a Destination Lightmap Index other than 1 (the "
    "generated lightmap UVs overwrite UV channel 1, the packed bone indices)"
)
_INTERCHANGE_MESH = (
    "the bake's own <name>.glb through Interchange (Unreal 5's glTF import, which decodes COLOR_0 from "
    "sRGB so that the static-mesh build's sRGB encode returns the stored weight bytes)"
)
_NORMALS_RULE = (
    "Interchange's Recompute Normals (Common Meshes, Build) off: its generic pipeline recomputes "
    "them by default, and the skinned normal would start from the recomputed ones"
)
_LEGACY_MESH = (
    "shaders/unreal/<name>.legacy-importer.glb through the legacy glTF Importer plugin (Unreal 4.26, "
    "4.27, 5.0): its COLOR_0 is "
    "pre-linearised for the build's sRGB encode; the bake's own GLB would lose weight bytes there"
)

ENGINE = Engine(
    name="unreal",
    title="Unreal Engine",
    row_origin="top",
    uv_v="kept",
    color_bits=8,
    uv_storage="half float (exact for integers up to 2048), or float with Use Full Precision UVs",
    second_index_set="UV channel 2 (Interchange, Unreal 5.6 and later)",
    texture_format=COMPRESSION,
    import_rules=(_TEXTURE_RULE, _INTERCHANGE_MESH, _NORMALS_RULE, _LEGACY_MESH, _LIGHTMAP_RULE),
    files=files,
    mesh_copy=_LEGACY_COPY,
    importer="interchange",
)


def profile(version: str) -> Engine:
    """The Unreal profile for ``version`` (a key of :data:`VERSIONS`); ValueError for another."""
    if version not in VERSIONS:
        known = ", ".join(VERSIONS)
        raise ValueError(f"Unreal version '{version}' is not one bonevat knows (known: {known})")
    importer, reads_texcoord2 = VERSIONS[version]
    title = "Unreal Engine" if version in ("interchange", "legacy") else f"Unreal Engine {version}"
    if importer == "interchange":
        return dataclasses.replace(
            ENGINE,
            title=title,
            version=version,
            second_index_set="UV channel 2" if reads_texcoord2 else None,
            second_index_hint="" if reads_texcoord2 else "Unreal 5.6 and later read it (--engine unreal:5.6)",
            import_rules=(_TEXTURE_RULE, _INTERCHANGE_MESH, _NORMALS_RULE, _LIGHTMAP_RULE),
            mesh_copy=None,
        )
    return dataclasses.replace(
        ENGINE,
        title=title if version == "legacy" else f"{title} (legacy glTF Importer)",
        version=version,
        second_index_set=None,
        second_index_hint="Interchange in Unreal 5.6 and later reads it (--engine unreal:5.6)",
        import_rules=(_TEXTURE_RULE, _LEGACY_MESH, _LIGHTMAP_RULE),
        importer="legacy",
    )


ENGINE = dataclasses.replace(ENGINE, versioned=profile)
