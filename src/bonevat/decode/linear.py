"""Linear skinners: lbs and matrix as BLAS products of per-bone matrices, dqs of dual quaternions.

lbs and matrix skins are linear in one 3×4 matrix [A | c] per bone and frame (bone_affines): the
vertex's position is Σ_k w_k (A_k v + c_k). The skinners here decode every bone's matrix once per
frame (B × F work, in the texels' dtype: float32 texels give float32 arithmetic, as on a GPU), then
blend all vertices and frames in BLAS products of the vertices' weight ⊗ [v; 1] rows (weight_rows)
with the stacked matrices of the bones they use (vertex_blocks). They evaluate the specification's
expression in another order, so they equal it within float rounding, not bit for bit: the bound is
derived in tests/test_fastdecode.py.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from bonevat.decode.gathers import FAST_SKINNERS, _cross3, skin_dqs_fast
from bonevat.decode.spec import affine_components, rotation_components, skin_lbs, skin_matrix, skin_vertex

#: Bones per block of vertices: a block's product has 4 columns per bone of the union of its
#: vertices' bones, so a cap keeps the dense product near the sparse work (16 weighted terms per
#: vertex) while blocks stay large enough for BLAS to pay. Measured against 16 (CPU time, one BLAS
#: thread, medians of 3): the lbs and matrix decoders 1.18–1.19× faster on bench_verify's
#: neighbouring bones, verify 1.14–1.16× (BrainStem-sized, Soldier), the bake's accuracy pass the
#: same (Soldier 1.04×): Soldier's blocks are then 22 instead of 6, at 1.55 columns per used
#: column instead of 3.4.
BLOCK_BONES = 6
#: Vertices per block at most (a block's product holds rows × 3 × frames values per kind).
BLOCK_ROWS = 4096


def vertex_blocks(bones: np.ndarray, weights: np.ndarray, cap: int = BLOCK_BONES, rows: int = BLOCK_ROWS):
    """Blocks of vertices that share few bones: [(vertex indices (n,), bones (U,) sorted)], every
    vertex in exactly one. Vertices are grouped by their first (strongest) bone, and consecutive
    groups merge while the union of their bones with weight stays within ``cap`` bones and ``rows``
    vertices (one group over the cap is a block of its own)."""
    order = np.lexsort(bones.T[::-1]) if bones.size else np.arange(len(bones))
    first = bones[order, 0] if bones.size else np.zeros(len(bones), dtype=np.int64)
    cuts = np.flatnonzero(np.diff(first)) + 1
    out: list[tuple[np.ndarray, np.ndarray]] = []
    cur: list[np.ndarray] = []
    union = np.empty(0, dtype=np.int64)
    for group in np.split(order, cuts) if len(order) else []:
        used = np.unique(bones[group][weights[group] != 0]).astype(np.int64)
        merged = np.union1d(union, used)
        size = sum(len(g) for g in cur) + len(group)
        if cur and (len(merged) > cap or size > rows):
            out.append((np.concatenate(cur), union))
            cur, merged = [], used
        cur.append(group)
        union = merged
    if cur:
        out.append((np.concatenate(cur), union))
    return out


def weight_rows(
    vectors: np.ndarray, bones: np.ndarray, weights: np.ndarray, used: np.ndarray, homogeneous: bool = True
) -> np.ndarray:
    """(n, 4U) rows X with X[v, 4u + j] = Σ_k [bones[v, k] = used[u]] weights[v, k] · (v, 1)_j, in
    the dtype of ``vectors``: the skin of these vertices by per-bone 3×4 matrices M is X @ M[used]
    (each bone's M^T stacked). homogeneous=False: (n, 3U) rows of w · n for directions (3×3 parts).
    Influences of zero weight add nothing (their bone need not be in ``used``)."""
    n, dt = len(vectors), vectors.dtype
    width = 4 if homogeneous else 3
    x = np.zeros((n, len(used), width), dt)
    vec = np.concatenate([vectors, np.ones((n, 1), dt)], axis=1) if homogeneous else vectors
    slot = np.minimum(np.searchsorted(used, bones), max(len(used) - 1, 0))
    w = weights.astype(dt)
    for k in range(bones.shape[1]):
        live = np.flatnonzero(w[:, k] != 0)
        np.add.at(x, (live, slot[live, k]), w[live, k, None] * vec[live])
    return x.reshape(n, width * len(used))


class _BlockCache:
    """The blocks and weight rows of the last few vertex sets skinned (verify skins each mesh many
    times, a chunk of times at a time), as ``build`` makes them (the linear skinners' blocks, or
    the dqs skinner's :class:`DqsBlocks`): recomputed only when the arrays' contents change. At most
    ``size`` entries and ``max_bytes`` of arrays (the newest entry always stays). The entry list is
    replaced, never changed in place, so threads may share it: a race only builds an entry twice."""

    def __init__(self, size: int = 16, max_bytes: int = 256 << 20, build=None):
        self.size = size
        self.max_bytes = max_bytes  # the newest entry stays whatever its size
        #: (positions, normals, bones, weights, dtype) → the entry's value (the linear blocks by default)
        self.build = build or _linear_blocks
        self.entries: list[tuple[tuple, np.dtype, object]] = []

    def get(self, positions, normals, bones, weights, dtype) -> list:
        key = (positions, normals, bones, weights)
        for ent_key, ent_dtype, blocks in self.entries:
            if ent_dtype == dtype and all(
                (a is None and b is None)
                or (a is not None and b is not None and a.shape == b.shape and np.array_equal(a, b))
                for a, b in zip(ent_key, key, strict=True)
            ):
                return blocks
        blocks = self.build(positions, normals, bones, weights, dtype)
        copies = tuple(None if a is None else np.array(a, copy=True) for a in key)
        kept, total = [], 0
        for entry in [(copies, dtype, blocks), *self.entries][: self.size]:
            total += sum(a.nbytes for a in entry[0] if a is not None) + _nbytes(entry[2])
            if kept and total > self.max_bytes:
                break
            kept.append(entry)
        self.entries = kept
        return blocks


def _linear_blocks(positions, normals, bones, weights, dtype) -> list:
    """[(rows, used bones, weight rows of positions, of normals or None)] of every vertex block."""
    pos = positions.astype(dtype)
    nrm = None if normals is None else normals.astype(dtype)
    blocks = []
    for rows, used in vertex_blocks(bones, weights):
        x = weight_rows(pos[rows], bones[rows], weights[rows], used)
        xn = None if nrm is None else weight_rows(nrm[rows], bones[rows], weights[rows], used, False)
        blocks.append((rows, used, x, xn))
    return blocks


def _nbytes(value) -> int:
    """Bytes of the arrays in a cache entry's value (arrays, lists, tuples, dataclasses of them)."""
    if isinstance(value, np.ndarray):
        return value.nbytes
    if isinstance(value, (list, tuple)):
        return sum(_nbytes(v) for v in value)
    if hasattr(value, "__dataclass_fields__"):
        return sum(_nbytes(getattr(value, k)) for k in value.__dataclass_fields__)
    return 0


_BLOCKS = _BlockCache()


def _affine_table(parts: np.ndarray) -> np.ndarray:
    """Per-bone components (R, C, F, B) → (B, C, R · F): bone b's rows on the vector side, columns
    by output coordinate then frame."""
    r, c, f, b = parts.shape
    return np.ascontiguousarray(parts.transpose(3, 1, 0, 2)).reshape(b, c, r * f)


def _blend_linear(blocks, tables: list[np.ndarray], which: int, outs: list[np.ndarray]) -> None:
    """outs[k] (F, V, 3) ← every block's product with tables[k] (B, C, 3F), all tables in one
    product per block: which 2 is the weight rows of positions, 3 of normals. The blocks' vertices
    are written in block order into contiguous ranges, then put back in vertex order once."""
    f = outs[0].shape[0]
    width = 3 * f
    perm = np.concatenate([blk[0] for blk in blocks]) if blocks else np.zeros(0, dtype=np.int64)
    ordered = bool(np.all(perm[1:] > perm[:-1]))  # a permutation in order: the identity
    dest = outs if ordered else [np.empty_like(o) for o in outs]
    start = 0
    for blk in blocks:
        rows, used, x = blk[0], blk[1], blk[which]
        n = len(rows)
        at = slice(start, start + n)
        if not len(used):
            for o in dest:
                o[:, at] = 0.0
            start += n
            continue
        cols = [t[used].reshape(x.shape[1], width) for t in tables]
        y = x @ (cols[0] if len(cols) == 1 else np.concatenate(cols, axis=1))
        for k, o in enumerate(dest):
            o[:, at] = y[:, k * width : (k + 1) * width].reshape(n, 3, f).transpose(2, 0, 1)
        start += n
    if not ordered:
        inv = np.empty_like(perm)
        inv[perm] = np.arange(len(perm))
        for o, d in zip(outs, dest, strict=True):
            np.take(d, inv, axis=1, out=o)


def blend_components(
    positions: np.ndarray,
    bones: np.ndarray,
    weights: np.ndarray,
    comps: list[np.ndarray],
    normals: np.ndarray | None = None,
    normal_comps: np.ndarray | None = None,
) -> tuple[list[np.ndarray], np.ndarray | None]:
    """Σ_k w_k (A_k v + c_k) for several sets of per-bone matrices at once, in one product per
    block of vertices: comps [(3, 4, F, B)] component-major (see :func:`affine_components`), all in
    one dtype → [(F, V, 3)]; with normals and normal_comps (3, 3, F, B), Σ_k w_k N_k n (F, V, 3),
    not normalised."""
    dt = comps[0].dtype
    f = comps[0].shape[2]
    outs = [np.empty((f, len(positions), 3), dt) for _ in comps]
    nrm = None if normals is None else np.empty((f, len(positions), 3), dt)
    if f and len(positions):
        blocks = _BLOCKS.get(positions, normals, bones, weights, dt)
        _blend_linear(blocks, [_affine_table(c) for c in comps], 2, outs)
        if nrm is not None:
            _blend_linear(blocks, [_affine_table(normal_comps)], 3, [nrm])
    return outs, nrm


#: The linear skinners' products cost Σ over blocks of vertices × bones used, the gathers vertices ×
#: influences: past this ratio (vertices that share few bones, e.g. influences drawn at random from
#: a large skeleton) the linear skinners hand the call to the fast gathers, which then do less work.
LINEAR_DENSITY_LIMIT = 4.5


def _linear(mode: str):
    def skin(positions, normals, bones, weights, texels, pivots):
        dt = texels.dtype
        lead = texels.shape[:-3]
        tx = texels.reshape((-1, *texels.shape[-3:]))
        piv = np.asarray(pivots)
        limit = min(tx.shape[1], len(piv))
        if bones.size and (bones.min() < 0 or bones.max() >= limit):
            raise IndexError(f"bone indices must lie in [0, {limit})")
        shape = (*lead, len(positions), 3)
        pos = np.empty((len(tx), len(positions), 3), dt)
        nrm = None if normals is None else np.empty_like(pos)
        if len(tx) and len(positions):
            blocks = _BLOCKS.get(positions, normals, bones, weights, dt)
            dense = sum(len(blk[0]) * len(blk[1]) for blk in blocks) / max(bones.size, 1)
            if dense > LINEAR_DENSITY_LIMIT:  # vertices share few bones: the gathers do less work
                return FAST_SKINNERS[mode](positions, normals, bones, weights, texels, pivots)
            comps = affine_components(mode, tx[:, :limit], piv[:limit], dtype=dt)  # (3, 4, F, B)
            _blend_linear(blocks, [_affine_table(comps)], 2, [pos])
            if nrm is not None:
                if mode == "lbs":  # normals turn by the rotation alone
                    lin = rotation_components(np.moveaxis(tx[:, :limit, 1, :], -1, 0))
                else:
                    lin = comps[:, :3]
                _blend_linear(blocks, [_affine_table(lin)], 3, [nrm])
                x, y, z = nrm[..., 0], nrm[..., 1], nrm[..., 2]
                length = np.sqrt(x * x + y * y + z * z)  # _unit's, without np.linalg.norm's passes
                nrm /= np.maximum(length, dt.type(1e-30))[..., None]
        return pos.reshape(shape), (None if nrm is None else nrm.reshape(shape))

    spec = {"lbs": skin_lbs, "matrix": skin_matrix}[mode]
    skin.__name__ = f"skin_{mode}_linear"
    skin.__doc__ = (
        f":func:`{spec.__name__}` as products of per-bone matrices (see the module's head): the same"
        " result within float rounding."
    )
    return skin


skin_lbs_linear = _linear("lbs")
skin_matrix_linear = _linear("matrix")


# --- dqs ---
# The dqs blend Σ_k s_k w_k (r_k, d_k) is linear in each bone's dual quaternion (8 numbers) but for
# the antipodality sign s_k = −1 where r_k · r_first < 0 (r_first the real part of the vertex's first
# influence, whatever its weight), else 1: a sign per frame of the pair (first bone, bone). Vertices
# grouped by their first bone (dqs_blocks) share it, so a block's blend is one BLAS product of its
# weight columns with the bones' dual quaternions, each column flipped per frame by its pair's sign.
# The sign is decided on the same dot product, formed in the same order in the texels' dtype, as the
# specification's (x_k x_first + y_k y_first + z_k z_first + w_k w_first, left to right, as its np.sum
# over the 4 components adds them), so every vertex takes the specification's signs bit for bit;
# the rest is the same expression in another order, normalisation folded into one factor 2 / |r|²
# (see _dqs_apply). The result equals skin_dqs within the float rounding bound derived in
# tests/test_fastdecode.py.

#: Vertices per dqs block at most; the blend and the per-vertex tail run over tiles of consecutive
#: blocks of about DQS_TILE_ELEMENTS frames × vertices, which stay in the CPU's cache.
DQS_BLOCK_ROWS = 1024
DQS_TILE_ELEMENTS = 65536
#: Frames a linear dqs call blends at once (its signed table and tiles scale with them).
DQS_FRAMES = 16


@dataclass
class DqsBlocks:
    """Vertices grouped by their first bone, for :func:`skin_dqs_linear`.

    perm : (V,) vertex indices in block order (identity: it is 0, 1, …; inverse undoes it);
    pair_ref, pair_bone : (P,) the (first bone, bone) pair of every weight column, blocks' columns
    consecutive; blocks : [(first vertex in block order, vertex count, first column, column count,
    weights (U, n))], weights[u, j] the summed weight that block vertex j gives bone
    pair_bone[first column + u]; positions, normals : (3, V) by component in block order (normals
    None); density : Σ block vertices × columns over vertices × influences (the products' work
    over the gathers')."""

    perm: np.ndarray
    identity: bool
    inverse: np.ndarray
    pair_ref: np.ndarray
    pair_bone: np.ndarray
    blocks: list
    positions: np.ndarray
    normals: np.ndarray | None
    density: float


def dqs_blocks(positions, normals, bones, weights, dtype, rows: int = DQS_BLOCK_ROWS) -> DqsBlocks:
    """:class:`DqsBlocks` of these vertices: one block per first bone (split every ``rows``
    vertices), its columns the bones its vertices weight (zero weights add nothing)."""
    n = len(bones)
    first = bones[:, 0] if bones.size else np.zeros(n, dtype=np.int64)
    perm = np.argsort(first, kind="stable")
    cuts = np.flatnonzero(np.diff(first[perm])) + 1
    w = weights.astype(dtype)
    refs, cols, blocks = [], [], []
    start = ncol = 0
    for group in np.split(perm, cuts) if n else []:
        for at in range(0, len(group), rows):
            sel = group[at : at + rows]
            b, ws = bones[sel], w[sel]
            used = np.unique(b[ws != 0]).astype(np.int64)
            x = np.zeros((len(used), len(sel)), dtype)
            slot = np.minimum(np.searchsorted(used, b), max(len(used) - 1, 0))
            for k in range(b.shape[1]):  # one entry per vertex for each k: no repeated index
                live = np.flatnonzero(ws[:, k] != 0)
                x[slot[live, k], live] += ws[live, k]
            refs.append(np.full(len(used), first[sel[0]], dtype=np.int64))
            cols.append(used)
            blocks.append((start, len(sel), ncol, len(used), x))
            start += len(sel)
            ncol += len(used)
    empty = np.zeros(0, dtype=np.int64)
    pos = np.ascontiguousarray(positions.astype(dtype)[perm].T)
    nrm = None if normals is None else np.ascontiguousarray(normals.astype(dtype)[perm].T)
    work = sum(cnt * u for _, cnt, _, u, _ in blocks)
    inverse = np.empty_like(perm)
    inverse[perm] = np.arange(n)
    return DqsBlocks(
        perm,
        bool(np.all(perm[1:] > perm[:-1])),
        inverse,
        np.concatenate(refs) if refs else empty,
        np.concatenate(cols) if cols else empty,
        blocks,
        pos,
        nrm,
        work / max(bones.size, 1),
    )


_DQS_BLOCKS = _BlockCache(build=dqs_blocks)


def _dqs_apply(b: np.ndarray, v: np.ndarray, n: np.ndarray | None, pos: np.ndarray, nrm) -> None:
    """The rigid motion of unnormalised blended dual quaternions b (8, F, m) (real xyzw, dual xyzw)
    applied to positions v (3, m) into pos (3, F, m) by component, and normals n (3, m) into nrm.

    With r̂ = r / |r|, d̂ = d / |r| and s = 2 / |r|²: R(r̂) v = v + s (r_w (r⃗ × v) + r⃗ × (r⃗ × v)) and
    the translation 2 (r̂_w d̂⃗ − d̂_w r̂⃗ + r̂⃗ × d̂⃗) = s (r_w d⃗ − d_w r⃗ + r⃗ × d⃗), so with c = r⃗ × v and
    a = c + d⃗: v' = v + s (r⃗ × a + r_w a − d_w r⃗), n' = n + s (r⃗ × (r⃗ × n) + r_w (r⃗ × n))."""
    rx, ry, rz, rw, dx, dy, dz, dw = b
    s = rx * rx
    s += ry * ry
    s += rz * rz
    s += rw * rw
    np.divide(2.0, s, out=s)
    for vec, out, moves in ((v, pos, True), (n, nrm, False)):
        if vec is None:
            continue
        vx, vy, vz = vec
        c = _cross3(rx, ry, rz, vx, vy, vz)
        if moves:
            for ci, di in zip(c, (dx, dy, dz), strict=True):
                ci += di
        g = _cross3(rx, ry, rz, *c)
        for i, (gi, ci) in enumerate(zip(g, c, strict=True)):
            ci *= rw
            gi += ci
            if moves:
                gi -= dw * (rx, ry, rz)[i]
            gi *= s
            np.add(gi, vec[i], out=out[i])


def skin_dqs_linear(positions, normals, bones, weights, texels, pivots=None):
    """:func:`skin_dqs` as products of per-bone dual quaternions (see the module's head): the same
    signs, the same result within float rounding. Rigs whose vertices share few bones (past
    LINEAR_DENSITY_LIMIT) go to the fast gathers, as the lbs and matrix linear skinners do."""
    dt = texels.dtype
    lead = texels.shape[:-3]
    tx = texels.reshape((-1, *texels.shape[-3:]))
    nb = tx.shape[1]
    if bones.size and (bones.min() < 0 or bones.max() >= nb):
        raise IndexError(f"bone indices must lie in [0, {nb})")
    shape = (*lead, len(positions), 3)
    pos = np.empty((len(tx), len(positions), 3), dt)
    nrm = None if normals is None else np.empty_like(pos)
    if not (len(tx) and len(positions)):
        return pos.reshape(shape), (None if nrm is None else nrm.reshape(shape))
    plan = _DQS_BLOCKS.get(positions, normals, bones, weights, dt)
    if plan.density > LINEAR_DENSITY_LIMIT:
        return skin_dqs_fast(positions, normals, bones, weights, texels, pivots)
    # by component in block order, then interleaved into vertex order once
    dest_pos = np.empty((3, len(tx), len(positions)), dt)
    dest_nrm = None if nrm is None else np.empty_like(dest_pos)
    for f0 in range(0, len(tx), DQS_FRAMES):
        t = tx[f0 : f0 + DQS_FRAMES]
        f = len(t)
        qr, qb = t[:, plan.pair_ref, 0, :], t[:, plan.pair_bone, 0, :]  # (F, P, 4)
        dot = qb[..., 0] * qr[..., 0]  # r_k · r_first as the specification sums it
        for c in range(1, 4):
            dot += qb[..., c] * qr[..., c]
        signed = t[:, plan.pair_bone].reshape(f, -1, 8).transpose(2, 0, 1)  # (8, F, P)
        table = np.where(dot < 0, -signed, signed).reshape(8 * f, -1)
        tile = max(DQS_BLOCK_ROWS, DQS_TILE_ELEMENTS // f)
        i = 0
        while i < len(plan.blocks):
            v0 = plan.blocks[i][0]
            j, m = i, 0
            while j < len(plan.blocks) and (j == i or m + plan.blocks[j][1] <= tile):
                m += plan.blocks[j][1]
                j += 1
            buf = np.empty((8 * f, m), dt)
            for start, cnt, c0, u, x in plan.blocks[i:j]:
                at = slice(start - v0, start - v0 + cnt)
                if u:
                    np.matmul(table[:, c0 : c0 + u], x, out=buf[:, at])
                else:
                    buf[:, at] = 0.0
            vs = slice(v0, v0 + m)
            _dqs_apply(
                buf.reshape(8, f, m),
                plan.positions[:, vs],
                None if nrm is None else plan.normals[:, vs],
                dest_pos[:, f0 : f0 + f, vs],
                None if nrm is None else dest_nrm[:, f0 : f0 + f, vs],
            )
            i = j
    for out, dest in ((pos, dest_pos), (nrm, dest_nrm)):
        for c in range(3 if out is not None else 0):
            out[..., c] = dest[c] if plan.identity else np.take(dest[c], plan.inverse, axis=1)
    return pos.reshape(shape), (None if nrm is None else nrm.reshape(shape))


#: The linear skinners by mode (lbs and matrix blend per-bone matrices, dqs per-bone dual
#: quaternions, sign-flipped per first bone).
LINEAR_SKINNERS = MappingProxyType(
    {"lbs": skin_lbs_linear, "matrix": skin_matrix_linear, "dqs": skin_dqs_linear, "vertex": skin_vertex}
)


def skin_matrices_linear(
    positions: np.ndarray,
    bones: np.ndarray,
    weights: np.ndarray,
    mats: np.ndarray,
    normals: np.ndarray | None = None,
    normal_mats: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """:func:`skin_matrices` (the reference linear blend skinning) as products: mats (..., B, 4, 4)
    or (..., B, 3, 4) → positions (..., V, 3) in mats' dtype, equal to skin_matrices within float
    rounding (the weighted sums run in another order). With normals and normal_mats (..., B, 3, 3)
    also Σ_k w_k N_k n, (..., V, 3), not normalised."""
    dt = mats.dtype
    lead = mats.shape[:-3]
    m = mats.reshape((-1, *mats.shape[-3:]))
    shape = (*lead, len(positions), 3)
    pos = np.empty((len(m), len(positions), 3), dt)
    nrm = None if normals is None else np.empty_like(pos)
    if bones.size and (bones.min() < 0 or bones.max() >= m.shape[1]):
        raise IndexError(f"bone indices must lie in [0, {m.shape[1]})")
    if len(m) and len(positions):
        blocks = _BLOCKS.get(positions, normals, bones, weights, dt)
        _blend_linear(blocks, [_affine_table(np.moveaxis(m[..., :3, :], (-2, -1), (0, 1)))], 2, [pos])
        if nrm is not None:
            nm = normal_mats.reshape((-1, *normal_mats.shape[-3:])).astype(dt)
            _blend_linear(blocks, [_affine_table(np.moveaxis(nm, (-2, -1), (0, 1)))], 3, [nrm])
    return pos.reshape(shape), (None if nrm is None else nrm.reshape(shape))
