"""Skin weights and bone indices into vertex attributes (COLOR_0, TEXCOORD_1[, TEXCOORD_2])."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonevat.encode.layout import InfluenceLayout
from bonevat.errors import BakeWarning
from bonevat.tolerances import Tolerances

INFLUENCES = 4


@dataclass(frozen=True)
class InfluenceStats:
    """What keeping the strongest four influences cost.

    histogram : (N + 1,) vertex counts by number of non-zero influences (index = count)
    lost : (V,) float64 weight dropped per vertex (before renormalising)
    unnormalised : (V,) float64 |Σw - 1| of the source weights
    """

    histogram: np.ndarray
    lost: np.ndarray
    unnormalised: np.ndarray


def merge_duplicates(bones: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sum the weights of a bone listed twice for one vertex; the repeats get weight 0."""
    bones = bones.copy()
    weights = weights.copy()
    n = bones.shape[1]
    for a in range(n):
        for b in range(a + 1, n):
            same = (bones[:, a] == bones[:, b]) & (weights[:, b] > 0)
            weights[same, a] += weights[same, b]
            weights[same, b] = 0.0
    return bones, weights


def strongest_influences(
    bones: np.ndarray, weights: np.ndarray
) -> tuple[np.ndarray, np.ndarray, InfluenceStats]:
    """Keep the 4 largest weights per vertex, strongest first, renormalised to sum 1.

    bones : (V, N) int64; weights : (V, N) float64, non-negative, not all zero per vertex
    → bones (V, 4) int64, weights (V, 4) float64, stats. Unused slots repeat the first bone with
    weight 0, so they fetch texels the vertex fetches anyway.
    """
    bones, weights = merge_duplicates(bones, np.maximum(weights, 0.0))
    total = weights.sum(axis=1)
    histogram = np.bincount((weights > 0).sum(axis=1), minlength=bones.shape[1] + 1)
    order = np.argsort(-weights, axis=1, kind="stable")
    pad = max(0, INFLUENCES - bones.shape[1])
    b = np.take_along_axis(bones, order, axis=1)
    w = np.take_along_axis(weights, order, axis=1)
    if pad:
        b = np.concatenate([b, np.repeat(b[:, :1], pad, axis=1)], axis=1)
        w = np.concatenate([w, np.zeros((len(w), pad))], axis=1)
    lost = w[:, INFLUENCES:].sum(axis=1) / total
    b, w = b[:, :INFLUENCES], w[:, :INFLUENCES]
    w = w / w.sum(axis=1, keepdims=True)
    b = np.where(w > 0, b, b[:, :1])
    return b, w, InfluenceStats(histogram, lost, np.abs(total - 1.0))


#: Vertex-colour channel types for the weights: UNORM8 (every engine) or UNORM16 (where supported).
WEIGHT_DTYPES = {8: np.uint8, 16: np.uint16}


def quantize_weights(weights: np.ndarray, bits: int = 8) -> np.ndarray:
    """(V, 4) weights summing to 1 → (V, 4) UNORM counts summing to exactly 2**bits − 1.

    Largest-remainder rounding: floor every weight·(2**bits − 1), then give the missing units to the
    largest remainders. Each stored weight is within one step of the exact value, the stored three
    never sum above the maximum, and no other integer split has a smaller largest error.
    """
    top = float(2**bits - 1)
    scaled = weights * top
    base = np.floor(scaled)
    missing = (top - base.sum(axis=1)).astype(np.int64)
    rank = np.argsort(np.argsort(-(scaled - base), axis=1, kind="stable"), axis=1)
    base += rank < missing[:, None]
    return base.astype(WEIGHT_DTYPES[bits])


def pack_bone_indices(bones: np.ndarray, layout: InfluenceLayout) -> dict[str, np.ndarray]:
    """(V, 4) bone indices → {"alpha": (V,) uint8, "TEXCOORD_1": (V, 2) float32, ...}.

    Every float written is an integer ≤ 2047, which float16 (the usual UV format) holds exactly.
    """
    b = bones.astype(np.int64)
    if b.size and (b.min() < 0 or b.max() >= layout.max_bones):
        raise ValueError(f"bone index outside 0..{layout.max_bones - 1} for layout {layout.name}")
    if layout.name == "compact7":
        return {
            "alpha": b[:, 0].astype(np.uint8),
            "TEXCOORD_1": np.stack(
                [b[:, 1] + 128 * (b[:, 3] >> 4), b[:, 2] + 128 * (b[:, 3] & 15)], axis=1
            ).astype(np.float32),
        }
    if layout.name == "wide11":
        return {
            "alpha": np.full(len(b), 255, np.uint8),
            "TEXCOORD_1": b[:, :2].astype(np.float32),
            "TEXCOORD_2": b[:, 2:].astype(np.float32),
        }
    raise ValueError(f"unknown influence layout {layout.name}")


def encode_skin(
    bones: np.ndarray, weights: np.ndarray, layout: InfluenceLayout, bits: int = 8, counts=None, low=None
) -> dict[str, np.ndarray]:
    """(V, 4) strongest-first influences → the vertex attributes that carry them.

    COLOR_0 : (V, 4) uint8 (or uint16 with ``bits=16``), normalized on the GPU; TEXCOORD_1 (and
    TEXCOORD_2) : (V, 2) float32. With 16 bits the alpha index is stored as i0 · 257, which a GPU
    reads as i0 · 257 / 65535 = i0 / 255: shaders decode both widths with the same code. counts :
    (V, 4) UNORM counts already chosen for the weights (:mod:`bonevat.encode.optweights`), or None
    for largest-remainder rounding. low : (V,) w0's low bits e < 2**layout.w0_low_bits, or None
    for zero: they move e / 1020 from w1 to w0 (w0 = r + e / 1020, w1 = g − e / 1020, so the stored
    three still sum to r + g + b ≤ 1 and w3 = 1 − Σ keeps its 8-bit value); compact7 stores e & 1 in
    bit 7 of the alpha byte and e >> 1 in bit 10 of TEXCOORD_1.x, which its indices leave unused
    (i0 ≤ 127; i1 + 128 · (i3 >> 4) ≤ 1023, and a half float holds integers to 2048).
    """
    q = quantize_weights(weights, bits) if counts is None else counts
    packed = pack_bone_indices(bones, layout)
    alpha = packed.pop("alpha").astype(np.uint32)
    if low is not None and np.any(low):
        e = np.asarray(low, np.int64)
        if bits != 8 or layout.w0_low_bits != 2 or e.min() < 0 or e.max() > 3:
            raise ValueError(f"w0's low bits need 8-bit weights in a layout that has two ({layout.name})")
        alpha = alpha | ((e & 1) << 7).astype(np.uint32)
        packed["TEXCOORD_1"][:, 0] += np.float32(1024.0) * (e >> 1)
        if np.any((e > 0) & (q[:, 1] == 0)):
            raise ValueError("w0's low bits move weight from w1, which is 0")
    alpha = alpha * (257 if bits == 16 else 1)
    color = np.concatenate([q[:, :3], alpha.astype(q.dtype)[:, None]], axis=1)
    return {"COLOR_0": color, **packed}


def merge_stats(parts: list[tuple[InfluenceStats, bool]]) -> InfluenceStats:
    """One InfluenceStats for many primitives; ``(stats, rigid)`` pairs, rigid parts count only
    in the histogram (their single influence is by construction, not from the source)."""
    width = max((len(st.histogram) for st, _ in parts), default=1)
    hist = np.zeros(width, dtype=np.int64)
    for st, _ in parts:
        hist[: len(st.histogram)] += st.histogram
    skinned = [st for st, rigid in parts if not rigid]
    lost = np.concatenate([st.lost for st in skinned]) if skinned else np.zeros(0)
    off = np.concatenate([st.unnormalised for st in skinned]) if skinned else np.zeros(0)
    return InfluenceStats(hist, lost, off)


def influence_warnings(stats: InfluenceStats, tol: Tolerances) -> list[BakeWarning]:
    out = []
    dropped = stats.lost > 0
    if dropped.any():
        out.append(
            BakeWarning(
                "dropped-influences",
                f"{int(dropped.sum())} vertices have more than 4 influences; keeping the strongest 4 "
                f"dropped up to {stats.lost.max():.3g} of a vertex's weight (mean "
                f"{stats.lost[dropped].mean():.3g} where dropped)",
                float(stats.lost.max()),
            )
        )
    off = stats.unnormalised > tol.weight_sum
    if off.any():
        out.append(
            BakeWarning(
                "unnormalised-weights",
                f"{int(off.sum())} vertices have weights that do not sum to 1 (up to "
                f"{stats.unnormalised.max():.3g} off); renormalised",
                float(stats.unnormalised.max()),
            )
        )
    return out
