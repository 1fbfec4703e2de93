"""Bake-time accuracy: how far the decoded texture moves vertices from the exact deltas.

Skins of the same encoded vertices at every sampled frame, split by cause:

* exact: float64 matrices D_j with the stored (quantised) weights;
* fit: the mode's texels in float64 (what the mode cannot hold, e.g. shear for translation +
  quaternion);
* stored: the texels rounded to each candidate texture format and decoded in float32 (precision
  drift), one skin per candidate, so ``--precision auto`` measures float16 and float32 in one pass.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bonevat.decode import SKINNERS, keep_influences, skin_matrices

#: Vertex-frames skinned at once when measuring (bake and verify): a chunk of frames holds at most
#: this many vertices × frames (one frame at least). The skinning temporaries (each vertex's 4
#: gathered influence transforms and their weighted copies, float64) take 1 to 2 KiB per
#: vertex-frame, so a chunk works in a few hundred MiB whatever the clip length. Smaller chunks
#: cost time: every skinning call also pays per-vertex work that does not depend on the frames.
VERTEX_FRAME_BUDGET = 1 << 17


def frames_per_chunk(vertices: int, budget: int = VERTEX_FRAME_BUDGET) -> int:
    """Frames per chunk for ``vertices`` vertices: budget // vertices, at least 1."""
    return max(1, budget // max(vertices, 1))


@dataclass
class VertexSet:
    """Every encoded vertex of a bake, as the GPU decodes it.

    positions : (V, 3) float64; bones : (V, 4) int64; weights : (V, 4) float64 (decoded UNORM8)
    mesh_of_vertex : (V,) int index into the bake's meshes, non-decreasing
    """

    positions: np.ndarray
    bones: np.ndarray
    weights: np.ndarray
    mesh_of_vertex: np.ndarray


@dataclass
class ClipError:
    """Per-vertex worst error over a clip's frames, scene units. (V,) float64 each."""

    fit: np.ndarray
    stored: np.ndarray
    bounds_min: np.ndarray
    bounds_max: np.ndarray
    loop_gap: float
    #: influence LOD k → (V,) worst distance of the k-influence skin of the fitted texels from the
    #: exact one (see :func:`lod_errors`); empty for the vertex mode
    lod: dict[int, np.ndarray] = field(default_factory=dict)


def clip_errors(
    vs: VertexSet,
    deltas: np.ndarray,
    texels: np.ndarray,
    pivots: np.ndarray,
    stored: dict[str, tuple[np.ndarray, np.ndarray]],
    mesh_offsets: np.ndarray,
    mode: str = "lbs",
    budget: int = VERTEX_FRAME_BUDGET,
) -> dict[str, ClipError]:
    """Worst error per vertex over a clip's frames, for each stored precision at once.

    deltas : (F, B, 4, 4); texels : (F, B, T, 4) float64; stored : {precision: (texels in the
    texture's dtype, pivots as stored)}; mesh_offsets : (M + 1,) first vertex of each mesh
    (vertices are grouped by mesh). The exact and fitted skins are computed once for all, a chunk
    of frames at a time (``budget`` vertex-frames, see :func:`frames_per_chunk`), reduced to
    per-vertex maxima and per-mesh bounds as they go: memory grows with V + B × F, not V × F.
    """
    v = len(vs.positions)
    chunk = frames_per_chunk(v, budget)
    m = len(mesh_offsets) - 1
    skin = SKINNERS[mode]
    fit = np.zeros(v)
    drift = {p: np.zeros(v) for p in stored}
    lo = {p: np.full((m, 3), np.inf) for p in stored}
    hi = {p: np.full((m, 3), -np.inf) for p in stored}
    pos32 = vs.positions.astype(np.float32)
    w32 = vs.weights.astype(np.float32)
    first = last = None
    lods = lod_inputs(vs, mode)
    lod = {k: np.zeros(len(sel)) for k, (sel, _, _) in lods.items()}
    for f0 in range(0, len(deltas), chunk):
        sl = slice(f0, f0 + chunk)
        exact = skin_matrices(vs.positions, vs.bones, vs.weights, deltas[sl])
        approx, _ = skin(vs.positions, None, vs.bones, vs.weights, texels[sl], pivots)
        if mode == "vertex":  # the texels are the rig's own result: nothing is fitted
            exact = approx
        fit = np.maximum(fit, np.linalg.norm(approx - exact, axis=-1).max(axis=0))
        for k, (sel, bk, wk) in lods.items():
            lod_k, _ = skin(vs.positions[sel], None, bk, wk, texels[sl], pivots)
            lod[k] = np.maximum(lod[k], np.linalg.norm(lod_k - exact[:, sel], axis=-1).max(axis=0))
        for p, (texels_p, pivots_p) in stored.items():
            gpu, _ = skin(
                pos32, None, vs.bones, w32, texels_p[sl].astype(np.float32), pivots_p.astype(np.float32)
            )
            gpu = gpu.astype(np.float64)
            drift[p] = np.maximum(drift[p], np.linalg.norm(gpu - approx, axis=-1).max(axis=0))
            for k in range(m):
                part = gpu[:, mesh_offsets[k] : mesh_offsets[k + 1]]
                if part.shape[1]:
                    lo[p][k] = np.minimum(lo[p][k], part.min(axis=(0, 1)))
                    hi[p][k] = np.maximum(hi[p][k], part.max(axis=(0, 1)))
        if first is None:
            first = exact[0]
        last = exact[-1]
    gap = float(np.linalg.norm(last - first, axis=1).max()) if v else 0.0
    lod = {k: _lod_per_vertex(fit, sel, lod[k]) for k, (sel, _, _) in lods.items()}
    return {p: ClipError(fit, drift[p], lo[p], hi[p], gap, lod) for p in stored}


def diagonals(vs: VertexSet, rest_deltas: np.ndarray, mesh_count: int) -> np.ndarray:
    """(M,) bounding-box diagonal of each mesh in the scene's rest pose, in scene units.

    rest_deltas : (B, 4, 4) deltas of the rest pose. Measured after skinning because the deltas
    may scale (a rig whose inverse bind matrices undo a 0.01 root scale, say).
    """
    world = skin_matrices(vs.positions, vs.bones, vs.weights, rest_deltas)
    out = np.zeros(mesh_count)
    for m in range(mesh_count):
        p = world[vs.mesh_of_vertex == m]
        if len(p):
            out[m] = np.linalg.norm(p.max(axis=0) - p.min(axis=0))
    return out


def mesh_offsets(vs: VertexSet, mesh_count: int) -> np.ndarray:
    """(M + 1,) index of each mesh's first vertex, then the vertex count."""
    return np.searchsorted(vs.mesh_of_vertex, np.arange(mesh_count + 1))


# --- influencelod ---

#: The reduced influence counts whose error the bake measures (the full skin's is ``fit``).
LOD_COUNTS = (2, 1)


def lod_inputs(vs: VertexSet, mode: str) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """{k: (vertices (S,), bones (S, k), weights (S, k))} of every reduced LOD, as
    :func:`bonevat.decode.keep_influences` keeps them (float64), for the S vertices that lose weight
    at k influences: the others skin as the full skin does (up to the float64 rounding of dividing
    by a sum of 1), so their error is the fit's and they are not skinned again. Empty for the
    vertex mode, which has no influences."""
    if mode == "vertex":
        return {}
    out = {}
    for k in LOD_COUNTS:
        sel = np.flatnonzero(np.any(vs.weights[:, k:] > 0, axis=1))
        bk, wk = keep_influences(vs.bones[sel], vs.weights[sel], k)
        out[k] = (sel, bk, wk)
    return out


def _lod_per_vertex(fit: np.ndarray, sel: np.ndarray, lod_sel: np.ndarray) -> np.ndarray:
    out = fit.copy()
    out[sel] = lod_sel
    return out


def lod_errors(errors: list[ClipError], offsets: np.ndarray, diag: np.ndarray) -> list[dict]:
    """Per mesh, {"4" | "2" | "1": {"max", "p99"}}: each vertex's worst distance over every sampled
    frame of every clip between the skin with that many influences and the rig's exact skin (its
    float64 transforms, the stored weights), relative to the mesh's diagonal; its largest value and
    99th percentile over the mesh's vertices. "4" is the full skin's (the fit error). Empty dicts
    for the vertex mode."""
    if not errors or not errors[0].lod:
        return [{} for _ in range(len(offsets) - 1)]
    worst = {4: np.max(np.stack([e.fit for e in errors]), axis=0)}
    for k in errors[0].lod:
        worst[k] = np.max(np.stack([e.lod[k] for e in errors]), axis=0)
    out = []
    for m in range(len(offsets) - 1):
        d = max(float(diag[m]), 1e-30)
        entry = {}
        for k, w in worst.items():
            rel = w[offsets[m] : offsets[m + 1]] / d
            mx = float(rel.max()) if len(rel) else 0.0
            p99 = float(np.percentile(rel, 99)) if len(rel) else 0.0
            entry[str(k)] = {"max": mx, "p99": p99}
        out.append(entry)
    return out
