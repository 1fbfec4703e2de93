"""The mesh-LOD switch distances of bonevat.json in each engine's own LOD unit
(bonevat.engines.lod_switch, docs/engines/*.md), run through each engine's selection rule as its
source states it, for cameras of other resolutions, fields of view and budgets than the metadata's:
at every distance the engine must draw the level bonevat picks there (the coarsest level whose
rescaled distance d' = d · (H'/H) · tan(φ/2)/tan(φ'/2) · (p/p') the camera is at or beyond), so no
level is drawn nearer than where its error fits the pixel budget and none is held back beyond it.

The rules, transcribed (versions as read; docs/engines/ cites them):

- Godot (servers/rendering/renderer_scene_cull.cpp, ``_visibility_range_check``; the distance is
  from the camera to ``transformed_aabb.get_center()``): hidden when ``end > 0`` and ``dist > end +
  end_offset``, or ``begin > 0`` and ``dist < begin + begin_offset``, the offsets (+margin at the
  end, −margin at the begin) negated while the instance is not drawn (fade disabled): hysteresis.
- Unity (SRP Core ``LODRenderingUtils``, "based on C++ LODGroupManager code", and the GPU-resident
  culler: metric 2·tan(fov/2) / lodBias): LOD i is drawn while ``size / (distance · metric)`` is at
  least its ``screenRelativeTransitionHeight``, the first such LOD in order.
- Unreal 5.8.0 (Engine/Source/Runtime/Engine/Private/SceneManagement.cpp): ``ComputeBoundsScreenSize``
  = 2 · max(½·P[0][0], ½·P[1][1]) · R / max(1, dist), and ``ComputeStaticMeshLOD`` returns the last
  LOD whose ``(ScreenSize · ½)²`` exceeds the squared screen radius.

Switch points themselves are excluded (a relative band of 1e-9 around each: float rounding there
decides for one side or the other, and both sides meet the budget within that rounding)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from bonevat.engines.lod_switch import (
    chain,
    godot_ranges,
    unity_transition_heights,
    unreal_screen_sizes,
    view_distances,
)

#: written for 1080 pixels, 60°, one pixel; LOD 2's distance below LOD 3's, LOD 1's above LOD 2's:
#: LOD 1 is never the coarsest allowed (LOD 2 is allowed first) and drops out of the chain
META = {
    "mesh_lods": {
        "switch": {
            "resolution": 1080,
            "fov_degrees": 60.0,
            "pixels": 1.0,
            "rows": [
                {"level": 1, "influences": 4, "error": 1e-3, "distance": 9.0},
                {"level": 2, "influences": 4, "error": 8e-4, "distance": 7.5},
                {"level": 3, "influences": 4, "error": 4e-3, "distance": 31.0},
                {"level": 1, "influences": 1, "error": 9e-3, "distance": 80.0},
            ],
        }
    }
}
#: cameras: (height in pixels, vertical field of view, pixel budget)
VIEWS = [(1080, 60.0, 1.0), (2160, 70.0, 1.0), (720, 40.0, 2.0), (1440, 90.0, 0.5)]
DISTANCES = np.geomspace(0.05, 400.0, 1501)


def _want(distances: dict[int, float], x: np.ndarray) -> np.ndarray:
    """bonevat's pick: the coarsest level whose distance x is at or beyond, else 0."""
    out = np.zeros(len(x), np.int64)
    for level, d in distances.items():
        out[x >= d] = np.maximum(out[x >= d], level)
    return out


def _away_from(switches, x):
    keep = np.ones(len(x), bool)
    for d in switches:
        keep &= np.abs(x - d) > 1e-9 * d
    return keep


def test_rescaled_distances_follow_the_contract():
    d = view_distances(META, 2160, 70.0, 0.5)
    scale = 2 * math.tan(math.radians(30)) / math.tan(math.radians(35)) * 2
    assert d == pytest.approx({1: 9.0 * scale, 2: 7.5 * scale, 3: 31.0 * scale})
    assert chain(view_distances(META, 1080, 60.0)) == [(2, 7.5), (3, 31.0)]


@pytest.mark.parametrize(("height", "fov", "pixels"), VIEWS)
def test_unity_lodgroup_draws_the_level_bonevat_picks(height, fov, pixels):
    size, bias = 1.83, 1.5  # a character's world size, a project's QualitySettings.lodBias
    heights = unity_transition_heights(META, height, size, pixels, lod_bias=bias)
    assert [level for level, _ in heights] == [0, 2, 3] and heights[-1][1] == 0.0
    metric = 2 * math.tan(math.radians(fov) / 2) / bias
    relative = size / (DISTANCES * metric)
    drawn = np.array([next(lv for lv, h in heights if r >= h) for r in relative])
    d = view_distances(META, height, fov, pixels)
    keep = _away_from(d.values(), DISTANCES)
    assert (drawn[keep] == _want(d, DISTANCES)[keep]).all()
    assert set(drawn) == {0, 2, 3}


@pytest.mark.parametrize(("height", "fov", "pixels"), VIEWS)
def test_unreal_screen_sizes_draw_the_level_bonevat_picks(height, fov, pixels):
    radius = 1.1  # the component's bounds sphere, scene units (110 cm)
    sizes = unreal_screen_sizes(META, height, radius, pixels)
    assert sizes[0] == (0, 1.0) and [level for level, _ in sizes] == [0, 2, 3]
    aspect = 16 / 9
    p11 = 1 / math.tan(math.radians(fov) / 2)  # the vertical field of view of a landscape view
    p00 = p11 / aspect
    multiple = max(0.5 * p00, 0.5 * p11)
    cm = DISTANCES * 100.0
    radius_sq = (multiple * radius * 100.0) ** 2 / np.maximum(1.0, cm**2)

    def lod(r2):
        for index in range(len(sizes) - 1, -1, -1):
            if (sizes[index][1] * 0.5) ** 2 > r2:
                return sizes[index][0]
        return 0

    drawn = np.array([lod(r2) for r2 in radius_sq])
    d = view_distances(META, height, fov, pixels)
    keep = _away_from(d.values(), DISTANCES)
    assert (drawn[keep] == _want(d, DISTANCES)[keep]).all()
    assert set(drawn) == {0, 2, 3}


class _GodotInstance:
    """One LOD mesh instance's visibility range, checked as _visibility_range_check does."""

    def __init__(self, r):
        self.r, self.drawn = r, False

    def check(self, dist: float) -> bool:
        begin_offset, end_offset = -self.r.margin, self.r.margin
        if not self.drawn:  # fade disabled and not drawn: the narrow range
            begin_offset, end_offset = -begin_offset, -end_offset
        hidden = (self.r.end > 0 and dist > self.r.end + end_offset) or (
            self.r.begin > 0 and dist < self.r.begin + begin_offset
        )
        self.drawn = not hidden
        return self.drawn


@pytest.mark.parametrize(("margin", "radius"), [(0.0, 0.0), (0.4, 0.0), (0.4, 3.0)])
@pytest.mark.parametrize(("height", "fov", "pixels"), VIEWS)
def test_godot_visibility_ranges_draw_one_level_within_budget(height, fov, pixels, margin, radius):
    """A camera moving out and back in: at every step exactly one LOD instance is drawn, never
    one nearer than its distance (for a cell, its nearest member, ``radius`` nearer than the AABB
    centre Godot measures to), and without margin or radius exactly bonevat's pick."""
    ranges = godot_ranges(META, height, fov, pixels, margin=margin, radius=radius)
    assert [r.level for r in ranges] == [0, 2, 3] and ranges[0].begin == 0.0 and ranges[-1].end == 0.0
    assert all(a.end == b.begin for a, b in itertools.pairwise(ranges))
    d = view_distances(META, height, fov, pixels)
    instances = [_GodotInstance(r) for r in ranges]
    path = np.concatenate([DISTANCES, DISTANCES[::-1]])
    edges = [r.begin for r in ranges[1:]]
    keep = _away_from([e + s * margin for e in edges for s in (-1, 1)], path)
    for x, ok in zip(path, keep, strict=True):
        drawn = [inst.r.level for inst in instances if inst.check(x)]
        if not ok:
            continue
        assert len(drawn) == 1, (x, drawn)
        level = drawn[0]
        if level:
            assert x - radius >= d[level] * (1 - 1e-12), (x, level)
        if margin == 0 and radius == 0:
            assert level == _want(d, np.array([x]))[0], (x, level)


def test_the_godot_profile_ships_the_lod_helper_only_with_mesh_lods(tmp_path):
    """A bake with mesh LODs gets shaders/godot/bonevat_lods.gd (run in Godot by
    tests/test_godot_lods.py), listed in its engines[] entry; a bake without keeps today's files."""
    import json

    from bonevat.cli import main

    for lods, want in ((["--lods", "0.5"], True), ([], False)):
        out = tmp_path / f"demo{len(lods)}"
        assert main(["demo", "-o", str(out), *lods]) == 0
        meta = json.loads((out / "bonevat.json").read_text())
        godot = next(e for e in meta["engines"] if e["name"] == "godot")
        assert ("shaders/godot/bonevat_lods.gd" in godot["files"]) is want
        assert (out / "shaders" / "godot" / "bonevat_lods.gd").exists() is want
