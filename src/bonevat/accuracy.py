"""Bake-time accuracy: how far the decoded texture moves vertices from the exact deltas.

Skins of the same encoded vertices at every sampled frame, split by cause:

* exact: float64 matrices D_j with the stored (quantised) weights;
* fit: the mode's texels in float64 (what the mode cannot hold, e.g. shear for translation +
  quaternion);
* stored: the texels rounded to each candidate texture format (precision drift), every candidate
  in the same pass, so ``--precision auto`` measures float16 and float32 at once. For lbs and
  matrix this is the rounding of the texels and pivots propagated exactly through the skin (the
  float32 arithmetic a GPU adds, ~1e-7 of the coordinates, is verify's to measure); dqs and the
  vertex mode decode each candidate in float32 per vertex.

lbs and matrix are measured as products of per-bone matrix differences (:func:`linear_clip_errors`),
the other modes by skinning every vertex at every frame (:func:`clip_errors_per_vertex`): dqs
through the decoder's linear dqs skinner (per-bone dual quaternions blended by BLAS products, then
normalised per vertex) and the exact blend as products of per-bone matrices.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bonevat.decode import (
    SKINNERS,
    affine_components,
    keep_influences,
    skin_matrices,
    skin_matrices_linear,
    vertex_blocks,
    weight_rows,
)
from bonevat.jit import use_kernels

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
    """Per-vertex worst error over a clip's frames, scene units. (V,) float64 each.

    fit: the mode's texels against the exact deltas; stored: the candidate precision's texels
    against the unrounded ones (see the module's head for what each mode's figure includes);
    bounds_min / bounds_max : (M, 3) per mesh, of the positions the candidate decodes."""

    fit: np.ndarray
    stored: np.ndarray
    bounds_min: np.ndarray
    bounds_max: np.ndarray
    loop_gap: float
    #: influence LOD k → (V,) worst distance of the k-influence skin of the fitted texels from the
    #: exact one (see :func:`lod_errors`); empty for the vertex mode
    lod: dict[int, np.ndarray] = field(default_factory=dict)


#: Vertices :func:`skin_in_blocks` skins at once: the gathered influence matrices of a block take
#: 1.5 KiB a vertex and frame, 50 MiB for a 34,158-vertex mesh's whole.
SKIN_BLOCK = 4096


def skin_in_blocks(positions, bones, weights, mats: np.ndarray) -> np.ndarray:
    """:func:`bonevat.decode.skin_matrices` (the same values: each vertex's are its own) a block of
    :data:`SKIN_BLOCK` vertices at a time. mats : (..., B, 4, 4) → (..., V, 3)."""
    if len(positions) <= SKIN_BLOCK:
        return skin_matrices(positions, bones, weights, mats)
    out = np.empty((*mats.shape[:-3], len(positions), 3))
    for v0 in range(0, len(positions), SKIN_BLOCK):
        sl = slice(v0, v0 + SKIN_BLOCK)
        out[..., sl, :] = skin_matrices(positions[sl], bones[sl], weights[sl], mats)
    return out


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
    (vertices are grouped by mesh). Memory grows with V + B × F, not V × F: the frames go a chunk
    at a time (``budget`` vertex-frames of a block of vertices) and are reduced as they go.

    lbs and matrix skins are linear in per-bone 3×4 matrices (:func:`bonevat.decode.bone_affines`),
    so each figure is one product of the vertices' weight ⊗ [v; 1] rows with per-bone-frame
    matrices formed once in float64 (B × F work): the fit error multiplies D_fit − D, a
    precision's drift D_stored − D_fit (the stored texels and pivots decoded exactly), see
    :func:`linear_clip_errors`. dqs and the vertex mode skin every vertex
    (:func:`clip_errors_per_vertex`; dqs blends its dual quaternions by products, see
    :func:`bonevat.decode.skin_dqs_linear`).
    """
    if mode in ("lbs", "matrix"):
        if use_kernels(len(vs.positions) * len(deltas)):
            return compiled_linear_clip_errors(vs, deltas, texels, pivots, stored, mesh_offsets, mode)
        return linear_clip_errors(vs, deltas, texels, pivots, stored, mesh_offsets, mode, budget)
    return clip_errors_per_vertex(vs, deltas, texels, pivots, stored, mesh_offsets, mode, budget)


def _bone_columns(mats: list[np.ndarray], dtype=np.float32) -> np.ndarray:
    """Per-bone matrices, kinds × (3, 4, F, B) component-major → (B, 4, kinds · 3 · F) in ``dtype``:
    bone b's rows on the [v; 1] side, columns by kind, coordinate, frame (each coordinate's frames
    contiguous), so that weight_rows(...) @ table[used].reshape(4U, -1) skins every kind at once."""
    k, (_, _, f, b) = len(mats), mats[0].shape
    out = np.empty((b, 4, k, 3, f), dtype)
    for n, m in enumerate(mats):
        out[:, :, n] = m.transpose(3, 1, 0, 2)
    return out.reshape(b, 4, -1)


def _norm_max(y: np.ndarray) -> np.ndarray:
    """y : (..., 3, F) → (...) the largest Euclidean norm over the frames, as float64."""
    return np.sqrt(np.einsum("...cf,...cf->...f", y, y).max(axis=-1).astype(np.float64))


#: the last vertex set's (positions, bones, weights) copied, its mode, and its blocks: every clip of
#: a bake measures the same vertices
_BLOCKS: list = [None, None, None]


def _weight_blocks(vs: VertexSet, mode: str) -> list:
    """[(rows, used bones, X (n, 4U) float32, {k: (rows of X_k in the block, their index among the
    LOD's vertices, X_k − X, X_k)})] of every block (:func:`vertex_blocks`, :func:`weight_rows`),
    built once for consecutive calls with equal vertices (every clip of a bake)."""
    key = (vs.positions, vs.bones, vs.weights)
    last = _BLOCKS[0]
    same = last is not None and all(np.array_equal(a, b) for a, b in zip(last, key, strict=True))
    if same and _BLOCKS[1] == mode:
        return _BLOCKS[2]
    lods = lod_inputs(vs, mode)
    lod_slot = {k: np.full(len(vs.positions), -1) for k in lods}
    for k, (sel, _, _) in lods.items():
        lod_slot[k][sel] = np.arange(len(sel))
    blocks = []
    for rows, used in vertex_blocks(vs.bones, vs.weights):
        x = weight_rows(vs.positions[rows], vs.bones[rows], vs.weights[rows], used)
        xl = {}
        for k, (_, bk, wk) in lods.items():
            at = lod_slot[k][rows]
            inside = np.flatnonzero(at >= 0)
            if len(inside):
                xk = weight_rows(vs.positions[rows[inside]], bk[at[inside]], wk[at[inside]], used)
                # (X_k − X) D + X_k (D_fit − D): the k-influence fitted skin less the exact one
                xl[k] = (inside, at[inside], (xk - x[inside]).astype(np.float32), xk.astype(np.float32))
        blocks.append((rows, used, x.astype(np.float32), xl))
    _BLOCKS[:] = [tuple(a.copy() for a in key), mode, blocks]
    return blocks


def linear_clip_errors(
    vs: VertexSet,
    deltas: np.ndarray,
    texels: np.ndarray,
    pivots: np.ndarray,
    stored: dict[str, tuple[np.ndarray, np.ndarray]],
    mesh_offsets: np.ndarray,
    mode: str = "lbs",
    budget: int = VERTEX_FRAME_BUDGET,
) -> dict[str, ClipError]:
    """:func:`clip_errors` for the linear modes (lbs, matrix), by products of differences.

    Per bone and frame, in float64: D (the exact delta's 3×4 rows), D_fit (the fitted texels as the
    skinner applies them), and per precision D_p (its stored texels and pivots, decoded exactly).
    For a block of vertices sharing few bones (:func:`vertex_blocks`) one float64 product of their
    weight rows (:func:`weight_rows`) with the stacked [D, D_fit − D, D_p − D_fit, …] gives every
    vertex's exact position, fit error and drift at every frame. The influence LODs' errors are
    (X_k − X) D + X_k (D_fit − D) of their renormalised weights X_k.

    What this measures of a precision is the rounding of its texels and pivots, propagated exactly
    (float64) through the skin; the float32 arithmetic the GPU then adds (a few float32 ulps of the
    vertex's coordinates, ~1e-7 of them, far below the texture_drift tolerances) is not in it:
    ``bonevat verify`` measures it against the float32 decoder. The per-mesh bounds are those of
    these positions (D_p applied exactly) rather than of a float32 decode.
    """
    v = len(vs.positions)
    nb = len(pivots)
    names = list(stored)
    fit = np.zeros(v)
    drift = {p: np.zeros(v) for p in names}
    vlo = {p: np.full((v, 3), np.inf) for p in names}
    vhi = {p: np.full((v, 3), -np.inf) for p in names}
    lods = lod_inputs(vs, mode)
    lod = {k: np.zeros(len(sel)) for k, (sel, _, _) in lods.items()}
    blocks = _weight_blocks(vs, mode)
    kinds = 2 + len(names)
    largest = max((len(r) for r, _, _, _ in blocks), default=1)
    chunk = max(1, min(budget // largest, (budget * 8) // max(nb * kinds * 12, 1)))
    for f0 in range(0, len(deltas), chunk):
        sl = slice(f0, f0 + chunk)
        fc = len(deltas[sl])
        exact = np.moveaxis(deltas[sl, :nb, :3, :], (2, 3), (0, 1))
        fitted = affine_components(mode, texels[sl], pivots)
        mats = [exact, fitted - exact]
        for p in names:
            texels_p, pivots_p = stored[p]
            mats.append(affine_components(mode, texels_p[sl], pivots_p[:nb]) - fitted)
        table = _bone_columns(mats)
        width = 3 * fc
        for rows, used, x, xl in blocks:
            cols = table[used].reshape(4 * len(used), kinds * width)
            y = (x @ cols).reshape(len(rows), kinds, 3, fc)
            worst = _norm_max(y[:, 1:])  # (n, 1 + precisions)
            fit[rows] = np.maximum(fit[rows], worst[:, 0])
            fitted_pos = y[:, 0] + y[:, 1]
            for i, p in enumerate(names):
                drift[p][rows] = np.maximum(drift[p][rows], worst[:, 1 + i])
                gpu = fitted_pos + y[:, 2 + i]
                vlo[p][rows] = np.minimum(vlo[p][rows], gpu.min(axis=2))
                vhi[p][rows] = np.maximum(vhi[p][rows], gpu.max(axis=2))
            for k, (inside, at, dk, xk) in xl.items():
                e = dk @ cols[:, :width]
                e += xk @ cols[:, width : 2 * width]
                lod[k][at] = np.maximum(lod[k][at], _norm_max(e.reshape(len(inside), 3, fc)))
    gap = 0.0
    if v and len(deltas):
        ends = skin_in_blocks(vs.positions, vs.bones, vs.weights, deltas[[0, -1]])
        gap = float(np.linalg.norm(ends[1] - ends[0], axis=1).max())
    return _clip_result(fit, drift, vlo, vhi, mesh_offsets, gap, lods, lod)


#: Frames whose per-bone matrices :func:`compiled_linear_clip_errors` forms at once (kinds × 12 ×
#: bones float64 each: 18 MiB for 4 kinds of 128 bones) where numpy forms them.
COMPILED_CHUNK_FRAMES = 1024

#: Whether :func:`compiled_linear_clip_errors` has each pass's float32 matrices formed by a kernel
#: (:func:`bonevat.kernels.skin.clip_pass`: the same floats, one pass of the texels where numpy's
#: :func:`bonevat.decode.affine_components` and the differences took a dozen over whole chunks);
#: False forms them with numpy (tests/test_bake_shortcuts.py bakes the same either way).
COMPILED_TABLES = True


def compiled_linear_clip_errors(
    vs: VertexSet,
    deltas: np.ndarray,
    texels: np.ndarray,
    pivots: np.ndarray,
    stored: dict[str, tuple[np.ndarray, np.ndarray]],
    mesh_offsets: np.ndarray,
    mode: str = "lbs",
) -> dict[str, ClipError]:
    """:func:`linear_clip_errors` with its vertex × frame products and reductions done by a compiled
    kernel (:func:`bonevat.kernels.skin.linear_clip_pass`) in float64: the same per-bone matrices
    D, D_fit − D and D_p − D_fit, applied to each vertex's own four influences rather than by dense
    float32 products of weight rows. Equal to :func:`linear_clip_errors` within that function's
    float32 rounding (tests/test_kernels.py)."""
    v = len(vs.positions)
    names = list(stored)
    fit = np.zeros(v)
    drift = {p: np.zeros(v) for p in names}
    vlo = {p: np.full((v, 3), np.inf) for p in names}
    vhi = {p: np.full((v, 3), -np.inf) for p in names}
    lods = lod_inputs(vs, mode)
    lod = {k: np.zeros(len(sel)) for k, (sel, _, _) in lods.items()}
    for f, d, lo, hi, lk in _compiled_passes(vs, deltas, texels, pivots, stored, mode, lods):
        np.maximum(fit, f, out=fit)
        for i, p in enumerate(names):
            np.maximum(drift[p], d[i], out=drift[p])
            np.minimum(vlo[p], lo[i], out=vlo[p])
            np.maximum(vhi[p], hi[i], out=vhi[p])
        for k in lod:
            np.maximum(lod[k], lk[k], out=lod[k])
    gap = 0.0
    if v and len(deltas):
        ends = skin_in_blocks(vs.positions, vs.bones, vs.weights, deltas[[0, -1]])
        gap = float(np.linalg.norm(ends[1] - ends[0], axis=1).max())
    return _clip_result(fit, drift, vlo, vhi, mesh_offsets, gap, lods, lod)


def _compiled_passes(vs: VertexSet, deltas, texels, pivots, stored: dict, mode: str, lods: dict):
    """:func:`bonevat.kernels.skin.linear_clip_pass`' figures of the clip's frames: of the whole clip
    at once where a kernel forms the matrices (:data:`COMPILED_TABLES`), else of each chunk of
    :data:`COMPILED_CHUNK_FRAMES` frames whose matrices numpy forms."""
    from bonevat.kernels.skin import clip_pass, linear_clip_pass

    if COMPILED_TABLES:
        if len(deltas):
            yield clip_pass(
                vs.positions, vs.bones, vs.weights, mode, deltas, texels, pivots, [*stored.values()], lods
            )
        return
    nb = len(pivots)
    for f0 in range(0, len(deltas), COMPILED_CHUNK_FRAMES):
        sl = slice(f0, f0 + COMPILED_CHUNK_FRAMES)
        exact = np.moveaxis(deltas[sl, :nb, :3, :], (2, 3), (0, 1))
        fitted = affine_components(mode, texels[sl], pivots)
        mats = [exact, fitted - exact]
        for texels_p, pivots_p in stored.values():
            mats.append(affine_components(mode, texels_p[sl], pivots_p[:nb]) - fitted)
        yield linear_clip_pass(vs.positions, vs.bones, vs.weights, mats, lods)


def _clip_result(fit, drift, vlo, vhi, mesh_offsets, gap, lods, lod) -> dict[str, ClipError]:
    """Each precision's ClipError from the per-vertex figures: drift, vlo, vhi {precision: (V,) or
    (V, 3)}, the per-mesh bounds taken over each mesh's vertices (mesh_offsets (M + 1,))."""
    m = len(mesh_offsets) - 1
    lo = {p: np.full((m, 3), np.inf) for p in drift}
    hi = {p: np.full((m, 3), -np.inf) for p in drift}
    for p in drift:
        for k in range(m):
            a, b = mesh_offsets[k], mesh_offsets[k + 1]
            if b > a:
                lo[p][k] = vlo[p][a:b].min(axis=0)
                hi[p][k] = vhi[p][a:b].max(axis=0)
    per_vertex = {k: _lod_per_vertex(fit, sel, lod[k]) for k, (sel, _, _) in lods.items()}
    return {p: ClipError(fit, drift[p], lo[p], hi[p], gap, per_vertex) for p in drift}


def clip_errors_per_vertex(
    vs: VertexSet,
    deltas: np.ndarray,
    texels: np.ndarray,
    pivots: np.ndarray,
    stored: dict[str, tuple[np.ndarray, np.ndarray]],
    mesh_offsets: np.ndarray,
    mode: str = "lbs",
    budget: int = VERTEX_FRAME_BUDGET,
) -> dict[str, ClipError]:
    """:func:`clip_errors` by skinning every vertex at every frame (what it computed before the
    linear path; still the path of dqs and the vertex mode, and the cross-check of the tests),
    through SKINNERS (for dqs the linear skinner, equal to skin_dqs within float rounding) against
    the exact blend Σ w D as products (:func:`bonevat.decode.skin_matrices_linear`).

    Worst error per vertex over a clip's frames, for each stored precision at once.

    deltas : (F, B, 4, 4); texels : (F, B, T, 4) float64; stored : {precision: (texels in the
    texture's dtype, pivots as stored)}; mesh_offsets : (M + 1,) first vertex of each mesh
    (vertices are grouped by mesh). The exact and fitted skins are computed once for all, a chunk
    of frames at a time (``budget`` vertex-frames, see :func:`frames_per_chunk`), reduced to
    per-vertex maxima and per-mesh bounds as they go: memory grows with V + B × F, not V × F.
    """
    v = len(vs.positions)
    chunk = frames_per_chunk(v, budget)
    skin = SKINNERS[mode]
    fit = np.zeros(v)
    drift = {p: np.zeros(v) for p in stored}
    vlo = {p: np.full((v, 3), np.inf) for p in stored}  # per vertex over the frames, then per mesh
    vhi = {p: np.full((v, 3), -np.inf) for p in stored}
    pos32 = vs.positions.astype(np.float32)
    w32 = vs.weights.astype(np.float32)
    first = last = None
    lods = lod_inputs(vs, mode)
    lod = {k: np.zeros(len(sel)) for k, (sel, _, _) in lods.items()}
    for f0 in range(0, len(deltas), chunk):
        sl = slice(f0, f0 + chunk)
        approx, _ = skin(vs.positions, None, vs.bones, vs.weights, texels[sl], pivots)
        if mode == "vertex":  # the texels are the rig's own result: nothing is fitted
            exact = approx
        else:  # Σ w D as products of per-bone matrices, equal to skin_matrices within float64 rounding
            exact, _ = skin_matrices_linear(vs.positions, vs.bones, vs.weights, deltas[sl])
        fit = np.maximum(fit, _distance(approx, exact).max(axis=0))
        for k, (sel, bk, wk) in lods.items():
            lod_k, _ = skin(vs.positions[sel], None, bk, wk, texels[sl], pivots)
            lod[k] = np.maximum(lod[k], _distance(lod_k, exact[:, sel]).max(axis=0))
        for p, (texels_p, pivots_p) in stored.items():
            gpu, _ = skin(
                pos32, None, vs.bones, w32, texels_p[sl].astype(np.float32), pivots_p.astype(np.float32)
            )
            gpu = gpu.astype(np.float64)
            drift[p] = np.maximum(drift[p], _distance(gpu, approx).max(axis=0))
            np.minimum(vlo[p], gpu.min(axis=0), out=vlo[p])
            np.maximum(vhi[p], gpu.max(axis=0), out=vhi[p])
        if first is None:
            first = exact[0]
        last = exact[-1]
    gap = float(np.linalg.norm(last - first, axis=1).max()) if v else 0.0
    return _clip_result(fit, drift, vlo, vhi, mesh_offsets, gap, lods, lod)


def _distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|a − b| over a last axis of 3: np.linalg.norm's sum of squares, left to right, without its
    reduction over a short axis (the same bits, fewer passes)."""
    d = a - b
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return np.sqrt(x * x + y * y + z * z)


def diagonals(vs: VertexSet, rest_deltas: np.ndarray, mesh_count: int) -> np.ndarray:
    """(M,) bounding-box diagonal of each mesh in the scene's rest pose, in scene units.

    rest_deltas : (B, 4, 4) deltas of the rest pose. Measured after skinning because the deltas
    may scale (a rig whose inverse bind matrices undo a 0.01 root scale, say).
    """
    world = skin_in_blocks(vs.positions, vs.bones, vs.weights, rest_deltas)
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
