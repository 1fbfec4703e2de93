"""One entry point for every source format: the file's suffix picks its reader.

glTF is read by bonevat's own reader; USD through Pixar's UsdSkel (:mod:`bonevat.io.usd_reader`,
the ``usd`` extra);
FBX and .blend through Blender's importer and glTF exporter (:mod:`bonevat.io.blender_reader`,
the ``blender`` extra). Each returns the same :class:`~bonevat.model.Scene`, so everything
after reading (combining, baking, verifying) is one pipeline whatever the format.
"""

from __future__ import annotations

from pathlib import Path

from bonevat.errors import InputError
from bonevat.model import Scene

GLTF_SUFFIXES = (".glb", ".gltf")
USD_SUFFIXES = (".usd", ".usda", ".usdc", ".usdz")
BLENDER_SUFFIXES = (".fbx", ".blend")
SUFFIXES = GLTF_SUFFIXES + USD_SUFFIXES + BLENDER_SUFFIXES


def source_format(path: str | Path) -> str:
    """ "gltf" or "usd" by the file's suffix. Raises InputError for any other."""
    suffix = Path(path).suffix.lower()
    if suffix in GLTF_SUFFIXES:
        return "gltf"
    if suffix in USD_SUFFIXES:
        return "usd"
    if suffix in BLENDER_SUFFIXES:
        return "blender"
    raise InputError(
        path, f"unsupported file type '{Path(path).suffix}'", f"bonevat reads {'/'.join(SUFFIXES)}"
    )


def read_source(path: str | Path) -> Scene:
    """Read any supported source into a Scene. Raises InputError naming the file."""
    kind = source_format(path)
    if kind == "usd":
        from bonevat.io.usd_reader import read_usd

        return read_usd(path)
    if kind == "blender":
        from bonevat.io.blender_reader import read_blender_source

        return read_blender_source(path)
    from bonevat.io.gltf_reader import read_gltf

    return read_gltf(path)
