"""Compiled midpoint differences of the rate search: at each frame interval's midpoint, the linear
modes' blend of the two frames' transforms less the transform of the rig's pose there.

:func:`interval_diffs` computes what :func:`bonevat.stages.grids._interval_diffs` computes with numpy
from the same texels (its specification, tested bit for bit in tests/test_bake_shortcuts.py):
``mode_affines(blend(a, b, 0.5)) − mode_affines(mid)`` per kept interval and bone, with
:func:`bonevat.decode.spec.affine_components`'s operations in its order, one bone's twelve values at a
time instead of numpy's temporaries of every bone and interval. All arithmetic is float64.
"""

from __future__ import annotations

import numpy as np

from bonevat.jit import kernel, use_kernels

#: the modes whose skin is linear in per-bone 3×4 matrices (the dqs measure has its own decode)
LINEAR_MODES = ("lbs", "matrix")


@kernel(inline="always")
def _rotation(x, y, z, w, s):  # pragma: no cover - compiled
    """R(q / |q|) · s row by row, as :func:`bonevat.decode.spec.rotation_components` then
    ``affine_components``' scaling compute it."""
    r = 2.0 / (x * x + y * y + z * z + w * w)
    xx, yy, zz, xy, xz, yz = x * x, y * y, z * z, x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return (
        (1.0 - r * (yy + zz)) * s,
        (r * (xy - wz)) * s,
        (r * (xz + wy)) * s,
        (r * (xy + wz)) * s,
        (1.0 - r * (xx + zz)) * s,
        (r * (yz - wx)) * s,
        (r * (xz - wy)) * s,
        (r * (yz + wx)) * s,
        (1.0 - r * (xx + yy)) * s,
    )


@kernel
def _diffs(texels, pivots, lbs, firsts, slots, out):  # pragma: no cover - compiled
    """out[..., slots[n]] (B, 3, 4) for each interval n from frame ``firsts[n]`` of ``texels`` (frames
    at even indices, midpoints at odd): affine(a + (b − a) · 0.5) − affine(mid) per bone, the
    affine of :func:`bonevat.decode.spec.affine_components`: lbs texels (translation, scale),
    (quaternion) when ``lbs``, else matrix rows; the translation column p + moved − A p."""
    kinds = texels.shape[2]
    t = np.empty((2, 3, 4))  # the blended texels, then the midpoint's
    aff = np.empty((2, 3, 4))
    for n in range(firsts.shape[0]):
        f = firsts[n]
        o = slots[n]
        for b in range(out.shape[0]):
            for k in range(kinds):
                for c in range(4):
                    a = texels[f, b, k, c]
                    t[0, k, c] = a + (texels[f + 2, b, k, c] - a) * 0.5
                    t[1, k, c] = texels[f + 1, b, k, c]
            px, py, pz = pivots[b, 0], pivots[b, 1], pivots[b, 2]
            for side in range(2):
                m = aff[side]
                if lbs:
                    q, s = t[side, 1], t[side, 0, 3]
                    r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rotation(q[0], q[1], q[2], q[3], s)
                    m[0, 0], m[0, 1], m[0, 2] = r00, r01, r02
                    m[1, 0], m[1, 1], m[1, 2] = r10, r11, r12
                    m[2, 0], m[2, 1], m[2, 2] = r20, r21, r22
                    for i in range(3):
                        m[i, 3] = t[side, 0, i]
                else:
                    for i in range(3):
                        for j in range(4):
                            m[i, j] = t[side, i, j]
                for i in range(3):
                    m[i, 3] = (pivots[b, i] + m[i, 3]) - ((m[i, 0] * px + m[i, 1] * py) + m[i, 2] * pz)
            for i in range(3):
                for j in range(4):
                    out[b, i, j, o] = aff[0, i, j] - aff[1, i, j]


def interval_diffs(mode: str, texels: np.ndarray, pivots: np.ndarray, keep: np.ndarray, kept_only: bool):
    """(I, B, 3, 4) float64, I the kept intervals when ``kept_only`` else every interval (the others
    zero): each interval's blended transform less its midpoint's, B the pivots' bones; a view of
    frames-last storage (B, 3, 4, I), which :func:`bonevat.kernels.skin.linear_skin_norms` reads
    without a copy. texels (2F − 1, B', T, 4) float64 of mode ``mode`` (one of
    :data:`LINEAR_MODES`), frames at even indices; keep (F − 1,) bool."""
    pivots = np.ascontiguousarray(pivots, dtype=np.float64)
    kept = np.flatnonzero(keep)
    slots = np.arange(len(kept)) if kept_only else kept
    shape = (len(pivots), 3, 4, len(kept) if kept_only else len(keep))
    out = np.empty(shape) if kept_only else np.zeros(shape)
    _diffs(texels, pivots, mode == "lbs", 2 * kept, slots, out)
    return out.transpose(3, 0, 1, 2)


@kernel
def _bone_bounds(table, pivots, firsts, ends, alpha, beta):  # pragma: no cover - compiled
    """alpha[g, b], beta[g, b] = the largest over the frames firsts[g] ≤ f < ends[g] of table
    (B, 3, 4, F) of ‖A_b(f)‖_F and of |A_b(f) p_b + c_b(f)|, [A | c] the frame's 3×4 matrix, p_b
    the bone's pivot (0 over no frames)."""
    for g in range(firsts.shape[0]):
        for b in range(table.shape[0]):
            px, py, pz = pivots[b, 0], pivots[b, 1], pivots[b, 2]
            a2, b2 = 0.0, 0.0
            for f in range(firsts[g], ends[g]):
                fro, at = 0.0, 0.0
                for i in range(3):
                    r0, r1, r2 = table[b, i, 0, f], table[b, i, 1, f], table[b, i, 2, f]
                    fro += r0 * r0 + r1 * r1 + r2 * r2
                    y = r0 * px + r1 * py + r2 * pz + table[b, i, 3, f]
                    at += y * y
                a2 = max(a2, fro)
                b2 = max(b2, at)
            alpha[g, b] = np.sqrt(a2)
            beta[g, b] = np.sqrt(b2)


def bone_bounds(diff: np.ndarray, pivots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(B,), (B,): per bone the largest Frobenius norm of the 3×3 part of ``diff`` (F, B, 3, 4) over
    its frames, and the largest length of its motion of the bone's pivot: the α and β of
    :func:`bonevat.stages.grids._worst_by_bounds` (which scales its bound by a relative slack that
    covers the rounding of another order of these sums)."""
    alpha, beta = run_bounds(diff, pivots, np.zeros(1, dtype=np.int64))
    return alpha[0], beta[0]


def run_bounds(diff: np.ndarray, pivots: np.ndarray, firsts) -> tuple[np.ndarray, np.ndarray]:
    """(G, B), (G, B): :func:`bone_bounds` of each run of frames of ``diff`` from ``firsts`` (G first
    frames, increasing: a run up to the next, the last to the end; zero for a run of no frames), in
    one call: the per-block bounds of :func:`bonevat.stages.grids._blocks_by_bounds`."""
    pivots = np.ascontiguousarray(pivots, dtype=np.float64)
    firsts = np.asarray(firsts, dtype=np.int64)
    ends = np.append(firsts[1:], len(diff)).astype(np.int64)
    alpha, beta = np.empty((len(firsts), len(pivots))), np.empty((len(firsts), len(pivots)))
    _bone_bounds(diff.transpose(1, 2, 3, 0), pivots, firsts, ends, alpha, beta)
    return alpha, beta


@kernel
def _vertex_bounds(weights, bones, reach, alpha, beta, out):  # pragma: no cover - compiled
    for v in range(weights.shape[0]):
        for g in range(alpha.shape[0]):
            u = 0.0
            for k in range(weights.shape[1]):
                b = bones[v, k]
                u += weights[v, k] * (alpha[g, b] * reach[v, k] + beta[g, b])
            out[v, g] = u


def vertex_bounds(weights, bones, reach, alpha: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """(V, G) Σ_k w_vk (α_g,b_vk · reach_vk + β_g,b_vk): each vertex's bound over each run of
    frames from :func:`run_bounds`' (G, B) terms, ``reach`` (V, K) each influence's distance from its
    bone's pivot (:func:`bonevat.stages.grids._blocks_by_bounds`; summed in influence order, one
    rounding per operation, which its relative slack covers)."""
    out = np.empty((len(weights), len(alpha)))
    _vertex_bounds(
        np.ascontiguousarray(weights, dtype=np.float64),
        np.ascontiguousarray(bones, dtype=np.int64),
        np.ascontiguousarray(reach, dtype=np.float64),
        np.ascontiguousarray(alpha),
        np.ascontiguousarray(beta),
        out,
    )
    return out


@kernel
def _gather_columns(src, cols, where, lengths, out):  # pragma: no cover - compiled
    """out[:, where[k] : where[k] + lengths[k]] = src[:, cols[k] : cols[k] + lengths[k]] per run k."""
    for r in range(src.shape[0]):
        s = src[r]
        o = out[r]
        for k in range(cols.shape[0]):
            c, w = cols[k], where[k]
            for j in range(lengths[k]):
                o[w + j] = s[c + j]


def gather_columns(src: np.ndarray, cols: np.ndarray, where: np.ndarray, out: np.ndarray) -> None:
    """out[:, where[j]] = src[:, cols[j]] for each j: the interval store's gather of one chunk's
    columns (:class:`bonevat.stages.intervals.IntervalStore`), rows (B · 3 · 4) of float64, copied
    a run of consecutive columns at a time; numpy's fancy indexing where the kernels are off."""
    if not use_kernels(src.shape[0] * len(cols)):
        out[:, where] = src[:, cols]
        return
    cols, where = np.asarray(cols, dtype=np.int64), np.asarray(where, dtype=np.int64)
    starts = np.flatnonzero((np.diff(cols) != 1) | (np.diff(where) != 1)) + 1
    firsts = np.concatenate([[0], starts])
    lengths = np.diff(np.append(firsts, len(cols)))
    _gather_columns(src, cols[firsts], where[firsts], lengths, out)
