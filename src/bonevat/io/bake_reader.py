"""Read a bake folder back: bonevat.json, the EXR and the encoded GLB, as a decoder sees them."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bonevat.decode import BoneTexture, ClipRows
from bonevat.encode.texture import TextureLayout
from bonevat.errors import InputError
from bonevat.io.exr import read_exr
from bonevat.io.metadata import schema_problem, upgrade
from bonevat.output import METADATA_FILE


@dataclass
class EncodedVertices:
    """One primitive of the encoded GLB, arrays as stored.

    positions, normals : (V, 3) float32; tangents : (V, 4) float32 or None
    color : (V, 4) uint8 COLOR_0; uv1, uv2 : (V, 2) float32 TEXCOORD_1/2 (uv2 None unless wide11)
    """

    positions: np.ndarray
    normals: np.ndarray | None
    tangents: np.ndarray | None
    color: np.ndarray
    uv1: np.ndarray
    uv2: np.ndarray | None
    indices: np.ndarray | None = None


@dataclass
class BakeFiles:
    folder: Path
    meta: dict
    texture: BoneTexture
    meshes: list[tuple[str, list[EncodedVertices]]]

    def clip_index(self, name: str) -> int:
        names = [c["name"] for c in self.meta["clips"]]
        if name not in names:
            raise InputError(
                self.folder / METADATA_FILE, f"has no clip named '{name}'", f"clips are: {', '.join(names)}"
            )
        return names.index(name)


def clip_rows(meta: dict) -> list[ClipRows]:
    out = []
    for c in meta["clips"]:
        sec = c.get("sections")
        runs = None if sec is None else tuple(tuple(int(x) for x in r) for r in sec["runs"])
        key_rate = 0.0 if sec is None else float(sec["key_rate"])
        out.append(
            ClipRows(c["first_row"], c["frames"], c["rate"], c["duration"], c["loop_period"], runs, key_rate)
        )
    return out


def _triangles(prim, get) -> np.ndarray | None:
    """(I,) vertex indices of a TRIANGLES primitive (generated for a non-indexed one), else None."""
    if (4 if prim.mode is None else prim.mode) != 4:
        return None
    if prim.indices is None:
        return None
    return get(prim.indices)[:, 0].astype(np.int64)


def _read_glb(path: Path) -> list[tuple[str, list[EncodedVertices]]]:
    import pygltflib

    from bonevat.io.gltf_accessors import read_accessor

    if not path.exists():
        raise InputError(path, "file not found (the bake folder is incomplete)")
    try:
        g = pygltflib.GLTF2().load(str(path))
        blob = g.binary_blob()
    except Exception as exc:
        raise InputError(path, f"cannot read GLB: {exc}") from None

    def view(i):
        bv = g.bufferViews[i]
        start = bv.byteOffset or 0
        return blob[start : start + bv.byteLength], bv.byteStride

    def get(index):
        return None if index is None else read_accessor(g, index, view)

    out = []
    for node in g.nodes:
        if node.mesh is None:
            continue
        prims = []
        for p in g.meshes[node.mesh].primitives:
            a = p.attributes
            if a.COLOR_0 is None or a.TEXCOORD_1 is None:
                raise InputError(path, f"mesh '{node.name}' lacks the packed skin (COLOR_0, TEXCOORD_1)")
            wide = g.accessors[a.COLOR_0].componentType == 5123  # UNORM16 weights
            color = np.rint(get(a.COLOR_0) * (65535.0 if wide else 255.0)).astype(
                np.uint16 if wide else np.uint8
            )
            prims.append(
                EncodedVertices(
                    positions=get(a.POSITION).astype(np.float32),
                    normals=None if a.NORMAL is None else get(a.NORMAL).astype(np.float32),
                    tangents=None if a.TANGENT is None else get(a.TANGENT).astype(np.float32),
                    color=color,
                    uv1=get(a.TEXCOORD_1).astype(np.float32),
                    uv2=None
                    if getattr(a, "TEXCOORD_2", None) is None
                    else get(a.TEXCOORD_2).astype(np.float32),
                    indices=_triangles(p, get),
                )
            )
        out.append((node.name, prims))
    return out


def read_metadata(folder: str | Path) -> dict:
    """``folder``'s bonevat.json as :data:`bonevat.io.metadata.SCHEMA` (an older schema upgraded).
    Raises InputError, one line naming the file, for a missing or unreadable file or a schema this
    bonevat does not read (a newer one, or none)."""
    folder = Path(folder)
    meta_path = folder / METADATA_FILE
    if not meta_path.exists():
        raise InputError(folder, f"is not a bake folder (no {METADATA_FILE})")
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(meta_path, f"is not valid JSON ({exc})") from None
    problem = schema_problem(meta)
    if problem:
        raise InputError(meta_path, problem)
    try:
        return upgrade(meta)
    except (KeyError, TypeError, AttributeError) as exc:
        raise InputError(meta_path, f"is incomplete for its schema {meta['schema']} ({exc!r})") from None


def read_bake(folder: str | Path) -> BakeFiles:
    """Load a bake written by ``bonevat bake``. Raises InputError naming what is missing or wrong."""
    folder = Path(folder)
    meta = read_metadata(folder)
    tex = meta["texture"]
    lay = tex["layout"]
    image = read_exr(folder / tex["file"])
    if image.shape != (tex["height"], tex["width"], 4):
        raise InputError(
            folder / tex["file"],
            f"is {image.shape[1]}×{image.shape[0]}, the metadata says {tex['width']}×{tex['height']}",
        )
    layout = TextureLayout.from_dict(meta["mode"], lay)
    # a GPU samples float16 texels into float32 registers: exact, so decode in float32
    texture = BoneTexture(image.astype(np.float32), layout, clip_rows(meta))
    meshes = _read_glb(folder / meta["meshes"]["file"])
    return BakeFiles(folder, meta, texture, meshes)


def lod_files(files: BakeFiles, level: int) -> BakeFiles:
    """``files`` with the meshes of mesh LOD ``level`` (``mesh_lods.levels``) in place of LOD 0's:
    the same texture and metadata, so :func:`bonevat.decode.evaluate` skins that LOD. Level 0 is
    ``files`` itself."""
    if level == 0:
        return files
    levels = {lv["level"]: lv for lv in files.meta.get("mesh_lods", {}).get("levels", [])}
    if level not in levels:
        raise InputError(
            files.folder / METADATA_FILE,
            f"has no mesh LOD {level}",
            f"levels are: {', '.join(map(str, [0, *levels]))}",
        )
    return BakeFiles(files.folder, files.meta, files.texture, _read_glb(files.folder / levels[level]["file"]))
