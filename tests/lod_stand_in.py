"""Mesh LODs for the stadium tests and bench while the bake does not write them yet.

Writes ``<name>_LOD<k>.glb`` beside a bake (the structure of the bake's own GLB: same nodes, meshes,
materials and skin attributes, fewer vertices and triangles) and the ``mesh_lods`` metadata of the
mesh-LOD contract into its bonevat.json. The triangles come from meshoptimizer's plain ``simplify``
(positions only, borders locked so UV seams do not open), the vertices are those the kept triangles
use, in their original order. The switch rows are the contract's formula applied to a stand-in
error: meshoptimizer's own reported error (relative to the mesh's extent) plus the bake's
influence-LOD ``lod_error`` max, a bound by the triangle inequality, not the loderr measure.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from bonevat.io.gltf_accessors import COMPONENT_DTYPES, TYPE_WIDTHS

RESOLUTION, FOV_DEGREES, PIXELS = 1080, 60.0, 1.0
GEOMETRY = ("POSITION", "NORMAL", "TANGENT", "TEXCOORD_0")
SKIN = ("TEXCOORD_1", "TEXCOORD_2", "COLOR_0")


def _read(g, blob: bytes, index: int) -> np.ndarray:
    a = g.accessors[index]
    bv = g.bufferViews[a.bufferView]
    dtype = COMPONENT_DTYPES[a.componentType]
    width = TYPE_WIDTHS[a.type]
    start = (bv.byteOffset or 0) + (a.byteOffset or 0)
    assert not bv.byteStride or bv.byteStride == np.dtype(dtype).itemsize * width
    return np.frombuffer(blob, dtype, count=a.count * width, offset=start).reshape(a.count, width)


def _append(g, blob: bytearray, like: int, array: np.ndarray, target: int) -> int:
    import pygltflib

    blob.extend(b"\0" * ((-len(blob)) % 4))
    g.bufferViews.append(
        pygltflib.BufferView(buffer=0, byteOffset=len(blob), byteLength=array.nbytes, target=target)
    )
    blob.extend(np.ascontiguousarray(array).tobytes())
    old = g.accessors[like]
    acc = pygltflib.Accessor(
        bufferView=len(g.bufferViews) - 1,
        componentType=old.componentType,
        count=len(array),
        type=old.type,
        normalized=old.normalized,
    )
    if old.min is not None:
        acc.min = [float(x) for x in array.min(axis=0)]
        acc.max = [float(x) for x in array.max(axis=0)]
    g.accessors.append(acc)
    return len(g.accessors) - 1


def _simplify(indices: np.ndarray, positions: np.ndarray, fraction: float) -> tuple[np.ndarray, float]:
    import meshoptimizer

    out = np.zeros_like(indices)
    err = np.zeros(1, dtype=np.float32)
    target = max(3, int(len(indices) * fraction) // 3 * 3)
    n = meshoptimizer.simplify(
        out,
        indices,
        np.ascontiguousarray(positions, dtype=np.float32),
        target_index_count=target,
        target_error=1.0,
        options=meshoptimizer.SIMPLIFY_LOCK_BORDER,
        result_error=err,
    )
    return out[:n], float(err[0])


def write_lods(folder: Path, fractions=(0.5, 0.2, 0.05)) -> dict:
    """Write the LOD GLBs and the mesh_lods metadata into the bake in ``folder``; returns the metadata."""
    import pygltflib

    folder = Path(folder)
    meta = json.loads((folder / "bonevat.json").read_text())
    src = folder / meta["meshes"]["file"]
    items = meta["meshes"]["items"]
    for item in items:
        item["lods"] = []
    levels = []
    geometric = {}  # level → worst stand-in relative error over the items
    for level, fraction in enumerate(fractions, start=1):
        g = pygltflib.GLTF2().load(str(src))
        orig = g.binary_blob()
        blob = bytearray(orig)
        worst = 0.0
        item = 0
        for node in g.nodes:
            if node.mesh is None:
                continue
            verts = tris = nbytes = 0
            for p in g.meshes[node.mesh].primitives:
                idx = _read(g, orig, p.indices)[:, 0].astype(np.uint32)
                pos = _read(g, orig, p.attributes.POSITION)
                kept, err = _simplify(idx, pos, fraction)
                worst = max(worst, err)
                used, remap = np.unique(kept, return_inverse=True)
                for name in (*GEOMETRY, *SKIN):
                    a = getattr(p.attributes, name, None)
                    if a is None:
                        continue
                    data = _read(g, orig, a)[used]
                    nbytes += data.nbytes if name in SKIN else 0
                    setattr(p.attributes, name, _append(g, blob, a, data, 34962))
                p.indices = _append(g, blob, p.indices, remap.astype(np.uint32).reshape(-1, 1), 34963)
                verts += len(used)
                tris += len(kept) // 3
            lod0 = items[item]
            tri0 = _triangle_count(meta, folder, item)
            lod0["lods"].append(
                {
                    "level": level,
                    "vertices": verts,
                    "triangles": tris,
                    "reached": tris / tri0,
                    "vertex_attribute_bytes": nbytes,
                }
            )
            item += 1
        g.buffers[0].byteLength = len(blob)
        g.set_binary_blob(bytes(blob))
        name = f"{Path(meta['meshes']['file']).stem}_LOD{level}.glb"
        g.save_binary(str(folder / name))
        levels.append({"level": level, "file": name, "requested": fraction, "source": "generated"})
        geometric[level] = worst
    meta["mesh_lods"] = {"levels": levels, "switch": _switch(meta, geometric)}
    (folder / "bonevat.json").write_text(json.dumps(meta, indent=2) + "\n")
    return meta


def _triangle_count(meta: dict, folder: Path, item: int) -> int:
    from bonevat.io.bake_reader import _read_glb

    key = str(folder)
    if key not in _TRIS:
        meshes = _read_glb(folder / meta["meshes"]["file"])
        _TRIS[key] = [sum(len(p.indices) // 3 for p in prims) for _, prims in meshes]
    return _TRIS[key][item]


_TRIS: dict[str, list[int]] = {}


def _switch(meta: dict, geometric: dict[int, float]) -> dict:
    diag = max(i["diagonal"] for i in meta["meshes"]["items"])
    scale = (RESOLUTION / 2) / math.tan(math.radians(FOV_DEGREES) / 2) / PIXELS
    rows = []
    items = meta["meshes"]["items"]

    def infl_error(m: int) -> float:
        return max(i.get("lod_error", {}).get(str(m), {}).get("max", 0.0) for i in items)

    for level in [0, *geometric]:
        for m in (4, 2, 1):
            infl = infl_error(m) - infl_error(4)
            error = geometric.get(level, 0.0) + max(0.0, infl)
            rows.append({"level": level, "influences": m, "error": error, "distance": error * diag * scale})
    return {"resolution": RESOLUTION, "fov_degrees": FOV_DEGREES, "pixels": PIXELS, "rows": rows}
