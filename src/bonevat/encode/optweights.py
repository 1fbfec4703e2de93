"""UNORM weights rounded for positions: per vertex, the rounding whose skin lies nearest the exact one.

Largest-remainder rounding (:func:`bonevat.encode.skin.quantize_weights`) picks each vertex's counts
from its weights alone. The position a rounding moves a vertex by depends on the poses as well:
with exact weights w and stored counts q (q3 = 2**bits − 1 − q0 − q1 − q2, the decoder's
w3 = 1 − Σ), the skin moves by

    e(t) = Σ_j (q_j / (2**bits − 1) − w_j) · D_j(t) · x

(linear blend skinning is linear in the weights; D_j(t) the delta of influence j). The candidates
are every choice of rounding each of the three stored weights down or up that keeps q3 ≥ 0 and
within one step of the exact w3 (as largest remainder does: every decoded weight within one step)
and the counts non-increasing (strongest first, what the influence LOD keeps); the largest-remainder
rounding is one of them and wins ties, so no vertex's worst error over the poses grows.
"""

from __future__ import annotations

import numpy as np

from bonevat.accuracy import VERTEX_FRAME_BUDGET, frames_per_chunk
from bonevat.encode.skin import WEIGHT_DTYPES, quantize_weights

#: Every down (0) / up (1) choice for the three stored weights.
_CHOICES = np.array([[(c >> k) & 1 for k in range(3)] for c in range(8)], dtype=np.int64)


def candidate_roundings(weights: np.ndarray, bits: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """(V, 4) strongest-first weights summing to 1 → counts (V, 9, 4) int64 and valid (V, 9) bool.

    Candidate 0 is the largest-remainder rounding (always valid); candidates 1..8 round w0, w1, w2
    down or up (bit k of the index − 1 for weight k), valid when q3 = top − Σ ≥ 0 is within one step
    of the exact w3 as well (so every decoded weight is), the four counts are non-increasing and the
    candidate differs from candidate 0; an exact weight (floor = ceil) is
    rounded down only, so each rounding counts once.
    """
    top = 2**bits - 1
    scaled = weights[:, :3] * top
    lo, hi = np.floor(scaled), np.ceil(scaled)
    q3 = np.where(_CHOICES[None].astype(bool), hi[:, None], lo[:, None]).astype(np.int64)  # (V, 8, 3)
    rounded = np.concatenate([q3, top - q3.sum(axis=2, keepdims=True)], axis=2)
    lr = quantize_weights(weights, bits).astype(np.int64)
    counts = np.concatenate([lr[:, None], rounded], axis=1)
    valid = (counts[..., 3] >= 0) & np.all(np.diff(counts, axis=2) <= 0, axis=2)
    valid &= np.abs(counts[..., 3] - top * weights[:, None, 3]) < 1.0  # w3 = 1 − Σ within a step too
    valid[:, 1:] &= ~np.all(rounded == lr[:, None], axis=2)
    valid[:, 1:] &= ~np.any(_CHOICES[None].astype(bool) & (lo == hi)[:, None], axis=2)  # ceil = floor
    valid[:, 0] = True
    return counts, valid


def rounding_errors(
    positions: np.ndarray,
    bones: np.ndarray,
    weights: np.ndarray,
    counts: np.ndarray,
    deltas: np.ndarray,
    bits: int = 8,
    budget: int = VERTEX_FRAME_BUDGET,
) -> np.ndarray:
    """Each candidate's worst distance over the frames from the exact-weight skin, (V, C) float64.

    positions : (V, 3); bones : (V, 4); weights : (V, 4) exact; counts : (V, C, 4) stored counts;
    deltas : (F, B, 4, 4). Every candidate's offsets s = q / (2**bits − 1) − w sum to zero, so its
    error is Σ_{k<3} s_k (D_k − D_3) x: the three differences of the influences' points are shared by
    all candidates. Frames are taken a chunk at a time: each chunk's temporaries are the influences'
    gathered deltas and points and the candidates' errors, about 750 bytes per vertex-frame for the
    at most six valid candidates a vertex has (``budget`` vertex-frames,
    :func:`bonevat.accuracy.frames_per_chunk`).
    """
    v, c = counts.shape[:2]
    s = (counts / float(2**bits - 1) - weights[:, None, :])[..., :3]  # (V, C, 3)
    worst = np.zeros((v, c))
    chunk = frames_per_chunk(v, budget)
    x = np.concatenate([positions, np.ones((v, 1))], axis=1)
    rows = np.ascontiguousarray(deltas[:, :, :3, :])  # (F, B, 3, 4): the gather reads whole rows
    for f0 in range(0, len(deltas), chunk):
        m = rows[f0 : f0 + chunk][:, bones]  # (Fc, V, 4, 3, 4)
        pts = np.einsum("fvkij,vj->fvki", m, x, optimize=True)  # each influence's D_k · x
        diff = pts[:, :, :3] - pts[:, :, 3:]  # (Fc, V, 3, 3)
        err = np.einsum("vck,fvki->fvci", s, diff)  # (Fc, V, C, 3)
        worst = np.maximum(worst, np.einsum("fvci,fvci->fvc", err, err).max(axis=0))
    return np.sqrt(worst)


def choose_roundings(
    positions: np.ndarray,
    bones: np.ndarray,
    weights: np.ndarray,
    deltas: np.ndarray,
    bits: int = 8,
    budget: int = VERTEX_FRAME_BUDGET,
) -> np.ndarray:
    """(V, 4) counts in the weights' UNORM dtype: per vertex, the valid candidate rounding
    (:func:`candidate_roundings`) with the smallest worst error over ``deltas``' frames; the
    largest-remainder rounding on ties. deltas : (F, B, 4, 4) the poses the bake samples."""
    counts, valid = candidate_roundings(weights, bits)
    out = counts[:, 0].copy()
    sel = np.flatnonzero(valid[:, 1:].any(axis=1))  # the others have largest remainder's alone
    if not len(deltas) or not len(sel):
        return out.astype(WEIGHT_DTYPES[bits])
    # only the valid candidates are measured, vertices grouped by how many they have, each vertex's
    # in their order (candidate 0 first, so the first minimum is still largest remainder's on ties)
    ok = valid[sel]
    order = np.argsort(~ok, axis=1, kind="stable")
    many = ok.sum(axis=1)
    for n in np.unique(many):
        g = sel[many == n]
        cand = np.take_along_axis(counts[g], order[many == n, :n, None], axis=1)  # (G, n, 4)
        err = rounding_errors(positions[g], bones[g], weights[g], cand, deltas, bits, budget)
        best = np.argmin(err, axis=1)  # the first minimum: candidate 0 unless another is strictly better
        out[g] = np.take_along_axis(cand, best[:, None, None], axis=1)[:, 0]
    return out.astype(WEIGHT_DTYPES[bits])
