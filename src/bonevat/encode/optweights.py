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
    deltas : (F, B, 4, 4). Frames are taken a chunk at a time: each chunk's temporaries are the
    influences' gathered deltas and transformed points and the candidates' errors, about 600 bytes
    per vertex-frame (``budget`` vertex-frames, :func:`bonevat.accuracy.frames_per_chunk`).
    """
    v, c = counts.shape[:2]
    step = counts / float(2**bits - 1) - weights[:, None, :]  # (V, C, 4), each row sums to 0
    worst = np.zeros((v, c))
    chunk = frames_per_chunk(v, budget)
    x = np.concatenate([positions, np.ones((v, 1))], axis=1)[None, :, None, :, None]
    for f0 in range(0, len(deltas), chunk):
        m = deltas[f0 : f0 + chunk, :, :3, :][:, bones]  # (Fc, V, 4, 3, 4)
        pts = np.matmul(m, x)[..., 0]  # (Fc, V, 4, 3): each influence's D_j · x
        err = np.matmul(step[None], pts)  # (Fc, V, C, 3)
        worst = np.maximum(worst, np.sqrt(np.einsum("fvci,fvci->fvc", err, err).max(axis=0)))
    return worst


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
    err = rounding_errors(positions[sel], bones[sel], weights[sel], counts[sel], deltas, bits, budget)
    err[~valid[sel]] = np.inf
    best = np.argmin(err, axis=1)  # the first minimum: candidate 0 unless another is strictly better
    out[sel] = np.take_along_axis(counts[sel], best[:, None, None], axis=1)[:, 0]
    return out.astype(WEIGHT_DTYPES[bits])
