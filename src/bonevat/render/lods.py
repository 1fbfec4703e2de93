"""Mesh LODs in the preview: which level each instance draws, and that level's meshes.

A bake with mesh LODs (bonevat.json ``mesh_lods``) has, beside its GLB, one GLB per level k >= 1
with the same mesh items, encoding and bone texture, only fewer vertices. The preview draws one
level for every instance (``--lod K``), or picks each instance's level from its distance to the
camera and the measured switch distances (``--lod auto``): level k is drawn at or beyond its
switch distance, where its screen error is within the bake's pixel budget.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from bonevat.engines.lod_switch import switch_rows, view_distances
from bonevat.errors import InputError
from bonevat.io.bake_reader import BakeFiles, _read_glb
from bonevat.output import METADATA_FILE

AUTO = "auto"


def level_files(meta: dict) -> dict[int, str]:
    """Level → GLB file name: 0 the bake's own GLB, then each ``mesh_lods.levels`` entry."""
    out = {0: meta["meshes"]["file"]}
    for lv in (meta.get("mesh_lods") or {}).get("levels", []):
        out[int(lv["level"])] = lv["file"]
    return out


def check_level(files: BakeFiles, lod: int | str) -> None:
    """Raise InputError unless ``lod`` is a level the bake has, or ``auto`` with switch distances."""
    levels = level_files(files.meta)
    if lod == AUTO:
        if len(levels) == 1:
            raise InputError(
                files.folder / METADATA_FILE, "has no mesh LODs", "bake with --lods, or leave --lod out"
            )
        if not switch_rows(files.meta):
            raise InputError(
                files.folder / METADATA_FILE,
                "has no mesh LOD switch distances (mesh_lods.switch)",
                f"pass --lod with a level: {', '.join(map(str, levels))}",
            )
        return
    if lod not in levels:
        raise InputError(
            files.folder / METADATA_FILE,
            f"has no mesh LOD {lod}",
            f"its levels are {', '.join(map(str, levels))}",
        )


def lod_files(files: BakeFiles, level: int) -> BakeFiles:
    """``files`` with the meshes of LOD ``level`` (0: unchanged): the same texture and metadata,
    so the decoder (:func:`bonevat.decode.evaluate`) skins the LOD as the shaders do."""
    if level == 0:
        return files
    name = level_files(files.meta)[level]
    meshes = _read_glb(files.folder / name)
    want = [n for n, _ in files.meshes]
    if [n for n, _ in meshes] != want:
        raise InputError(
            files.folder / name,
            f"holds meshes {[n for n, _ in meshes]}, not LOD 0's {want}",
            "a LOD GLB has LOD 0's mesh items in LOD 0's order",
        )
    return dataclasses.replace(files, meshes=meshes)


def pick_levels(distance: np.ndarray, switch: dict[int, float]) -> np.ndarray:
    """(N,) level per instance: the coarsest level whose switch distance the instance is at or
    beyond, else 0."""
    out = np.zeros(len(distance), np.int64)
    for level in sorted(switch):
        out[distance >= switch[level]] = np.maximum(out[distance >= switch[level]], level)
    return out


def instance_levels(
    meta: dict, offsets: np.ndarray, eye: np.ndarray, lod: int | str, height: int, fov_degrees: float
) -> np.ndarray:
    """(N,) the level each instance draws: ``lod`` for all, or (``auto``) picked by the distance
    from ``eye`` to the centre of the instance's clip bounds."""
    if lod != AUTO:
        return np.full(len(offsets), int(lod), np.int64)
    lo = np.min([c["bounds"]["min"] for c in meta["clips"]], axis=0)
    hi = np.max([c["bounds"]["max"] for c in meta["clips"]], axis=0)
    centres = offsets[:, :3].astype(np.float64) + (lo + hi) / 2
    distance = np.linalg.norm(centres - eye, axis=1)
    return pick_levels(distance, view_distances(meta, height, fov_degrees))


def draw_runs(levels: np.ndarray) -> tuple[np.ndarray, list[tuple[int, int, int]]]:
    """The instances in level order (a stable sort) and one (level, first instance, count) run
    per level drawn: one instanced draw each."""
    order = np.argsort(levels, kind="stable")
    runs = []
    for level in np.unique(levels):
        idx = np.flatnonzero(levels[order] == level)
        runs.append((int(level), int(idx[0]), len(idx)))
    return order, runs
