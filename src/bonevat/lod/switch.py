"""The table mesh LOD × influences: each combination's error against LOD 0 with 4 influences, and
the distance beyond which it stays within a pixel budget (docs/shaders.md, "Choosing the switch
distance"; docs/lods.md).

A vertex error e (scene units) at view distance d covers about e · P / d pixels, P = (H / 2) /
tan(fov_y / 2) the perspective projection's scale for a viewport H pixels high; so a combination
whose largest error is e keeps within B pixels from d = e · P / B on. A character switches as one:
e is the largest over its items of (relative error × the item's diagonal).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from bonevat.decode import BoneTexture, ClipRows
from bonevat.lod.error import (
    FRAMES_PER_CLIP,
    INFLUENCES,
    frame_texels,
    item_errors,
    lod_mesh,
    measured_frames,
)

#: The reference screen of ``mesh_lods.switch``: a 1080-pixel-high viewport, a 60° vertical field of
#: view, one pixel of budget. A consumer with others rescales the distances (see switch_rows).
RESOLUTION = 1080
FOV_DEGREES = 60.0
PIXELS = 1.0


def projection_scale(resolution: float = RESOLUTION, fov_degrees: float = FOV_DEGREES) -> float:
    """P = (H / 2) / tan(fov_y / 2): pixels covered by one scene unit at unit distance."""
    return (resolution / 2.0) / math.tan(math.radians(fov_degrees) / 2.0)


def measure(
    texture: BoneTexture, mode: str, layout: str, levels: list[list], diagonals, per_clip: int | None = None
) -> list[list[dict[int, dict]] | None]:
    """Per item, its table (:func:`bonevat.lod.error.item_errors`): levels[k][i] is item i's
    primitives at level k (levels[0] LOD 0), each read by :func:`bonevat.lod.error.lod_mesh`;
    measured at :func:`bonevat.lod.error.measured_frames` of the texture's clips, decoded in float32
    as a GPU does."""
    frames = measured_frames(texture.clips) if per_clip is None else measured_frames(texture.clips, per_clip)
    texels = frame_texels(texture, frames).astype(np.float32)
    pivots = texture.pivots.astype(np.float32)
    out = []
    for i, diag in enumerate(diagonals):
        meshes = [lod_mesh(level[i], layout) for level in levels]
        out.append(item_errors(mode, meshes, texels, pivots, float(diag)))
    return out


def switch_rows(
    errors: list[list[dict[int, dict]] | None],
    diagonals,
    resolution: float = RESOLUTION,
    fov_degrees: float = FOV_DEGREES,
    pixels: float = PIXELS,
    frames_per_clip: int = FRAMES_PER_CLIP,
) -> dict:
    """``mesh_lods.switch``: for every level k and influence count m, the largest relative error
    over the items ("error", each item's max over its diagonal) and the distance beyond which the
    combination covers at most ``pixels`` (the largest absolute error over the items × P / pixels).
    Items without a measure (no triangle) do not count. ``frames_per_clip`` records what the errors
    were measured at (:func:`bonevat.lod.error.measured_frames`), so verify measures the same
    frames. Another screen rescales a distance by (H' / H) · (tan(fov / 2) / tan(fov' / 2)) ·
    (pixels / pixels')."""
    scale = projection_scale(resolution, fov_degrees)
    measured = [(e, float(d)) for e, d in zip(errors, diagonals, strict=True) if e]
    levels = max((len(e) for e, _ in measured), default=0)
    rows = []
    for k in range(levels):
        for m in INFLUENCES:
            rel = max(e[k][m]["max"] for e, _ in measured)
            absolute = max(e[k][m]["max"] * d for e, d in measured)
            rows.append({"level": k, "influences": m, "error": rel, "distance": absolute * scale / pixels})
    return {
        "resolution": resolution,
        "fov_degrees": fov_degrees,
        "pixels": pixels,
        "frames_per_clip": frames_per_clip,
        "rows": rows,
    }


def result_texture(result) -> BoneTexture:
    """The bone texture of an in-memory :class:`bonevat.baked.BakeResult`, as :func:`read_bake`
    would read it back (float32 texels of the image as written)."""
    rows = [ClipRows(c.first_row, c.frames, c.rate, c.duration, c.period) for c in result.clips]
    return BoneTexture(result.image.astype(np.float32), result.layout, rows)


def measure_result(result, lod_meshes: list[list]) -> tuple[list, dict]:
    """(errors, switch) of a bake's LODs: ``lod_meshes[j]`` the :class:`bonevat.baked.EncodedMesh`
    list of level j + 1, in the order of ``result.meshes``. What verify measures anew from the files
    (the same texels, vertices and arithmetic)."""
    levels = [[m.primitives for m in result.meshes]] + [[m.primitives for m in lod] for lod in lod_meshes]
    errors = measure(
        result_texture(result), result.layout.mode, result.influences.name, levels, result.diagonals
    )
    return errors, switch_rows(errors, result.diagonals)


def with_lod_errors(result):
    """``result`` with its mesh LODs' table and switch rows (:func:`measure_result`); unchanged
    without mesh LODs."""
    levels = getattr(result, "mesh_lods", None)
    if not levels:
        return result
    errors, switch = measure_result(result, [lv.meshes for lv in levels])
    return dataclasses.replace(result, mesh_lod_error=errors, mesh_lod_switch=switch)


def switch_lines(switch: dict, levels: int | None = None) -> list[str]:
    """The bake report's and verify's lines of the table."""
    rows = switch["rows"]
    head = (
        f"  mesh LOD × influences (error vs LOD 0 with 4, of the diagonal; switch distance for "
        f"{switch['pixels']:g} px at {switch['resolution']} px, {switch['fov_degrees']:g}° fov):"
    )
    lines = [head, "    LOD  " + "".join(f"{f'{m} infl.':>22}" for m in INFLUENCES)]
    for k in sorted({r["level"] for r in rows}):
        cells = {r["influences"]: r for r in rows if r["level"] == k}
        text = "".join(f"{_cell(cells.get(m)):>22}" for m in INFLUENCES)
        lines.append(f"    {k:>3}  {text}")
    return lines


def _cell(row: dict | None) -> str:
    return "-" if row is None else f"{row['error']:.2e} @ {row['distance']:.3g}"
