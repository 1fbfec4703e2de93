"""Bone deltas into texels, per mode of :data:`~bonevat.encode.layout.TEXEL_LAYOUTS`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonevat.anim.rigid import RigidPose, qmatrix, rigid_parts, scratch
from bonevat.anim.transforms import (
    cofactors3,
    continuous_sign_flips,
    det3,
    inverse_transpose,
    rotation_to_quat,
)
from bonevat.jit import use_kernels
from bonevat.tolerances import SINGULAR_TOLERANCE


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


#: Newton's iteration for the polar factor stops for a matrix once a step moves it by at most
#: this (Frobenius norm): the iteration converges quadratically, so the next step would move it
#: by about this squared, below float64's rounding.
POLAR_STEP_DONE = 2.0**-28
#: ...and gives up after this many steps (a matrix far from any s·R: strong non-uniform scale or
#: shear), leaving the matrix to the SVD.
POLAR_MAX_STEPS = 8


def split_uniform_scale_components(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`split_uniform_scale` of component-major linear parts a (3, 3, ...), to float64
    rounding → s (...), R (3, 3, ...), residual (...), mirrored (...).

    R is the orthogonal polar factor, by Newton's iteration X ← (X + X⁻ᵀ) / 2 from X = a / rms(σ),
    which reaches float64 rounding in one step for a rotation times a uniform scale and in two or
    three for the nearly orthogonal matrices that float32 source data gives; s = trace(Rᵀa) / 3 is
    the mean of a's singular values. Matrices that are mirrored, singular or far from any s·R
    (the iteration still moving after :data:`POLAR_MAX_STEPS` steps) are decomposed by the SVD,
    as :func:`split_uniform_scale` does for all.
    """
    shape = a.shape[2:]
    flat = a.reshape(3, 3, -1)
    n = flat.shape[2]
    det = det3(flat)
    # the root mean square of a's singular values: a / rms is orthogonal already for a rotation
    # times a uniform scale
    rms = np.sqrt(np.einsum("ijn,ijn->n", flat, flat) / 3.0)
    regular = det > SINGULAR_TOLERANCE * rms**3
    mirrored = np.zeros(n, dtype=bool)
    todo = np.arange(n) if regular.all() else np.flatnonzero(regular)
    x = flat * (1.0 / rms) if len(todo) == n else flat[:, :, todo] * (1.0 / rms[todo])
    r = x if len(todo) == n else np.empty((3, 3, n))
    for _ in range(POLAR_MAX_STEPS):
        if not len(todo):
            break
        cof = cofactors3(x)
        step = cof / ((x[0, 0] * cof[0, 0] + x[0, 1] * cof[0, 1]) + x[0, 2] * cof[0, 2])
        step -= x
        step *= 0.5
        x += step
        # the step's Frobenius norm, which bounds its largest element
        done = np.einsum("ijn,ijn->n", step, step) <= POLAR_STEP_DONE**2
        if done.all():
            if x is not r:
                r[:, :, todo] = x
            todo = todo[:0]
            break
        if r is x:  # the first partial step: from here on r is filled element by element
            r = x.copy()
        r[:, :, todo[done]] = x[:, :, done]
        todo, x = todo[~done], x[:, :, ~done]
    rest = np.concatenate([np.flatnonzero(~regular), todo])
    if len(rest):
        s_rest, r_rest, fit = split_uniform_scale(np.moveaxis(flat[:, :, rest], (0, 1), (1, 2)))
        r[:, :, rest] = np.moveaxis(r_rest, (1, 2), (0, 1))
        mirrored[rest] = fit.mirrored
    # mean singular value: trace(Rᵀ a) / 3 (the SVD's, |σ| for a mirrored matrix)
    s = np.abs(np.einsum("ijn,ijn->n", flat, r)) / 3.0
    if len(rest):
        s[rest] = s_rest
    fit = s * r
    np.subtract(flat, fit, out=fit)
    np.abs(fit, out=fit)
    fit = fit.reshape(9, n).max(axis=0) / np.maximum(s, 1e-30)
    return (
        s.reshape(shape),
        r.reshape(3, 3, *shape),
        fit.reshape(shape),
        mirrored.reshape(shape),
    )


#: The encoders work through a clip this many bone-frames at a time (whole frames): the arrays of
#: one step then stay in the processor's cache, where numpy runs several times faster than on
#: arrays that spill to memory.
CHUNK_BONE_FRAMES = 8192


def _chunks(frames: int, bones: int):
    step = max(1, CHUNK_BONE_FRAMES // max(bones, 1))
    return [slice(f, min(f + step, frames)) for f in range(0, frames, step)]


def _components(deltas: np.ndarray) -> np.ndarray:
    """(F, B, 4, 4) deltas → their top three rows, component-major (3, 4, F, B)."""
    return np.ascontiguousarray(np.moveaxis(deltas[..., :3, :], (-2, -1), (0, 1)))


def _moved(c: np.ndarray, pivots: np.ndarray) -> np.ndarray:
    """D(p) − p per bone and frame from component-major rows c (3, 4, F, B) → (3, F, B)."""
    p = pivots.T[:, None]  # (3, 1, B)
    return ((c[:, 0] * p[0] + c[:, 1] * p[1]) + c[:, 2] * p[2]) + c[:, 3] - p


def encode_lbs(deltas: np.ndarray, pivots: np.ndarray) -> tuple[np.ndarray, FitReport]:
    """deltas : (F, B, 4, 4) float64 of one clip, pivots : (B, 3) → texels (F, B, 2, 4), fit.

    texel 0 = (D(p) − p, s): how far the bone's pivot has moved, small for in-place motion, so
    float16 holds it finely; texel 1 = unit quaternion xyzw, signs continuous along frames.
    """
    pose = rigid_parts(deltas)
    if pose is not None:
        if use_kernels(deltas.shape[0] * deltas.shape[1]):
            return _lbs_rigid_compiled(pose, pivots)
        return _lbs_rigid(pose, pivots)
    frames, bones = deltas.shape[:2]
    texels = np.empty((frames, bones, 2, 4))
    q = np.empty((4, frames, bones))
    residual, mirrored = np.empty((frames, bones)), np.empty((frames, bones), dtype=bool)
    for f in _chunks(frames, bones):
        c = _components(deltas[f])
        s, r, residual[f], mirrored[f] = split_uniform_scale_components(c[:, :3])
        q[:, f] = rotation_to_quat(r)
        texels[f, :, 0, :3] = np.moveaxis(_moved(c, pivots), 0, -1)
        texels[f, :, 0, 3] = s
    texels[..., 1, :] = np.moveaxis(np.where(continuous_sign_flips(q), -q, q), 0, -1)
    return texels, FitReport(residual, mirrored)


def encode_matrix(deltas: np.ndarray, pivots: np.ndarray) -> tuple[np.ndarray, FitReport]:
    """deltas : (F, B, 4, 4), pivots : (B, 3) → texels (F, B, 3, 4): rows of [A | D(p) − p].

    Holds any affine delta exactly; the shader computes A (v − p) + p + (D(p) − p).
    """
    pose = rigid_parts(deltas)
    if pose is not None:
        frames, bones = deltas.shape[:2]
        texels = np.empty((frames, bones, 3, 4))
        view = texels.transpose(2, 3, 1, 0)  # (3, 4, B, F)
        view[:, :3] = pose.comp[:3, :3]
        tmp = scratch((bones, frames), 1, "texel-tmp")[0]
        view[:, 3] = _moved_bf(pose.comp, pivots, scratch((3, bones, frames), 1, "moved")[0], tmp)
        exact = np.zeros((frames, bones))
        return texels, FitReport(exact, np.zeros((frames, bones), dtype=bool))
    texels = deltas[..., :3, :].copy()
    a, p = texels[..., :3], pivots.T[:, None, :]  # p (3, 1, B)
    texels[..., 3] += (a[..., 0] * p[0, ..., None] + a[..., 1] * p[1, ..., None]) + a[..., 2] * p[
        2, ..., None
    ]
    texels[..., 3] -= pivots
    exact = np.zeros(deltas.shape[:2])
    return texels, FitReport(exact, np.zeros(deltas.shape[:2], dtype=bool))


def _dual_components(c: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Component-major rows c (3, 4, ...) → real (4, ...), dual (4, ...), residual, mirrored
    (see :func:`dual_quaternions`)."""
    a = c[:, :3]
    _, r, residual, mirrored = split_uniform_scale_components(a)
    real = rotation_to_quat(r)
    x, y, z, w = real
    tx, ty, tz = c[:, 3]
    dual = np.empty_like(real)
    dual[0] = 0.5 * (tx * w + ty * z - tz * y)
    dual[1] = 0.5 * (-tx * z + ty * w + tz * x)
    dual[2] = 0.5 * (tx * y - ty * x + tz * w)
    dual[3] = 0.5 * (-tx * x - ty * y - tz * z)
    rigid = np.abs(a - r).max(axis=(0, 1))
    return real, dual, np.maximum(rigid, residual), mirrored


def dual_quaternions(deltas: np.ndarray) -> tuple[np.ndarray, np.ndarray, FitReport]:
    """Rigid part of each delta as a unit dual quaternion: real (..., 4), dual (..., 4), fit.

    dual = ½ (t, 0) ⊗ real. Scale is not held: the fit report states A − R relative to 1.
    """
    c = np.moveaxis(deltas[..., :3, :], (-2, -1), (0, 1))
    real, dual, residual, mirrored = _dual_components(c)
    return np.moveaxis(real, 0, -1), np.moveaxis(dual, 0, -1), FitReport(residual, mirrored)


def encode_dqs(deltas: np.ndarray, pivots: np.ndarray) -> tuple[np.ndarray, FitReport]:
    """deltas : (F, B, 4, 4) → texels (F, B, 2, 4): real and dual quaternion, about the origin.

    Both parts flip together so the real part's sign is continuous along each bone's frames.
    (Dual quaternions of different bones blend about one common origin, so no per-bone pivot.)
    """
    pose = rigid_parts(deltas)
    if pose is not None:
        return _dqs_rigid(pose)
    frames, bones = deltas.shape[:2]
    parts = np.empty((2, 4, frames, bones))
    residual, mirrored = np.empty((frames, bones)), np.empty((frames, bones), dtype=bool)
    for f in _chunks(frames, bones):
        parts[0, :, f], parts[1, :, f], residual[f], mirrored[f] = _dual_components(_components(deltas[f]))
    parts = np.where(continuous_sign_flips(parts[0]), -parts, parts)
    return np.moveaxis(parts, (0, 1), (2, 3)).copy(), FitReport(residual, mirrored)


# --------------------------------------------------------------------------------------------
# Deltas that came with their rigid parts (bonevat.anim.rigid): rotation and scale as composed,
# no polar decomposition; arrays (C, B, F), bones by frames.


def _moved_bf(c: np.ndarray, pivots: np.ndarray, out: np.ndarray, tmp: np.ndarray) -> np.ndarray:
    """:func:`_moved` of component-major deltas c (4, 4, B, F) into out (3, B, F), summed in its
    order; tmp a (B, F) scratch array."""
    p = pivots.T[:, :, None]  # (3, B, 1)
    for i in range(3):
        o = out[i]
        np.multiply(c[i, 0], p[0], out=o)
        for j in (1, 2):
            np.multiply(c[i, j], p[j], out=tmp)
            o += tmp
        o += c[i, 3]
        o -= p[i]
    return out


def _continuous_bf(q: np.ndarray, out: np.ndarray, tmp: np.ndarray) -> np.ndarray:
    """out (4, B, F) = quaternions q (4, B, F) made w ≥ 0 (as
    :func:`~bonevat.anim.transforms.rotation_to_quat` gives them) and then sign-continuous along
    frames (:func:`continuous_sign_flips`); tmp a (B, F) scratch array."""
    sign = np.where(q[3] < 0.0, -1.0, 1.0)
    if q.shape[2] > 1:
        a, b = q[:, :, 1:], q[:, :, :-1]
        dots = tmp[:, 1:]
        np.multiply(a[0], b[0], out=dots)
        for c in (1, 2, 3):
            dots += a[c] * b[c]
        dots *= sign[:, 1:]
        dots *= sign[:, :-1]
        flips = np.cumsum(dots < 0.0, axis=1, dtype=np.int32) & 1
        sign[:, 1:] *= 1.0 - 2.0 * flips
    np.multiply(q, sign, out=out)
    return out


def _texels_bf(parts: np.ndarray) -> np.ndarray:
    """Components (8, B, F) → texels (F, B, 2, 4), one transposing copy."""
    _, bones, frames = parts.shape
    texels = np.empty((frames, bones, 2, 4))
    texels.reshape(frames, bones, 8)[...] = parts.transpose(2, 1, 0)
    return texels


def _lbs_rigid(pose: RigidPose, pivots: np.ndarray) -> tuple[np.ndarray, FitReport]:
    c = pose.comp
    bones, frames = c.shape[2:]
    parts = scratch((8, bones, frames), 1, "texels")[0]
    tmp = scratch((bones, frames), 1, "texel-tmp")[0]
    _moved_bf(c, pivots, parts[:3], tmp)
    parts[3] = pose.s
    _continuous_bf(pose.q, parts[4:], tmp)
    residual = np.zeros((frames, bones)) if pose.residual is None else pose.residual.T.copy()
    return _texels_bf(parts), FitReport(residual, np.zeros((frames, bones), dtype=bool))


def _lbs_rigid_compiled(pose: RigidPose, pivots: np.ndarray) -> tuple[np.ndarray, FitReport]:
    """:func:`_lbs_rigid` by the compiled kernel :func:`bonevat.kernels.texels.lbs_texels` (equal bit
    for bit)."""
    from bonevat.kernels.texels import lbs_texels

    bones, frames = pose.q.shape[1:]
    residual = np.zeros((frames, bones)) if pose.residual is None else pose.residual.T.copy()
    return lbs_texels(pose, pivots), FitReport(residual, np.zeros((frames, bones), dtype=bool))


def _dqs_rigid(pose: RigidPose) -> tuple[np.ndarray, FitReport]:
    bones, frames = pose.q.shape[1:]
    parts = scratch((8, bones, frames), 1, "texels")[0]
    tmp = scratch((bones, frames), 1, "texel-tmp")[0]
    real = _continuous_bf(pose.q, parts[:4], tmp)
    x, y, z, w = real
    tx, ty, tz = pose.t
    # ½ (t, 0) ⊗ real, each sum in the order of _dual_components
    for o, terms in (
        (parts[4], ((tx, w, 1), (ty, z, 1), (tz, y, -1))),
        (parts[5], ((tx, z, -1), (ty, w, 1), (tz, x, 1))),
        (parts[6], ((tx, y, 1), (ty, x, -1), (tz, w, 1))),
        (parts[7], ((tx, x, -1), (ty, y, -1), (tz, z, -1))),
    ):
        (p, q, sign), *rest = terms
        np.multiply(p, q, out=o)
        if sign < 0:
            np.negative(o, out=o)
        for p, q, sign in rest:
            np.multiply(p, q, out=tmp)
            (np.add if sign > 0 else np.subtract)(o, tmp, out=o)
        o *= 0.5
    if pose.residual is None and np.all(pose.s == 1.0):
        residual = np.zeros((frames, bones))  # A is R itself
    else:
        # A − R: the scale and whatever of the inverse binds no s·R holds
        diff = np.abs(pose.comp[:3, :3] - qmatrix(pose.q))
        residual = diff.reshape(9, bones, frames).max(axis=0)
        if pose.residual is not None:
            np.maximum(residual, pose.residual, out=residual)
        residual = residual.T.copy()
    return _texels_bf(parts), FitReport(residual, np.zeros((frames, bones), dtype=bool))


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
