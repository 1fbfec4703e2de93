"""Bone deltas into texels, per mode of :data:`~bonevat.encode.layout.TEXEL_LAYOUTS`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonevat.anim.transforms import continuous_signs, inverse_transpose, matrix_to_quat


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


def encode_matrix(deltas: np.ndarray, pivots: np.ndarray) -> tuple[np.ndarray, FitReport]:
    """deltas : (F, B, 4, 4), pivots : (B, 3) → texels (F, B, 3, 4): rows of [A | D(p) − p].

    Holds any affine delta exactly; the shader computes A (v − p) + p + (D(p) − p).
    """
    a = deltas[..., :3, :3]
    moved = np.einsum("fbij,bj->fbi", a, pivots) + deltas[..., :3, 3] - pivots
    texels = np.concatenate([a, moved[..., None]], axis=-1)  # (F, B, 3, 4)
    exact = np.zeros(deltas.shape[:2])
    return texels, FitReport(exact, np.zeros(deltas.shape[:2], dtype=bool))


def dual_quaternions(deltas: np.ndarray) -> tuple[np.ndarray, np.ndarray, FitReport]:
    """Rigid part of each delta as a unit dual quaternion: real (..., 4), dual (..., 4), fit.

    dual = ½ (t, 0) ⊗ real. Scale is not held: the fit report states A − R relative to 1.
    """
    a = deltas[..., :3, :3]
    _, r, fit = split_uniform_scale(a)
    real = matrix_to_quat(r)
    t = deltas[..., :3, 3]
    x, y, z, w = np.moveaxis(real, -1, 0)
    tx, ty, tz = np.moveaxis(t, -1, 0)
    dual = 0.5 * np.stack(
        [
            tx * w + ty * z - tz * y,
            -tx * z + ty * w + tz * x,
            tx * y - ty * x + tz * w,
            -tx * x - ty * y - tz * z,
        ],
        axis=-1,
    )
    rigid = np.abs(a - r).max(axis=(-2, -1))
    return real, dual, FitReport(np.maximum(rigid, fit.residual), fit.mirrored)


def encode_dqs(deltas: np.ndarray, pivots: np.ndarray) -> tuple[np.ndarray, FitReport]:
    """deltas : (F, B, 4, 4) → texels (F, B, 2, 4): real and dual quaternion, about the origin.

    Both parts flip together so the real part's sign is continuous along each bone's frames.
    (Dual quaternions of different bones blend about one common origin, so no per-bone pivot.)
    """
    real, dual, fit = dual_quaternions(deltas)
    flipped = continuous_signs(real, axis=0)
    sign = np.sign(np.sum(flipped * real, axis=-1, keepdims=True))
    texels = np.stack([flipped, dual * sign], axis=-2)
    return texels, fit


def encode_vertex(
    deltas: np.ndarray, positions: np.ndarray, normals: np.ndarray, bones: np.ndarray, weights: np.ndarray
) -> tuple[np.ndarray, FitReport]:
    """The classic vertex VAT of one clip: every vertex skinned by the rig (all its influences,
    weights as given) at every frame → texels (F, V, 2, 4): (position, 1), (unit normal, 0).

    Normals blend each influence's normal transform (inverse transpose), as the rig that verify
    measures against and the bone modes' shaders do; the inverse transpose of the blended matrix
    would differ by tens of degrees where two bones bend far apart (a 50/50 elbow)."""
    m = np.sum(weights[:, :, None, None] * deltas[:, bones, :3, :], axis=-3)  # (F, V, 3, 4)
    pos = np.einsum("fvij,vj->fvi", m[..., :3], positions) + m[..., 3]
    cof = inverse_transpose(deltas[..., :3, :3])  # (F, B, 3, 3)
    nrm = sum(
        weights[:, i, None] * np.einsum("fvij,vj->fvi", cof[:, bones[:, i]], normals)
        for i in range(bones.shape[1])
    )
    nrm /= np.maximum(np.linalg.norm(nrm, axis=-1, keepdims=True), 1e-30)
    texels = np.zeros((*pos.shape[:2], 2, 4))
    texels[..., 0, :3], texels[..., 0, 3] = pos, 1.0
    texels[..., 1, :3] = nrm
    exact = np.zeros(deltas.shape[:2])
    return texels, FitReport(exact, exact.astype(bool))


ENCODERS = {"lbs": encode_lbs, "matrix": encode_matrix, "dqs": encode_dqs}
