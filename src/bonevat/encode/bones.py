"""Bone deltas into texels, per mode of :data:`~bonevat.encode.layout.TEXEL_LAYOUTS`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonevat.anim.transforms import continuous_signs, matrix_to_quat


@dataclass(frozen=True)
class FitReport:
    """How far each delta is from what the mode can hold.

    residual : (F, B) float64, max abs element of A - s·R relative to s (0 for an exact fit)
    mirrored : (F, B) bool, det(A) < 0 (a reflection, which no rotation holds)
    """

    residual: np.ndarray
    mirrored: np.ndarray


def split_uniform_scale(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, FitReport]:
    """Closest s·R to each linear part a : (..., 3, 3) → s (...,), R (..., 3, 3), fit report.

    R is the rotation of the polar decomposition (the nearest rotation in the Frobenius norm);
    s is the mean of the singular values, so volume is near-preserved for mild non-uniform scale.
    """
    u, sv, vt = np.linalg.svd(a)
    d = np.sign(np.linalg.det(u @ vt))
    u[..., :, 2] *= d[..., None]
    sv[..., 2] *= d
    r = u @ vt
    s = np.abs(sv).mean(axis=-1)
    fit = np.abs(a - s[..., None, None] * r).max(axis=(-2, -1)) / np.maximum(s, 1e-30)
    return s, r, FitReport(fit, d < 0)


def encode_lbs(deltas: np.ndarray, pivots: np.ndarray) -> tuple[np.ndarray, FitReport]:
    """deltas : (F, B, 4, 4) float64 of one clip, pivots : (B, 3) → texels (F, B, 2, 4), fit.

    texel 0 = (D(p) − p, s): how far the bone's pivot has moved, small for in-place motion, so
    float16 holds it finely; texel 1 = unit quaternion xyzw, signs continuous along frames.
    """
    a = deltas[..., :3, :3]
    s, r, fit = split_uniform_scale(a)
    q = continuous_signs(matrix_to_quat(r), axis=0)
    moved = np.einsum("fbij,bj->fbi", a, pivots) + deltas[..., :3, 3] - pivots
    texels = np.empty((*deltas.shape[:2], 2, 4))
    texels[..., 0, :3] = moved
    texels[..., 0, 3] = s
    texels[..., 1, :] = q
    return texels, fit


ENCODERS = {"lbs": encode_lbs}
