"""``bonevat.json``: the versioned entry point of a bake. The schema is documented in docs/metadata.md
and published as a JSON Schema (draft 2020-12) in ``bonevat/schema/`` (:func:`schema_document`)."""

from __future__ import annotations

import copy
import json

import numpy as np

from bonevat import __version__
from bonevat.encode.layout import FIRST_FRAME_ROW, INFLUENCE_LAYOUTS, TEXEL_LAYOUTS

SCHEMA = "bonevat/2"
#: The JSON Schema of :data:`SCHEMA`, a file of the package.
SCHEMA_FILE = "schema/bonevat-2.schema.json"
TEXTURE_FORMATS = {"half": "RGBA16F", "float": "RGBA32F"}


def _vec(a) -> list[float]:
    return [float(x) for x in np.asarray(a)]


def _rows(m) -> list[list[float]]:
    return [[float(x) for x in row] for row in np.asarray(m)]


def socket_meta(names) -> dict:
    """``sockets``: the bones a prop may follow (every bone of the texture: weighted or not, each
    has its animated transform) and how their transform is formed from the bake."""
    return {
        "bones": list(names),
        "transform": "G(t) = D(t) · bones[i].bind, D(t) bone i's skinning transform at clip time t",
        "shader": "bv_bone_transform",
    }


def build_metadata(result, files: dict[str, str]) -> dict:
    """The metadata dict of a :class:`bonevat.bake.BakeResult`; ``files`` names the written files."""
    sk = result.character.skeleton
    scene = result.character.scene
    spec = TEXEL_LAYOUTS[result.layout.mode]
    infl = INFLUENCE_LAYOUTS[result.influences.name]
    from pathlib import Path

    return {
        "schema": SCHEMA,
        "tool": {"name": "bonevat", "version": __version__},
        "name": result.name,
        "source": {
            "file": Path(scene.path).name,
            "path": str(Path(scene.path).resolve()),
            "sha256": scene.sha256,
            **scene.source_info,
        },
        "sources": [
            {
                "file": Path(sc.path).name,
                "path": str(Path(sc.path).resolve()),
                "sha256": sc.sha256,
                **sc.source_info,
            }
            for sc in (result.character.sources or [scene])
        ],
        "rebind": result.options.rebind,
        "mode": result.layout.mode,
        "precision": result.precision,
        "fps": result.options.fps,
        "texture": {
            "file": files["texture"],
            "width": result.layout.width,
            "height": result.layout.height,
            "format": TEXTURE_FORMATS[result.precision],
            "bytes": result.texture_bytes,
            "sampling": {"filter": "nearest", "mipmaps": False, "srgb": False, "compression": "none"},
            "layout": {
                **result.layout.to_dict(),
                "texels": list(spec.texels),
                "pivot": spec.pivot,
                "first_frame_row": FIRST_FRAME_ROW,
                "interpolation": spec.interpolation,
            },
        },
        "root_motion": root_motion_meta(result),
        "bones": [
            {"name": n, "parent": int(p), "pivot": _vec(pv), "bind": _rows(b)}
            for n, p, pv, b in zip(sk.names, sk.parents, sk.pivots, sk.bind_matrices, strict=True)
        ],
        "sockets": socket_meta(sk.names),
        "clips": [
            {
                "name": c.name,
                "first_row": c.first_row,
                "frames": c.frames,
                "rate": c.rate,
                **rate_fraction(c),
                "duration": c.duration,
                "source_start": c.start,
                "closed": c.closed,
                "loop_period": c.period,
                "bounds": {"min": _vec(c.bounds_min), "max": _vec(c.bounds_max)},
                **({} if c.root_displacement is None else {"root_motion": root_clip(c)}),
                "sampling": sampling_meta(result, c),
            }
            for c in result.clips
        ],
        "meshes": {
            "file": files["meshes"],
            "bind_to_scene": np.asarray(result.character.bind_to_scene).tolist(),
            "influences": {
                "layout": infl.name,
                "weight_bits": result.options.weight_bits,
                "max_bones": infl.max_bones,
                "w0_low_bits": infl.w0_low_bits if result.options.weight_bits == 8 else 0,
                "per_vertex": 4,
                "channels": [
                    {
                        "attribute": ch.attribute,
                        "channel": ch.channel,
                        "storage": ch.storage,
                        "value": ch.formula,
                    }
                    for ch in infl.channels
                ],
                "decode": list(infl.decode),
            },
            "items": [
                {
                    "name": m.name,
                    "vertices": m.vertex_count,
                    "primitives": len(m.primitives),
                    "rigid": m.rigid,
                    "diagonal": float(result.diagonals[i]),
                    "vertex_attribute_bytes": int(
                        sum(a.nbytes for p in m.primitives for a in p.attributes.values())
                    ),
                    "bounds": [
                        {"clip": c.name, "min": _vec(c.mesh_bounds[i][0]), "max": _vec(c.mesh_bounds[i][1])}
                        for c in result.clips
                    ],
                    **_lod_error(result, i),
                    **_mesh_lods(result, i),
                }
                for i, m in enumerate(result.meshes)
            ],
        },
        **mesh_lods_meta(result, files),
        "memory": {
            "texture_bytes": result.texture_bytes,
            "vertex_attribute_bytes": result.vertex_attribute_bytes,
            "vertex_vat_bytes": result.vertex_vat_bytes,
            "vertex_vat_formula": "vertices × frames × 16 (RGBA16F position + RGBA16F normal)",
        },
        "accuracy": {
            "texture_drift": result.texture_drift,
            "transform_fit_error": result.fit_error,
            "diagonal": result.scene_diagonal,
            "units": "scene units, worst vertex over every sampled frame",
        },
        "warnings": [
            {"code": w.code, "message": w.message, "amount": w.amount} for w in result.warnings if w.loss
        ],
        "notes": [{"code": w.code, "message": w.message} for w in result.warnings if not w.loss],
    }


def root_motion_meta(result) -> dict:
    """``root_motion``: whether the bake extracted the root's ground motion, and where its curve is."""
    if result.root_bone is None:
        return {"mode": "keep", "bone": None, "slot": None}
    return {
        "mode": "extract",
        "bone": result.character.skeleton.names[result.root_bone],
        "slot": result.layout.bones - 1,
        "texel": 0,
        "value": "(x, z, yaw) − displacement · phase, 0; phase = τ / loop_period",
        "axes": "x, z: the ground plane (glTF is Y-up); yaw: radians about +Y, applied first",
    }


def root_clip(clip) -> dict:
    d = clip.root_displacement
    return {"displacement": _vec(d), "distance": float(np.hypot(d[0], d[1]))}


def dumps(meta: dict) -> str:
    return json.dumps(meta, indent=2) + "\n"


# --- influencelod ---


def _lod_error(result, i: int) -> dict:
    """{"lod_error": …} of mesh ``i`` where the bake measured it (not for the vertex mode)."""
    lods = getattr(result, "lod_error", None)
    return {"lod_error": lods[i]} if lods and lods[i] else {}


def _fraction(rate) -> list[int] | None:
    return None if rate is None else [rate.numerator, rate.denominator]


def rate_fraction(clip) -> dict:
    """{"rate_fraction": [numerator, denominator]}: the clip's frame rate exactly (``rate`` is its
    nearest double), when the bake chose its grid; and for frames in sections, {"sections":
    {"key_rate", "key_rate_fraction", "runs": [[K, F, m], ...]}} (:class:`bonevat.decode.ClipRows`)."""
    g = clip.grid
    if g is None:
        return {}
    out = {"rate_fraction": _fraction(g.grid.exact)}
    if g.grid.sectioned:
        kr = g.grid.key_rate
        runs = [[int(k), int(f), int(m)] for k, f, m in g.grid.sections]
        out["sections"] = {"key_rate": float(kr), "key_rate_fraction": _fraction(kr), "runs": runs}
    return out


# --- mesh LODs (bonevat.lod) ---


def mesh_lods_meta(result, files: dict) -> dict:
    """{"mesh_lods": {"levels": [...]}} of a bake with mesh LODs; {} without (the key is absent)."""
    levels = getattr(result, "mesh_lods", None)
    if not levels:
        return {}
    return {
        "mesh_lods": {
            "levels": [
                {
                    "level": lv.level,
                    "file": files.get(f"lod{lv.level}", lv.file(result.name)),
                    "requested": lv.requested,
                    "source": lv.source,
                }
                for lv in levels
            ],
            **({"switch": result.mesh_lod_switch} if getattr(result, "mesh_lod_switch", None) else {}),
        }
    }


def _mesh_lods(result, i: int) -> dict:
    """{"lods": [...]} of mesh item ``i``: each level's size and how far it got."""
    levels = getattr(result, "mesh_lods", None)
    if not levels:
        return {}
    return {
        "lods": [
            {
                "level": lv.level,
                "vertices": lv.items[i].mesh.vertex_count,
                "triangles": lv.items[i].triangles,
                "reached": lv.items[i].reached,
                "vertex_attribute_bytes": lv.items[i].vertex_attribute_bytes,
                **_mesh_lod_error(result, i, lv.level),
            }
            for lv in levels
        ]
    }


def _mesh_lod_error(result, i: int, level: int) -> dict:
    """{"error": {"max", "p99"}} of item ``i`` at mesh LOD ``level`` with 4 influences, where the
    bake measured it (:mod:`bonevat.lod.switch`)."""
    table = (getattr(result, "mesh_lod_error", None) or [None] * (i + 1))[i]
    return {"error": dict(table[level][4])} if table else {}


def sampling_meta(result, clip) -> dict:
    """How the clip's rate was chosen (:class:`bonevat.stages.grids.ClipGrid`) and what it costs."""
    g = clip.grid
    out = {"bytes": result.clip_bytes(clip)}
    if g is None:
        return out
    return {
        "how": g.how,
        "base_rate": None if g.base_rate is None else float(g.base_rate),
        "base_rate_fraction": _fraction(g.base_rate),
        "multiple": g.multiple,
        "capped": g.capped,
        "midpoint": g.midpoint,
        "reason": g.reason,
        **out,
    }


# --- reading: the schemas this bonevat reads, and the upgrade of each older one ---


def _from_1(meta: dict) -> dict:
    """bonevat/1 → bonevat/2. /2 makes required what /1 bakes wrote only once bonevat had it: the
    keys are filled with the values every /1 bake without them was made with (one texture row per
    frame, no w0 low bits, root motion kept in the bones)."""
    meta = copy.deepcopy(meta)
    lay = meta["texture"]["layout"]
    lay.setdefault("slots", lay["block_width"] // lay["texels_per_bone"])
    lay.setdefault("slots_per_row", lay["slots"])
    lay.setdefault("rows_per_frame", 1)
    meta["meshes"]["influences"].setdefault("w0_low_bits", 0)
    meta.setdefault("root_motion", {"mode": "keep", "bone": None, "slot": None})
    meta["schema"] = "bonevat/2"
    return meta


#: schema → the function that carries a file of it one version on; :data:`SCHEMA` needs none.
UPGRADES = {"bonevat/1": _from_1}
READABLE = (*UPGRADES, SCHEMA)


def schema_problem(meta) -> str | None:
    """Why a parsed bonevat.json is not one this bonevat reads (its ``schema``), or None."""
    if not isinstance(meta, dict):
        return f"holds a JSON {type(meta).__name__}, not a bonevat.json object"
    if "schema" not in meta:
        return f"has no 'schema' key; this bonevat reads {' and '.join(READABLE)}"
    found = meta["schema"]
    if found not in READABLE:
        shown = json.dumps(found)
        if len(shown) > 60:
            shown = shown[:57] + "..."
        return f"has schema {shown}; this bonevat reads {' and '.join(READABLE)}"
    return None


def upgrade(meta: dict) -> dict:
    """``meta`` (of a schema in :data:`READABLE`) as :data:`SCHEMA`; the argument is not changed."""
    while meta["schema"] != SCHEMA:
        meta = UPGRADES[meta["schema"]](meta)
    return meta


def schema_document() -> dict:
    """The JSON Schema of :data:`SCHEMA` as shipped in the package (validate with ``jsonschema``)."""
    from importlib.resources import files

    return json.loads(files("bonevat").joinpath(SCHEMA_FILE).read_text(encoding="utf-8"))
