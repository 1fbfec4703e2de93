"""UNORM weights rounded for positions: per vertex, the rounding whose skin lies nearest the exact one.

Largest-remainder rounding (:func:`bonevat.encode.skin.quantize_weights`) picks each vertex's counts
from its weights alone. The position a rounding moves a vertex by depends on the poses as well:
with exact weights w and decoded weights w + s (s summing to zero: the decoder's w3 = 1 − Σ), the
skin moves by

    e(t) = Σ_j s_j · D_j(t) · x

(linear blend skinning is linear in the weights; D_j(t) the delta of influence j). The candidates
are every choice of rounding w2 and w3 down or up on the 8-bit grid and w0 to any count of its own
grid within one 8-bit step of the exact w0, w1 taking the rest, kept when w1 lies within one 8-bit
step of its exact value too (every decoded weight does, as with largest remainder), w1 ≥ 0 and the
decoded weights non-increasing (strongest first, what the influence LOD keeps). w0's grid is the
8-bit one, or with ``steps`` > 1 (the compact7 layout's two low bits of w0, steps = 4) a grid of
1 / (255 · steps): the low bits move e / 1020 from w1 to w0, so w0 + w1 stays on the 8-bit grid and
a two-influence vertex's one free weight gets the finer grid. The largest-remainder rounding is one
of the candidates and wins ties, so no vertex's worst error over the poses grows.
"""

from __future__ import annotations

import numpy as np

from bonevat.accuracy import VERTEX_FRAME_BUDGET, frames_per_chunk
from bonevat.encode.skin import WEIGHT_DTYPES, quantize_weights
from bonevat.jit import use_kernels

#: Vertex-frames the chooser measures at once: a quarter of the accuracy pass's budget, as fast
#: (28,000 vertices × 66 poses × 7 candidates: 0.91 against 0.97 s of CPU, its chunks in cache)
#: at a quarter of the memory (36 against 125 MiB at its peak).
CHOOSER_BUDGET = VERTEX_FRAME_BUDGET // 4

#: Every down (0) / up (1) choice for w2 and w3.
_CHOICES = np.array([[(c >> k) & 1 for k in range(2)] for c in range(4)], dtype=np.int64)


#: Vertices whose candidates :func:`candidate_roundings` forms at once: each vertex's are its own,
#: and the temporaries of a block (about 4 KiB a vertex with compact7's 33 candidates) stay a few
#: tens of MiB where the whole of a 34,158-vertex mesh's took 146 MiB beside the result's 36.
CANDIDATE_BLOCK = 4096

#: How :func:`candidate_roundings` stores the counts: they lie within ±3·steps·(2**bits − 1) (w1
#: takes the rest of the others' rounding, at most 3,060 below zero with compact7's steps of 4), and
#: int16 holds them exactly in a quarter of int64's memory (9 against 36 MiB for 34,158 vertices).
COUNT_DTYPE = np.int16


def candidate_roundings(weights: np.ndarray, bits: int = 8, steps: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """:func:`block_candidates` of ``weights`` a block of :data:`CANDIDATE_BLOCK` vertices at a time,
    the counts stored as :data:`COUNT_DTYPE` (the same integers)."""
    if len(weights) <= CANDIDATE_BLOCK:
        counts, valid = block_candidates(weights, bits, steps)
        return counts.astype(COUNT_DTYPE), valid
    first, ok = block_candidates(weights[:CANDIDATE_BLOCK], bits, steps)
    counts = np.empty((len(weights), *first.shape[1:]), COUNT_DTYPE)
    valid = np.empty((len(weights), *ok.shape[1:]), ok.dtype)
    counts[:CANDIDATE_BLOCK], valid[:CANDIDATE_BLOCK] = first, ok
    for v0 in range(CANDIDATE_BLOCK, len(weights), CANDIDATE_BLOCK):
        sl = slice(v0, v0 + CANDIDATE_BLOCK)
        counts[sl], valid[sl] = block_candidates(weights[sl], bits, steps)
    return counts, valid


def block_candidates(weights: np.ndarray, bits: int = 8, steps: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(V, 4) strongest-first weights summing to 1 → counts (V, C, 4) int64 and valid (V, C) bool.

    Counts are in units of 1 / T, T = steps · (2**bits − 1): the 8-bit grid's counts are multiples
    of ``steps``. Candidate 0 is the largest-remainder rounding (always valid); candidates
    1 + 4·j + c give w0 the count n − steps + 1 + j (j < 2·steps, n = floor(T·w0)), w2 and w3 the
    down / up choice c (bit 0 for w2, bit 1 for w3) and w1 the rest; valid when every decoded weight
    is within one 8-bit step of its exact value (|q − T·w| < steps), w1 ≥ 0, a weight that is 0
    stays 0 (its slot repeats the first bone: weight there would only move back to that bone), the
    four counts are non-increasing and the candidate differs from candidate 0. An exact w2 or w3
    (floor = ceil) is rounded down only, so each rounding counts once.
    """
    top = 2**bits - 1
    big = steps * top
    scaled = weights * big
    n = np.floor(scaled[:, 0]).astype(np.int64)
    q0 = n[:, None] + np.arange(1 - steps, steps + 1)[None]  # (V, 2·steps)
    lo = steps * np.floor(weights[:, 2:] * top).astype(np.int64)  # (V, 2): w2, w3 on the 8-bit grid
    hi = steps * np.ceil(weights[:, 2:] * top).astype(np.int64)
    q23 = np.where(_CHOICES[None].astype(bool), hi[:, None], lo[:, None])  # (V, 4, 2)
    v, j = len(weights), q0.shape[1]
    rounded = np.empty((v, j, 4, 4), np.int64)
    rounded[..., 0] = q0[:, :, None]
    rounded[..., 2:] = q23[:, None]
    rounded[..., 1] = big - rounded[..., 0] - rounded[..., 2] - rounded[..., 3]
    rounded = rounded.reshape(v, 4 * j, 4)
    lr = steps * quantize_weights(weights, bits).astype(np.int64)
    counts = np.concatenate([lr[:, None], rounded], axis=1)
    valid = (counts[..., 1] >= 0) & np.all(np.diff(counts, axis=2) <= 0, axis=2)
    valid &= np.all(np.abs(counts - scaled[:, None]) < steps, axis=2)  # every weight within a step
    valid &= np.all((weights[:, None] > 0) | (counts == 0), axis=2)  # an unused slot stays unused
    valid[:, 1:] &= ~np.all(rounded == lr[:, None], axis=2)
    exact = np.tile(_CHOICES[None].astype(bool) & (lo == hi)[:, None], (1, j, 1))  # (V, 4·j, 2)
    valid[:, 1:] &= ~np.any(exact, axis=2)
    valid[:, 0] = True
    return counts, valid


def rounding_errors(
    positions: np.ndarray,
    bones: np.ndarray,
    weights: np.ndarray,
    counts: np.ndarray,
    deltas: np.ndarray,
    bits: int = 8,
    budget: int = CHOOSER_BUDGET,
    steps: int = 1,
) -> np.ndarray:
    """Each candidate's worst distance over the frames from the exact-weight skin, (V, C) float64.

    positions : (V, 3); bones : (V, 4); weights : (V, 4) exact; counts : (V, C, 4) decoded counts in
    units of 1 / (steps · (2**bits − 1)) (:func:`candidate_roundings`); deltas : (F, B, 4, 4). Every
    candidate's offsets s = q / T − w sum to zero, so its error is Σ_{k<3} s_k (D_k − D_3) x: the
    three differences of the influences' points are shared by all candidates. Frames are taken a
    chunk at a time: each chunk's temporaries are the influences' gathered deltas and points and the
    candidates' errors, about 550 + 32·C bytes per vertex-frame: ``budget`` vertex-frames
    (:func:`bonevat.accuracy.frames_per_chunk`) of six candidates' 750 bytes, fewer with more.
    """
    v, c = counts.shape[:2]
    s = np.ascontiguousarray((counts / float(steps * (2**bits - 1)) - weights[:, None, :])[..., :3])
    worst = np.zeros((v, c))
    chunk = frames_per_chunk(v, budget * 750 // (550 + 32 * c))
    x = np.concatenate([positions, np.ones((v, 1))], axis=1)
    rows = np.ascontiguousarray(deltas[:, :, :3, :])  # (F, B, 3, 4): the gather reads whole rows
    for f0 in range(0, len(deltas), chunk):
        m = rows[f0 : f0 + chunk][:, bones]  # (Fc, V, 4, 3, 4)
        fc = len(m)
        pts = np.einsum("fvkij,vj->vkif", m, x, optimize=True)  # each influence's D_k · x, (V, 4, 3, Fc)
        diff = (pts[:, :3] - pts[:, 3:]).reshape(v, 3, 3 * fc)
        err = np.matmul(s, diff).reshape(v, c, 3, fc)  # per vertex (C, 3) @ (3, 3 · Fc): one BLAS batch
        np.multiply(err, err, out=err)
        worst = np.maximum(worst, (err[:, :, 0] + err[:, :, 1] + err[:, :, 2]).max(axis=2))
    return np.sqrt(worst)


def stored_counts(counts: np.ndarray, bits: int = 8, steps: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(V, 4) counts in units of 1 / (steps · (2**bits − 1)) (w0 on its own grid, w0 + w1, w2, w3 on
    the 8-bit one) → the stored (V, 4) UNORM counts (q3 = 2**bits − 1 − Σ) and w0's low bits
    e = q0 mod steps, (V,) uint8: w0 = (steps·r + e) / T and w1 = (steps·g − e) / T decode them."""
    counts = np.asarray(counts, np.int64)
    low = counts[:, 0] % steps
    out = np.empty(counts.shape, np.int64)
    out[:, 0] = counts[:, 0] // steps
    out[:, 1] = (counts[:, 1] + low) // steps
    out[:, 2:] = counts[:, 2:] // steps
    return out.astype(WEIGHT_DTYPES[bits]), low.astype(np.uint8)


#: Past SCREEN_AFTER poses the candidates are first measured on SCREEN_POSES of them, evenly spread,
#: and only each vertex's FINALISTS best there (largest remainder's always among them) on every pose:
#: a long clip on a dense mesh otherwise spends most of its bake here (33 candidates of compact7's
#: finer w0 × every frame: 22 of a 27 s bake for 34,158 vertices × 1,047 frames).
SCREEN_POSES = 64
FINALISTS = 4
#: Screening pays once the poses are several times those it measures (at 66 poses it doubled the
#: chooser's time: 64 screened + 66 measured).
SCREEN_AFTER = 4 * SCREEN_POSES

#: Whether the compiled chooser measures every group of vertices (by their count of candidates) in
#: one pass over the poses (:func:`bonevat.kernels.skin.rounding_errors_of_groups`: each chunk of
#: poses is made frames-last once, not once per group); False measures each group apart. The same
#: roundings (tests/test_bake_shortcuts.py).
SHARED_POSES = True


class ClipFrames:
    """Every clip's sampled deltas, (F_c, B, 4, 4) each, read as one (ΣF_c, B, 4, 4) run of poses
    without being copied into one array (a library's takes hundreds of MiB): what the chooser
    measures over. ``len``, an index array (a copy of those frames) and ``np.asarray`` (the
    concatenation, for the numpy path) read it as that array; :attr:`clips` are the parts."""

    def __init__(self, clips):
        self.clips = tuple(clips)
        self.starts = np.cumsum([0, *(len(c) for c in self.clips)])

    def __len__(self) -> int:
        return int(self.starts[-1])

    def __getitem__(self, frames) -> np.ndarray:
        frames = np.asarray(frames, np.int64)
        which = np.searchsorted(self.starts, frames, side="right") - 1
        return np.stack([self.clips[c][f - self.starts[c]] for c, f in zip(which, frames, strict=True)])

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        out = np.concatenate(self.clips)
        return out if dtype is None else out.astype(dtype, copy=False)


def choose_roundings(
    positions: np.ndarray,
    bones: np.ndarray,
    weights: np.ndarray,
    deltas: np.ndarray,
    bits: int = 8,
    budget: int = CHOOSER_BUDGET,
    steps: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """Per vertex, the valid candidate rounding (:func:`candidate_roundings`) with the smallest worst
    error over ``deltas``' frames, the largest-remainder rounding on ties: (V, 4) stored counts in the
    weights' UNORM dtype and (V,) w0's low bits (:func:`stored_counts`; zero with ``steps`` 1).
    deltas : (F, B, 4, 4) the poses the bake samples; steps : w0's grid steps per 8-bit step.

    With more than SCREEN_AFTER poses the choice is among each vertex's FINALISTS candidates best on
    SCREEN_POSES of them, evenly spread, measured again on every pose: the largest-remainder rounding
    is always a finalist, so no vertex's worst error over the poses grows; a candidate better on every
    pose but not on the screened ones can be missed."""
    counts, valid = candidate_roundings(weights, bits, steps)
    out = counts[:, 0].copy()
    compiled = use_kernels(len(weights) * len(deltas))
    clips = deltas.clips if isinstance(deltas, ClipFrames) else [deltas]
    if not compiled:
        deltas = np.asarray(deltas)

    def measure(groups: list, poses: np.ndarray) -> list[np.ndarray]:
        """Each group's (G, n) errors over ``poses`` for its (G, n, 4) candidates."""
        items = [(positions[g], bones[g], weights[g], cand) for g, cand in groups]
        if compiled and SHARED_POSES:  # every group in one pass over the poses
            from bonevat.kernels.skin import rounding_errors_of_groups

            parts = clips if poses is deltas else [poses]  # the clips themselves, not their concatenation
            return rounding_errors_of_groups(items, parts, bits, steps, CANDIDATE_BLOCK)
        if compiled:  # each group apart, a block of vertices at a time
            from bonevat.kernels.skin import rounding_errors as kernel

            poses = np.asarray(poses)

            def apart(p, b, w, c):
                cut = [slice(v0, v0 + CANDIDATE_BLOCK) for v0 in range(0, len(p), CANDIDATE_BLOCK)]
                return np.concatenate([kernel(p[sl], b[sl], w[sl], c[sl], poses, bits, steps) for sl in cut])

            return [apart(*item) for item in items]
        return [rounding_errors(p, b, w, c, poses, bits, budget, steps) for p, b, w, c in items]

    sel = np.flatnonzero(valid[:, 1:].any(axis=1))  # the others have largest remainder's alone
    if len(deltas) and len(sel):
        # only the valid candidates are measured, vertices grouped by how many they have, each
        # vertex's in their order (candidate 0 first, so the first minimum is still largest
        # remainder's on ties)
        ok = valid[sel]
        order = np.argsort(~ok, axis=1, kind="stable")
        many = ok.sum(axis=1)
        groups = []
        for n in np.unique(many):
            g = sel[many == n]
            groups.append((g, np.take_along_axis(counts[g], order[many == n, :n, None], axis=1)))  # (G, n, 4)
        screened = [i for i, (_, cand) in enumerate(groups) if cand.shape[1] > FINALISTS]
        if len(deltas) > SCREEN_AFTER and screened:
            screen = deltas[np.unique(np.linspace(0, len(deltas) - 1, SCREEN_POSES).round().astype(np.int64))]
            for i, err in zip(screened, measure([groups[i] for i in screened], screen), strict=True):
                g, cand = groups[i]
                # candidate 0 and the best others, kept in their order (ties still go to the first)
                rank = np.argsort(err[:, 1:], axis=1, kind="stable")[:, : FINALISTS - 1] + 1
                keep = np.sort(np.concatenate([np.zeros((len(g), 1), np.int64), rank], axis=1), axis=1)
                groups[i] = (g, np.take_along_axis(cand, keep[:, :, None], axis=1))
        for (g, cand), err in zip(groups, measure(groups, deltas), strict=True):
            best = np.argmin(err, axis=1)  # the first minimum: candidate 0 unless one is strictly better
            out[g] = np.take_along_axis(cand, best[:, None, None], axis=1)[:, 0]
    return stored_counts(out, bits, steps)
