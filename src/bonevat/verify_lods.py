"""``bonevat verify`` of a bake's mesh LODs: the table mesh LOD × influences measured anew from the
files, against what bonevat.json records.

Each ``<name>_LOD<k>.glb`` is read as written and decoded through :mod:`bonevat.decode` against the
bake's texture, at the frames the bake measured (:func:`bonevat.lod.error.measured_frames`), by
the same measure (:mod:`bonevat.lod.error`). The metadata's switch distances promise that beyond
them a combination covers at most the stated pixels; that promise holds only while the files are
no farther from LOD 0 than the recorded errors. So a LOD is broken, and verify fails, when:

* a figure measured from the files (an item's ``lods[].error`` max or p99, or a switch row's
  error) exceeds the recorded one by more than :data:`LOD_AGREEMENT`; a moved vertex, a vertex
  bound to another bone, a dropped part do, as soon as they move the surface farther than the
  recorded figure;
* a switch row's promise fails for the files: the error measured from them, at the row's recorded
  distance, covers more than the recorded pixel budget (the row's ceiling, recorded distance ×
  pixels / P scene units: the distance is shorter than the files need), whatever the recorded
  errors say — a distance edited or left stale beside its error is caught here;
* a combination's error measured from the files reaches the largest item's diagonal (the
  table's absolute ceiling): its switch distance would lie where that whole mesh covers at most the
  pixel budget, so the row promises nothing a dot does not — a LOD that broken is not a LOD of the
  character, even when bonevat.json records its figures faithfully;
* a LOD file does not hold LOD 0's items (their names, in order), binds a vertex to a bone the
  texture does not hold, has positions that are not finite or triangles naming vertices it lacks,
  or a figure is missing from the metadata.
"""

from __future__ import annotations

import numpy as np

from bonevat.io.bake_reader import BakeFiles, lod_files
from bonevat.lod.error import FRAMES_PER_CLIP, INFLUENCES
from bonevat.lod.switch import (
    FOV_DEGREES,
    PIXELS,
    RESOLUTION,
    measure,
    projection_scale,
    switch_lines,
    switch_rows,
)
from bonevat.tolerances import FLOAT_EPS

#: How far a figure measured by verify may exceed the recorded one, relative to the item's
#: diagonal. Both come from the same bytes (texels, float32 positions, 8-bit weights) through the
#: same float32 decoder, so they agree unless the files changed; the margin is a hundred float32
#: ulps of a coordinate the size of the diagonal (100 × 2**-23 ≈ 1.2e-5), room for a summation
#: order that differs between the runs for vertices up to several diagonals from the origin, and
#: below a hundredth of any LOD's own error (a 50 % LOD of CesiumMan is 1e-2).
LOD_AGREEMENT = 100 * FLOAT_EPS


def lod_report(files: BakeFiles) -> dict | None:
    """The mesh-LOD section of verify's report, or None for a bake without mesh LODs.

    {"pass", "problems": [one line each], "switch": the table measured anew (``mesh_lods.switch``'s
    shape), "items": [{"name", "lods": [{"level", "error" measured, "recorded"}]}]}."""
    meta = files.meta
    lods = meta.get("mesh_lods")
    if not lods or meta["mode"] == "vertex":
        return None
    items = meta["meshes"]["items"]
    names = [i["name"] for i in items]
    problems: list[str] = []
    levels = [[prims for _, prims in files.meshes]]
    for lv in lods["levels"]:
        meshes = lod_files(files, lv["level"]).meshes
        if [n for n, _ in meshes] != names:
            problems.append(
                f"LOD {lv['level']} ({lv['file']}) holds meshes {[n for n, _ in meshes]}, not LOD 0's {names}"
            )
            continue
        problems += _bone_problems(files, lv, meshes) + _geometry_problems(lv, meshes)
        levels.append([prims for _, prims in meshes])
    if problems:
        return {"pass": False, "problems": problems, "switch": None, "items": []}
    recorded = lods.get("switch") or {}
    diagonals = [i["diagonal"] for i in items]
    per_clip = recorded.get("frames_per_clip", FRAMES_PER_CLIP)  # the frames the bake measured
    layout = meta["meshes"]["influences"]["layout"]
    errors = measure(files.texture, meta["mode"], layout, levels, diagonals, per_clip)
    switch = switch_rows(
        errors,
        diagonals,
        recorded.get("resolution", RESOLUTION),
        recorded.get("fov_degrees", FOV_DEGREES),
        recorded.get("pixels", PIXELS),
        per_clip,
    )
    out_items = []
    for item, table in zip(items, errors, strict=True):
        rows = []
        for entry in item.get("lods", []):
            k = entry["level"]
            got = table[k][4] if table else None
            rows.append({"level": k, "error": got, "recorded": entry.get("error")})
            if got is None:
                continue
            if entry.get("error") is None:
                problems.append(f"mesh '{item['name']}' LOD {k}: bonevat.json records no error")
                continue
            for stat in ("max", "p99"):
                if got[stat] > entry["error"][stat] + LOD_AGREEMENT:
                    problems.append(
                        f"mesh '{item['name']}' LOD {k} with 4 influences: {stat} {got[stat]:.3e} of its "
                        f"diagonal measured from {_file(lods, k)}, bonevat.json records "
                        f"{entry['error'][stat]:.3e}{_where(item, table, k)}"
                    )
        out_items.append({"name": item["name"], "lods": rows})
    problems += _switch_problems(recorded, switch, diagonals)
    return {"pass": not problems, "problems": problems, "switch": switch, "items": out_items}


def _file(lods: dict, k: int) -> str:
    return next((lv["file"] for lv in lods["levels"] if lv["level"] == k), f"LOD {k}")


def _where(item, table, k) -> str:
    """What the other influence counts of the same LOD measure, for the problem's line."""
    others = ", ".join(f"{_influences(m)}: {table[k][m]['max']:.2e}" for m in INFLUENCES if m != 4)
    return f" ({others})"


def _influences(m: int) -> str:
    return f"{m} influence{'s' if m > 1 else ''}"


def _switch_problems(recorded: dict, switch: dict, diagonals) -> list[str]:
    """Switch rows whose error measured anew exceeds the recorded one, whose recorded distance is
    short of the one the files need (the row's pixel-budget ceiling), or whose error reaches the
    largest item's diagonal (the table's absolute ceiling)."""
    if not recorded.get("rows"):
        return ["bonevat.json records no mesh_lods.switch rows"] if switch["rows"] else []
    got = {(r["level"], r["influences"]): r for r in switch["rows"]}
    # scene units → switch distance: P / pixels, the screen the rows were recorded for (switch_rows)
    per_unit = projection_scale(switch["resolution"], switch["fov_degrees"]) / switch["pixels"]
    largest = max(diagonals, default=0.0)
    slack = LOD_AGREEMENT * largest * per_unit  # the measures' float32 agreement, as a distance
    out = []
    for r in recorded["rows"]:
        mine = got.get((r["level"], r["influences"]))
        name = f"LOD {r['level']} with {_influences(r['influences'])}"
        if mine is None:
            out.append(f"mesh_lods.switch names LOD {r['level']}, which the bake's files do not hold")
            continue
        if mine["error"] > r["error"] + LOD_AGREEMENT:
            out.append(
                f"{name}: error {mine['error']:.3e} measured, "
                f"the switch row records {r['error']:.3e}: its distance {r['distance']:.3g} is short of "
                f"the {mine['distance']:.3g} the files need"
            )
        elif mine["distance"] > r["distance"] + slack:
            ceiling = r["distance"] / per_unit
            out.append(
                f"{name}: the files' error {mine['distance'] / per_unit:.3e} scene units exceeds the "
                f"{ceiling:.3e} its switch distance {r['distance']:.3g} allows for {switch['pixels']:g} px "
                f"at {switch['resolution']} px, {switch['fov_degrees']:g}° "
                f"(the files need {mine['distance']:.3g})"
            )
        if largest > 0 and mine["distance"] >= largest * per_unit:
            out.append(
                f"{name}: error {mine['distance'] / per_unit:.3e} scene units, as large as the largest "
                f"mesh's diagonal {largest:.3e}: at its switch distance {mine['distance']:.3g} that mesh "
                f"covers at most {switch['pixels']:g} px, so the level is no LOD of the character"
            )
    return out


def _bone_problems(files: BakeFiles, lv: dict, meshes) -> list[str]:
    """Vertices of a LOD bound to bones the texture does not hold (the decoder would read past it)."""
    from bonevat.decode import unpack_influences

    layout = files.meta["meshes"]["influences"]["layout"]
    bones = len(files.meta["bones"])
    out = []
    for name, prims in meshes:
        for p in prims:
            b, w = unpack_influences(p.color, p.uv1, p.uv2, layout)
            bad = np.flatnonzero(
                np.any((b >= bones) & (w > 0), axis=1) | np.any(b >= files.texture.layout.bones, axis=1)
            )
            if len(bad):
                out.append(
                    f"LOD {lv['level']} ({lv['file']}) mesh '{name}': {len(bad)} vertices bound to bones "
                    f"beyond the skeleton's {bones} (first: vertex {int(bad[0])})"
                )
    return out


def _geometry_problems(lv: dict, meshes) -> list[str]:
    """Positions that are not finite, triangles that name vertices the primitive lacks."""
    out = []
    for name, prims in meshes:
        for p in prims:
            where = f"LOD {lv['level']} ({lv['file']}) mesh '{name}'"
            if not np.isfinite(p.positions).all():
                out.append(f"{where}: positions that are not finite")
            if (
                p.indices is not None
                and len(p.indices)
                and (p.indices.min() < 0 or p.indices.max() >= len(p.positions))
            ):
                out.append(f"{where}: triangles name vertex {int(p.indices.max())} of {len(p.positions)}")
    return out


def lod_text(section: dict) -> list[str]:
    """verify's terminal lines of the section."""
    lines = []
    if section["switch"] is not None:
        lines += switch_lines(section["switch"])
    for p in section["problems"]:
        lines.append(f"  broken LOD: {p}")
    verdict = "hold" if section["pass"] else "do NOT hold"
    lines.append(f"  mesh LODs: the recorded errors and switch distances {verdict} for the LOD files")
    return lines
