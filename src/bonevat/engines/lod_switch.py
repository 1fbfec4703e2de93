"""A bake's mesh-LOD switch distances in each engine's own LOD unit (docs/engines/*.md).

``bonevat.json`` gives, per level k >= 1, a distance d_k (scene units) beyond which LOD k's screen
error is within ``pixels`` at a vertical resolution H and vertical field of view φ
(``mesh_lods.switch``). For a view of H' pixels, field of view φ' and a budget of p' pixels the same
guarantee holds from

    d'_k = d_k · (H' / H) · tan(φ / 2) / tan(φ' / 2) · (pixels / p')

Each engine takes that as:

- Godot: ``GeometryInstance3D.visibility_range_begin`` / ``_end``, distances from the camera to the
  centre of the instance's world AABB (``RendererSceneCull::_visibility_range_check``);
- Unity: ``LOD.screenRelativeTransitionHeight``, the group's world size over the view's height at
  that distance, ``size / (2 · distance · tan(fov / 2))`` (SRP Core ``LODRenderingUtils``), which does
  not depend on φ' once d' is put in: the pixel budget is what fixes it;
- Unreal: a static mesh LOD's ``ScreenSize``, the bounds sphere's projected diameter over the view
  (``ComputeBoundsScreenSize``: 2 · ½ · cot(fov / 2) · R / distance for the screen's short side).

Each function gives LOD 0 first, then the levels the switch rows name (the rows for the most
influences: a shader that skins with every influence the bake holds).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


def switch_rows(meta: dict) -> list[dict]:
    """The ``mesh_lods.switch`` rows of the largest influence count, one per level >= 1, in order."""
    switch = (meta.get("mesh_lods") or {}).get("switch") or {}
    rows = [r for r in switch.get("rows", []) if int(r["level"]) >= 1]
    if not rows:
        return []
    most = max(int(r["influences"]) for r in rows)
    return sorted((r for r in rows if int(r["influences"]) == most), key=lambda r: r["level"])


def view_distances(
    meta: dict, height: int, fov_degrees: float, pixels: float | None = None
) -> dict[int, float]:
    """Level → the distance d'_k for a view ``height`` pixels tall with vertical field of view
    ``fov_degrees`` and a budget of ``pixels`` (default: the metadata's)."""
    switch = meta["mesh_lods"]["switch"]
    budget = switch["pixels"] if pixels is None else pixels
    scale = (
        (height / switch["resolution"])
        * (math.tan(math.radians(switch["fov_degrees"]) / 2) / math.tan(math.radians(fov_degrees) / 2))
        * (switch["pixels"] / budget)
    )
    return {int(r["level"]): float(r["distance"]) * scale for r in switch_rows(meta)}


def chain(distances: dict[int, float]) -> list[tuple[int, float]]:
    """(level, distance) of the levels an engine's chain of LODs draws, in order: at a distance x the
    coarsest level whose distance is at most x (as ``bonevat preview --lod auto`` picks). A level
    with a distance beyond a coarser level's is never that: it is left out (a LODGroup or a chain of
    visibility ranges needs increasing switches)."""
    out, nearest = [], math.inf
    for level in sorted(distances, reverse=True):
        if distances[level] < nearest:
            nearest = distances[level]
            out.append((level, nearest))
    return out[::-1]


@dataclass(frozen=True)
class GodotRange:
    """One LOD mesh instance's ``visibility_range_begin``, ``_end`` and their margins (0: none)."""

    level: int
    begin: float
    end: float
    margin: float


def godot_ranges(
    meta: dict,
    height: int,
    fov_degrees: float,
    pixels: float | None = None,
    margin: float = 0.0,
    radius: float = 0.0,
) -> list[GodotRange]:
    """The visibility ranges of LOD 0, 1, ... for a Godot camera (``Camera3D.fov`` is vertical with
    the default ``keep_aspect``). Godot measures from the centre of the instance's AABB: ``radius``
    is how far nearer than that centre a drawn character may stand (0 for one character whose
    AABB is centred on it; a MultiMesh cell's half-diagonal for a cell of instances). With a
    ``margin`` (hysteresis, visibility_range_fade_mode disabled) each switch moves out by it, so a
    level is never drawn nearer than its distance: begin = d' + radius + margin, the previous
    level's end the same."""
    steps = chain(view_distances(meta, height, fov_degrees, pixels))
    edges = [d + radius + margin for _, d in steps]
    levels = [0, *(level for level, _ in steps)]
    out = []
    for i, level in enumerate(levels):
        begin = 0.0 if i == 0 else edges[i - 1]
        end = edges[i] if i < len(edges) else 0.0  # 0: no end
        out.append(GodotRange(level, begin, end, margin))
    return out


def unity_transition_heights(
    meta: dict, height: int, size: float, pixels: float | None = None, lod_bias: float = 1.0
) -> list[tuple[int, float]]:
    """(level, ``LOD.screenRelativeTransitionHeight``) of LOD 0 and the chain's levels: Unity draws
    LOD i while the group's relative height ``size · lodBias / (2 · distance · tan(fov / 2))`` is at
    least LOD i's value, so each value is the relative height at the next level's distance, and the
    last is 0 (never culled). ``size`` is the LODGroup's world size (``LODGroup.size`` × the largest
    |lossyScale|); pass the project's ``QualitySettings.lodBias`` to keep the switches at d'. Put in
    d', the camera's field of view cancels: h = size · lodBias · H · p' / (2 · d · H' · tan(φ/2) · p)."""
    fov = meta["mesh_lods"]["switch"]["fov_degrees"]  # any field of view gives the same heights
    steps = chain(view_distances(meta, height, fov, pixels))
    half = math.tan(math.radians(fov) / 2)
    levels = [0, *(level for level, _ in steps)]
    heights = [size * lod_bias / (2 * d * half) for _, d in steps] + [0.0]
    return list(zip(levels, heights, strict=True))


def unreal_screen_sizes(
    meta: dict, height: int, radius: float, pixels: float | None = None
) -> list[tuple[int, float]]:
    """(level, static mesh LOD ``ScreenSize``) of LOD 0 (1.0) and the chain's levels: Unreal draws
    the last LOD whose ScreenSize exceeds the bounds' screen size, ``radius / (distance · tan(fov /
    2))`` for the field of view of the screen's short side, so each level's ScreenSize is that at its
    d'; the field of view cancels as for Unity. ``radius`` is the component's bounds sphere radius
    in scene units (Unreal's centimetres over 100: only the ratio to the distance counts)."""
    fov = meta["mesh_lods"]["switch"]["fov_degrees"]
    half = math.tan(math.radians(fov) / 2)
    steps = chain(view_distances(meta, height, fov, pixels))
    return [(0, 1.0), *((level, radius / (d * half)) for level, d in steps)]
