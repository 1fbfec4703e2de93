"""How far a mesh LOD's skinned surface lies from LOD 0's, under animation.

A LOD is drawn from the one bone texture: its vertices are skinned by the texture's texels with
the influences its own vertex attributes carry, and the rasteriser fills its triangles between
the skinned vertices. Its error is therefore a distance between two animated *surfaces*, LOD 0
skinned with 4 influences (the reference) and LOD k skinned with m influences, measured at a
stated subset of the bake's frames (:func:`measured_frames`), in both directions:

* LOD k's surface to LOD 0's: points of LOD k's skinned triangles (its vertices, its triangles'
  centroids and its edges' midpoints, :func:`surface_samples`; each a fixed barycentric
  combination of skinned vertices, as the rasteriser interpolates) to their nearest point of
  LOD 0's skinned triangles. It catches a vertex moved or bound to the wrong bone, and a triangle
  spanning a joint that the simplification straightened.
* LOD 0's surface to LOD k's: LOD 0's skinned vertices to their nearest point of LOD k's
  triangles. It catches what LOD k dropped (a part removed, a hole), which the first direction,
  looking only from LOD k's points, cannot see.

Each sample keeps its worst distance over the frames; an item's figure is the largest of them and
their 99th percentile (LOD k's samples and LOD 0's vertices pooled), relative to the item's
diagonal. The largest is a lower bound of the two-sided Hausdorff distance between the animated
surfaces at those frames (its exact value would need every point of the triangles, not these
samples); LOD 0's vertices make the second direction's samples as fine as the mesh itself.

Nearest points on a triangle mesh are exact (:class:`Surface`): a uniform grid over the triangles
proposes candidates cell shell by cell shell, a bound says when no farther cell can hold a nearer
point, and every candidate's distance is exact (:func:`point_triangle_distance`, the numpy
specification of the numba kernel the search runs).

Cost: per item, every (level, influence count) pair skins its vertices at the measured frames and
queries (samples of LOD k + vertices of LOD 0) points per frame, each visiting a few grid cells
near the surface: linear in clips × FRAMES_PER_CLIP × (levels × 3) × vertices.
"""

from __future__ import annotations

import itertools
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from bonevat.decode import SKINNERS, ClipRows, keep_influences, unpack_influences
from bonevat.jit import kernel

#: Influence counts of the shaders' influence LOD (BV_INFLUENCES), the table's columns.
INFLUENCES = (4, 2, 1)
#: Frames measured per clip (see :func:`measured_frames`).
FRAMES_PER_CLIP = 6
#: Points per thread below which :meth:`Surface.distance` does not split its work.
THREAD_POINTS = 4096
#: Most cells of a :class:`Surface`'s grid along an axis: at most 96³ cells (7 MiB of offsets).
GRID_CELLS = 96


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", a, b)


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) distance from p to the segment a b (a point when a = b)."""
    ab = b - a
    length2 = _dot(ab, ab)
    t = np.clip(_dot(p - a, ab) / np.where(length2 > 0, length2, 1.0), 0.0, 1.0)
    d = p - (a + t[:, None] * ab)
    return np.sqrt(_dot(d, d))


def point_triangle_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(N,) Euclidean distance from each point p[n] to the solid triangle (a[n], b[n], c[n]).

    All (N, 3), computed in float64. When p's projection onto the triangle's plane falls inside the
    triangle (three triple-product sign tests against the normal n = (b − a) × (c − a)) the distance
    is |(p − a) · n| / |n|; otherwise the nearest point lies on an edge, and the distance is the
    smallest of the three point-segment distances. A degenerate (zero-area) triangle is its edges.
    """
    p, a, b, c = (np.asarray(x, np.float64) for x in (p, a, b, c))
    n = np.cross(b - a, c - a)
    nn = _dot(n, n)
    inside = (
        (nn > 0)
        & (_dot(np.cross(b - a, p - a), n) >= 0)
        & (_dot(np.cross(c - b, p - b), n) >= 0)
        & (_dot(np.cross(a - c, p - c), n) >= 0)
    )
    plane = np.abs(_dot(p - a, n)) / np.sqrt(np.where(nn > 0, nn, 1.0))
    edges = np.minimum(
        np.minimum(_segment_distance(p, a, b), _segment_distance(p, b, c)), _segment_distance(p, c, a)
    )
    return np.where(inside, plane, edges)


@kernel
def _segment2(px, py, pz, ax, ay, az, bx, by, bz):
    """Squared distance from p to the segment a b: :func:`_segment_distance` for one point."""
    ux, uy, uz = bx - ax, by - ay, bz - az
    length2 = ux * ux + uy * uy + uz * uz
    t = ((px - ax) * ux + (py - ay) * uy + (pz - az) * uz) / (length2 if length2 > 0 else 1.0)
    t = min(max(t, 0.0), 1.0)
    dx, dy, dz = px - (ax + t * ux), py - (ay + t * uy), pz - (az + t * uz)
    return dx * dx + dy * dy + dz * dz


@kernel
def _triangle2(px, py, pz, a, b, c):
    """Squared distance from p to the triangle a b c (3-vectors): :func:`point_triangle_distance`
    for one pair, the same tests and formulas in float64."""
    ax, ay, az = a[0], a[1], a[2]
    bx, by, bz = b[0], b[1], b[2]
    cx, cy, cz = c[0], c[1], c[2]
    ux, uy, uz = bx - ax, by - ay, bz - az
    vx, vy, vz = cx - ax, cy - ay, cz - az
    nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
    nn = nx * nx + ny * ny + nz * nz
    inside = nn > 0
    if inside:  # the three sign tests of the projection against n
        for qx, qy, qz, rx, ry, rz in (
            (ax, ay, az, bx, by, bz),
            (bx, by, bz, cx, cy, cz),
            (cx, cy, cz, ax, ay, az),
        ):
            ex, ey, ez = rx - qx, ry - qy, rz - qz
            wx, wy, wz = px - qx, py - qy, pz - qz
            sx, sy, sz = ey * wz - ez * wy, ez * wx - ex * wz, ex * wy - ey * wx
            if sx * nx + sy * ny + sz * nz < 0:
                inside = False
    if inside:
        h = (px - ax) * nx + (py - ay) * ny + (pz - az) * nz
        return h * h / nn
    return min(
        _segment2(px, py, pz, ax, ay, az, bx, by, bz),
        _segment2(px, py, pz, bx, by, bz, cx, cy, cz),
        _segment2(px, py, pz, cx, cy, cz, ax, ay, az),
    )


@kernel
def _grid_cells(lo, hi, dims):
    """CSR of a uniform grid: for every cell (x-fastest index), the triangles whose bounding box
    overlaps it. lo, hi : (T, 3) int64 first and last cell of each triangle's box per axis."""
    cells = dims[0] * dims[1] * dims[2]
    counts = np.zeros(cells + 1, np.int64)
    for t in range(len(lo)):
        for z in range(lo[t, 2], hi[t, 2] + 1):
            for y in range(lo[t, 1], hi[t, 1] + 1):
                for x in range(lo[t, 0], hi[t, 0] + 1):
                    counts[1 + x + dims[0] * (y + dims[1] * z)] += 1
    starts = np.cumsum(counts)
    fill = starts[:-1].copy()
    items = np.empty(starts[-1], np.int64)
    for t in range(len(lo)):
        for z in range(lo[t, 2], hi[t, 2] + 1):
            for y in range(lo[t, 1], hi[t, 1] + 1):
                for x in range(lo[t, 0], hi[t, 0] + 1):
                    cell = x + dims[0] * (y + dims[1] * z)
                    items[fill[cell]] = t
                    fill[cell] += 1
    return starts, items


@kernel
def _grid_nearest(p, a, b, c, lo, hi, origin, h, dims, starts, items, best):
    """best[i] = distance from p[i] to the nearest triangle, searching the grid's cells in shells of
    growing Chebyshev radius r about the cell of p[i] clamped into the grid's box (see
    :class:`Surface` for why the search may stop). A triangle whose bounding box (lo, hi) is already
    no nearer than the best distance found is skipped: the box holds the triangle."""
    q = np.empty(3)
    cell = np.empty(3, np.int64)
    for i in range(len(p)):
        px, py, pz = p[i, 0], p[i, 1], p[i, 2]
        for k in range(3):
            v = min(max(p[i, k], origin[k]), origin[k] + h * dims[k])
            q[k] = v
            cell[k] = min(max(int(np.floor((v - origin[k]) / h)), 0), dims[k] - 1)
        low = np.inf
        reach = max(dims[0], dims[1], dims[2])
        for r in range(reach + 1):
            for dz in range(-r, r + 1):
                z = cell[2] + dz
                if z < 0 or z >= dims[2]:
                    continue
                for dy in range(-r, r + 1):
                    y = cell[1] + dy
                    if y < 0 or y >= dims[1]:
                        continue
                    full = abs(dz) == r or abs(dy) == r
                    step = 1 if full else max(2 * r, 1)
                    for dx in range(-r, r + 1, step):
                        x = cell[0] + dx
                        if x < 0 or x >= dims[0]:
                            continue
                        at = x + dims[0] * (y + dims[1] * z)
                        for j in range(starts[at], starts[at + 1]):
                            t = items[j]
                            ex = max(lo[t, 0] - px, 0.0, px - hi[t, 0])
                            ey = max(lo[t, 1] - py, 0.0, py - hi[t, 1])
                            ez = max(lo[t, 2] - pz, 0.0, pz - hi[t, 2])
                            if ex * ex + ey * ey + ez * ez >= low:
                                continue
                            low = min(low, _triangle2(px, py, pz, a[t], b[t], c[t]))
            # every cell outside shells 0..r lies beyond the faces of their cube
            gap = np.inf
            for k in range(3):
                gap = min(
                    gap, q[k] - (origin[k] + (cell[k] - r) * h), origin[k] + (cell[k] + r + 1) * h - q[k]
                )
            if low <= gap * gap:
                break
        best[i] = np.sqrt(low)


class Surface:
    """A triangle mesh (vertices (V, 3), triangles (T, 3)) that answers nearest-point distances.

    Exact, through a uniform grid over the triangles' bounding box (cells of the median triangle's
    size, at most GRID_CELLS along an axis), each cell listing the triangles whose bounding box
    overlaps it. A point's nearest surface point q lies in some cell, which lists q's triangle; the
    search visits the cells in shells of Chebyshev radius r = 0, 1, 2, ... about the cell of p'
    (the point clamped into the grid's box, no farther from any point of the box than p is), and
    every cell beyond shell r lies outside the cube of shells 0..r, at least as far from p' as that
    cube's nearest face. So once the nearest distance found is at most that, no unvisited cell can
    hold a nearer point. A listed triangle whose bounding box is no nearer than the best distance
    found is skipped; each other candidate's distance is exact (:func:`point_triangle_distance`, as
    a numba kernel, tested against it).
    """

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray):
        v = np.asarray(vertices, np.float64)
        t = np.asarray(triangles, np.int64).reshape(-1, 3)
        if not len(t):
            raise ValueError("a surface needs at least one triangle")
        self.a, self.b, self.c = (np.ascontiguousarray(v[t[:, j]]) for j in range(3))
        self.lo = lo = np.minimum(np.minimum(self.a, self.b), self.c)
        self.hi = hi = np.maximum(np.maximum(self.a, self.b), self.c)
        self.origin = lo.min(axis=0)
        extent = float((hi.max(axis=0) - self.origin).max())
        size = float(np.median((hi - lo).max(axis=1)))
        self.h = max(size, extent / GRID_CELLS, 1e-30)
        self.dims = np.maximum(np.ceil((hi.max(axis=0) - self.origin) / self.h).astype(np.int64), 1)
        cell = lambda x: np.clip(np.floor((x - self.origin) / self.h).astype(np.int64), 0, self.dims - 1)  # noqa: E731
        self.starts, self.items = _grid_cells(cell(lo), cell(hi), self.dims)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """(P,) distance from each point (P, 3) to its nearest point of the surface; the points are
        split among threads (the kernel runs without the GIL), each writing its own slice."""
        p = np.ascontiguousarray(np.asarray(points, np.float64).reshape(-1, 3))
        best = np.full(len(p), np.inf)
        args = (
            self.a,
            self.b,
            self.c,
            self.lo,
            self.hi,
            self.origin,
            self.h,
            self.dims,
            self.starts,
            self.items,
        )
        parts = min(os.cpu_count() or 1, max(1, len(p) // THREAD_POINTS))
        bounds = np.linspace(0, len(p), parts + 1).astype(int)
        slices = [slice(s, e) for s, e in itertools.pairwise(bounds) if e > s]
        if len(slices) == 1:
            _grid_nearest(p, *args, best)
        elif slices:
            with ThreadPoolExecutor(len(slices)) as pool:
                list(pool.map(lambda s: _grid_nearest(p[s], *args, best[s]), slices))
        return best


def surface_samples(triangles: np.ndarray, vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Points of a triangle mesh's surface as barycentric combinations of its vertices:
    (S, 3) vertex indices and (S, 3) weights for its ``vertices`` vertices, every triangle's
    centroid and every edge's midpoint. Applied to skinned vertices (:func:`at_samples`) they are
    the points the rasteriser draws there, since it interpolates linearly between them."""
    t = np.asarray(triangles, np.int64).reshape(-1, 3)
    idx = [np.repeat(np.arange(vertices)[:, None], 3, axis=1), t]
    wts = [np.tile([1.0, 0.0, 0.0], (vertices, 1)), np.full((len(t), 3), 1.0 / 3.0)]
    edges = np.unique(np.sort(t[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)
    idx.append(np.column_stack([edges, edges[:, 1]]))
    wts.append(np.tile([0.5, 0.5, 0.0], (len(edges), 1)))
    return np.concatenate(idx), np.concatenate(wts)


def at_samples(positions: np.ndarray, samples: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """(..., V, 3) positions → (..., S, 3) the sample points (:func:`surface_samples`)."""
    idx, w = samples
    p = np.asarray(positions, np.float64)
    return sum(w[:, j, None] * p[..., idx[:, j], :] for j in range(3))


@dataclass
class LodMesh:
    """One mesh item at one level, as the shaders decode it.

    positions : (V, 3) float32; bones : (V, 4) int64 and weights : (V, 4) float32, unpacked from
    the vertex attributes (:func:`bonevat.decode.unpack_influences`); triangles : (T, 3) int64
    into the item's vertices (its primitives concatenated)."""

    positions: np.ndarray
    bones: np.ndarray
    weights: np.ndarray
    triangles: np.ndarray

    def skinned(self, mode: str, texels: np.ndarray, pivots: np.ndarray, influences: int = 4) -> np.ndarray:
        """(F, V, 3) positions at the frames' texels (F, B, T, 4), with the strongest ``influences``
        renormalised (:func:`bonevat.decode.keep_influences`), through the decoder's skinner in the
        texels' dtype (float32: what a GPU computes)."""
        bones, weights = keep_influences(self.bones, self.weights, influences)
        pos, _ = SKINNERS[mode](self.positions, None, bones, weights, texels, pivots)
        return pos


def lod_mesh(primitives, layout: str) -> LodMesh:
    """An item's :class:`LodMesh` from its primitives: the reader's
    :class:`bonevat.io.bake_reader.EncodedVertices` (color, uv1, uv2, indices) or the bake's
    :class:`bonevat.baked.EncodedPrimitive` (attributes COLOR_0, TEXCOORD_1, TEXCOORD_2, indices
    and mode). Primitives that are not triangles add vertices and no triangles."""
    pos, bones, weights, tris = [], [], [], []
    first = 0
    for p in primitives:
        attrs = getattr(p, "attributes", None)
        if attrs is not None:
            color, uv1, uv2 = attrs["COLOR_0"], attrs["TEXCOORD_1"], attrs.get("TEXCOORD_2")
            triangles = getattr(p, "mode", 4) == 4
        else:
            color, uv1, uv2, triangles = p.color, p.uv1, p.uv2, True
        b, w = unpack_influences(np.asarray(color), np.asarray(uv1), uv2, layout)
        pos.append(np.asarray(p.positions, np.float32))
        bones.append(b)
        weights.append(w)
        if triangles and p.indices is not None:
            tris.append(np.asarray(p.indices, np.int64).reshape(-1, 3) + first)
        first += len(p.positions)
    return LodMesh(
        np.concatenate(pos),
        np.concatenate(bones),
        np.concatenate(weights),
        np.concatenate(tris) if tris else np.zeros((0, 3), np.int64),
    )


def measured_frames(clips: list[ClipRows], per_clip: int = FRAMES_PER_CLIP) -> list[tuple[int, int]]:
    """(clip, frame) pairs the LOD error is measured at: of each clip's sampled frames (the rows the
    texture stores, where the influence-LOD figures are taken too), ``per_clip`` spaced evenly from
    its first to its last (all of them when it has fewer). The cost of the measurement grows with
    clips × per_clip, not with the clips' lengths."""
    out = []
    for ci, c in enumerate(clips):
        n = min(per_clip, c.frames)
        out += [(ci, int(f)) for f in np.unique(np.round(np.linspace(0, c.frames - 1, n)).astype(int))]
    return out


def frame_texels(texture, frames: list[tuple[int, int]]) -> np.ndarray:
    """(F, B, T, 4) texels of a :class:`bonevat.decode.BoneTexture` at the (clip, frame) pairs."""
    return np.stack([texture.frame_texels(ci, f) for ci, f in frames])


def surface_error(
    ref: np.ndarray, ref_triangles, lod: np.ndarray, lod_triangles, ref_surfaces: list | None = None
) -> np.ndarray:
    """Each sample's worst distance over the frames between two animated surfaces, scene units.

    ref : (F, V0, 3) LOD 0's skinned vertices; lod : (F, Vk, 3) LOD k's; triangles into each;
    ref_surfaces : LOD 0's :class:`Surface` at each frame, when already built.
    Returns (Sk + V0,): LOD k's surface samples (:func:`surface_samples`) to LOD 0's surface, then
    LOD 0's vertices to LOD k's surface (inf for those when LOD k has no triangle: nothing is
    drawn there)."""
    samples = surface_samples(lod_triangles, lod.shape[1])
    ref_triangles = np.asarray(ref_triangles).reshape(-1, 3)
    lod_triangles = np.asarray(lod_triangles).reshape(-1, 3)
    if ref_surfaces is None:
        ref_surfaces = [Surface(r, ref_triangles) for r in ref]
    to_ref = np.zeros(len(samples[0]))
    to_lod = np.zeros(ref.shape[1]) if len(lod_triangles) else np.full(ref.shape[1], np.inf)
    for f in range(len(ref)):
        np.maximum(to_ref, ref_surfaces[f].distance(at_samples(lod[f], samples)), out=to_ref)
        if len(lod_triangles):
            np.maximum(to_lod, Surface(lod[f], lod_triangles).distance(ref[f]), out=to_lod)
    return np.concatenate([to_ref, to_lod])


def figures(worst: np.ndarray, diagonal: float) -> dict:
    """{"max", "p99"} of per-sample worst distances (:func:`surface_error`) over a diagonal."""
    rel = np.asarray(worst, np.float64) / max(float(diagonal), 1e-30)
    if not len(rel):
        return {"max": 0.0, "p99": 0.0}
    return {"max": float(rel.max()), "p99": float(np.percentile(rel, 99))}


def item_errors(
    mode: str, levels: list[LodMesh], texels: np.ndarray, pivots: np.ndarray, diagonal: float
) -> list[dict[int, dict]] | None:
    """One item's table: for each level k (levels[0] is LOD 0) and each influence count m,
    {"max", "p99"} of LOD k skinned with m influences against LOD 0 with 4 (:func:`surface_error`)
    at the frames' texels (F, B, T, 4). LOD 0 with 4 is the reference itself: 0. None when LOD 0
    has no triangle (points or lines: no surface to measure against)."""
    ref_mesh = levels[0]
    if not len(ref_mesh.triangles):
        return None
    ref = ref_mesh.skinned(mode, texels, pivots, 4)
    surfaces = [Surface(r, ref_mesh.triangles) for r in ref]
    out = []
    for k, mesh in enumerate(levels):
        row = {}
        for m in INFLUENCES:
            if k == 0 and m == 4:
                row[m] = {"max": 0.0, "p99": 0.0}
                continue
            pos = mesh.skinned(mode, texels, pivots, m)
            worst = surface_error(ref, ref_mesh.triangles, pos, mesh.triangles, surfaces)
            row[m] = figures(worst, diagonal)
        out.append(row)
    return out
