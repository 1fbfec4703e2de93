"""Transform algebra on stacks of arrays: quaternions (x, y, z, w), TRS, 4×4 matrices."""

from __future__ import annotations

import numpy as np

from bonevat.tolerances import SINGULAR_TOLERANCE


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """q : (..., 4) → unit quaternions (zero-length input stays zero)."""
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    return q / np.where(n > 0.0, n, 1.0)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """q : (..., 4) unit xyzw → (..., 3, 3) rotation matrices."""
    x, y, z, w = np.moveaxis(q, -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    m = np.empty((*q.shape[:-1], 3, 3), dtype=q.dtype)
    m[..., 0, 0] = 1 - 2 * (yy + zz)
    m[..., 0, 1] = 2 * (xy - wz)
    m[..., 0, 2] = 2 * (xz + wy)
    m[..., 1, 0] = 2 * (xy + wz)
    m[..., 1, 1] = 1 - 2 * (xx + zz)
    m[..., 1, 2] = 2 * (yz - wx)
    m[..., 2, 0] = 2 * (xz - wy)
    m[..., 2, 1] = 2 * (yz + wx)
    m[..., 2, 2] = 1 - 2 * (xx + yy)
    return m


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """m : (..., 3, 3) rotation matrices → (..., 4) unit xyzw, w ≥ 0.

    Picks the numerically largest of w, x, y, z as the pivot (Shepperd), so no branch divides by
    a small number.
    """
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    trace = m00 + m11 + m22
    cands = np.stack([trace, m00, m11, m22], axis=-1)
    pick = np.argmax(cands, axis=-1)
    q = np.empty((*m.shape[:-2], 4), dtype=np.float64)

    def fill(mask, comps):
        if np.any(mask):
            q[mask] = np.stack(comps, axis=-1)[mask]

    s = np.sqrt(np.maximum(1.0 + trace, 1e-300)) * 2.0
    fill(
        pick == 0,
        [
            (m[..., 2, 1] - m[..., 1, 2]) / s,
            (m[..., 0, 2] - m[..., 2, 0]) / s,
            (m[..., 1, 0] - m[..., 0, 1]) / s,
            0.25 * s,
        ],
    )
    s = np.sqrt(np.maximum(1.0 + m00 - m11 - m22, 1e-300)) * 2.0
    fill(
        pick == 1,
        [
            0.25 * s,
            (m[..., 0, 1] + m[..., 1, 0]) / s,
            (m[..., 0, 2] + m[..., 2, 0]) / s,
            (m[..., 2, 1] - m[..., 1, 2]) / s,
        ],
    )
    s = np.sqrt(np.maximum(1.0 - m00 + m11 - m22, 1e-300)) * 2.0
    fill(
        pick == 2,
        [
            (m[..., 0, 1] + m[..., 1, 0]) / s,
            0.25 * s,
            (m[..., 1, 2] + m[..., 2, 1]) / s,
            (m[..., 0, 2] - m[..., 2, 0]) / s,
        ],
    )
    s = np.sqrt(np.maximum(1.0 - m00 - m11 + m22, 1e-300)) * 2.0
    fill(
        pick == 3,
        [
            (m[..., 0, 2] + m[..., 2, 0]) / s,
            (m[..., 1, 2] + m[..., 2, 1]) / s,
            0.25 * s,
            (m[..., 1, 0] - m[..., 0, 1]) / s,
        ],
    )
    q = quat_normalize(q)
    return np.where(q[..., 3:4] < 0.0, -q, q)


def normal_matrix(a: np.ndarray) -> np.ndarray:
    """a : (..., 3, 3) linear parts → (..., 3, 3) matrices that carry normals (column vectors).

    The cofactor matrix, det(a) · a⁻ᵀ, signed like a⁻ᵀ: it is what a⁻ᵀ is up to a positive scale
    (normals are renormalised anyway), and it exists when ``a`` is singular, as under a bone
    animated to zero scale, where a⁻ᵀ does not.
    """
    c0, c1, c2 = a[..., :, 0], a[..., :, 1], a[..., :, 2]
    cof = np.stack([np.cross(c1, c2), np.cross(c2, c0), np.cross(c0, c1)], axis=-1)
    sign = np.where(np.linalg.det(a) < 0.0, -1.0, 1.0)
    return cof * sign[..., None, None]


def inverse_transpose(a: np.ndarray) -> np.ndarray:
    """a : (..., 3, 3) → (..., 3, 3) a⁻ᵀ, the normal transform to blend between influences.

    Where ``a`` is singular (a bone animated to zero scale) a⁻ᵀ does not exist; the signed
    cofactor matrix (:func:`normal_matrix`) stands in, which still carries the normal of a part
    flattened to a plane and carries nothing for a part collapsed to a point.
    """
    cof = normal_matrix(a)
    det = np.abs(np.linalg.det(a))
    scale = np.abs(a).max(axis=(-2, -1))
    regular = det > SINGULAR_TOLERANCE * scale**3
    return cof / np.where(regular, det, 1.0)[..., None, None]


def compose_trs(t: np.ndarray, r: np.ndarray, s: np.ndarray) -> np.ndarray:
    """t : (..., 3), r : (..., 4) xyzw, s : (..., 3) → (..., 4, 4) matrices T · R · S."""
    shape = np.broadcast_shapes(t.shape[:-1], r.shape[:-1], s.shape[:-1])
    m = np.zeros((*shape, 4, 4), dtype=np.float64)
    m[..., :3, :3] = quat_to_matrix(quat_normalize(r)) * s[..., None, :]
    m[..., :3, 3] = t
    m[..., 3, 3] = 1.0
    return m


def decompose_trs(m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """m : (4, 4) affine without shear → translation (3,), rotation xyzw (4,), scale (3,)."""
    a = m[:3, :3]
    s = np.linalg.norm(a, axis=0)
    if np.linalg.det(a) < 0:
        s[0] = -s[0]
    r = a / np.where(s == 0.0, 1.0, s)
    return m[:3, 3].copy(), matrix_to_quat(r), s


def slerp(q0: np.ndarray, q1: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Spherical interpolation along the short arc. q0, q1 : (..., 4); u : (...,)."""
    d = np.sum(q0 * q1, axis=-1)
    q1 = np.where(d[..., None] < 0.0, -q1, q1)
    d = np.abs(d)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-9
    safe = np.where(near, 1.0, sin_theta)
    a = np.where(near, 1.0 - u, np.sin((1.0 - u) * theta) / safe)
    b = np.where(near, u, np.sin(u * theta) / safe)
    return quat_normalize(a[..., None] * q0 + b[..., None] * q1)


def continuous_signs(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip quaternions along ``axis`` so each lies in the hemisphere of its predecessor.

    q : (..., 4) with the sequence on ``axis``; returns a copy. Interpolating neighbours then takes
    the short path, which is what shaders that lerp or nlerp frames rely on.
    """
    q = np.moveaxis(np.array(q, dtype=np.float64), axis, 0)
    if len(q) > 1:
        dots = np.sum(q[1:] * q[:-1], axis=-1)
        flips = np.cumsum(dots < 0.0, axis=0) % 2
        q[1:] = np.where(flips[..., None] == 1, -q[1:], q[1:])
    return np.moveaxis(q, 0, axis)


# --------------------------------------------------------------------------------------------
# Component-major forms: a (3, 3, ...) array holds matrices element [i, j] first, so that each
# operation below runs over long contiguous rows of numbers (what the encoders use).


def det3(a: np.ndarray) -> np.ndarray:
    """Determinants of component-major 3×3 matrices a (3, 3, ...) → (...)."""
    return (
        a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1])
        - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
        + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0])
    )


def cofactors3(a: np.ndarray) -> np.ndarray:
    """Cofactor matrices of component-major a (3, 3, ...): det(a) · a⁻ᵀ, element for element."""
    c = np.empty_like(a)
    c[0, 0] = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    c[0, 1] = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    c[0, 2] = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    c[1, 0] = a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]
    c[1, 1] = a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]
    c[1, 2] = a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]
    c[2, 0] = a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]
    c[2, 1] = a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]
    c[2, 2] = a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
    return c


def rotation_to_quat(r: np.ndarray) -> np.ndarray:
    """Component-major rotation matrices r (3, 3, ...) → (4, ...) unit xyzw, w ≥ 0: the same
    values as :func:`matrix_to_quat`, element for element (Shepperd's pivot, then normalised),
    each branch computed only where it is the pivot."""
    m00, m11, m22 = r[0, 0], r[1, 1], r[2, 2]
    trace = m00 + m11 + m22
    pick = np.argmax(np.stack([trace, m00, m11, m22]), axis=0)
    q = np.empty((4, *r.shape[2:]))
    # Pivot w, where the trace is largest (every rotation by less than 90° or so): all elements
    # at once, the others overwritten below.
    s = np.sqrt(np.maximum(1.0 + trace, 1e-300)) * 2.0
    q[0] = (r[2, 1] - r[1, 2]) / s
    q[1] = (r[0, 2] - r[2, 0]) / s
    q[2] = (r[1, 0] - r[0, 1]) / s
    q[3] = 0.25 * s
    for axis in (1, 2, 3):
        where = pick == axis
        if not where.any():
            continue
        m = r[:, :, where]
        a, b, c = axis - 1, axis % 3, (axis + 1) % 3  # the pivot's axis and the two after it
        # summed in matrix_to_quat's order, so that the two round alike
        if axis == 1:
            s = 1.0 + m[0, 0] - m[1, 1] - m[2, 2]
        elif axis == 2:
            s = 1.0 - m[0, 0] + m[1, 1] - m[2, 2]
        else:
            s = 1.0 - m[0, 0] - m[1, 1] + m[2, 2]
        s = np.sqrt(np.maximum(s, 1e-300)) * 2.0
        part = np.empty((4, len(s)))
        part[a] = 0.25 * s
        part[b] = (m[a, b] + m[b, a]) / s
        part[c] = (m[a, c] + m[c, a]) / s
        part[3] = (m[c, b] - m[b, c]) / s
        q[:, where] = part
    n = np.sqrt(((q[0] * q[0] + q[1] * q[1]) + q[2] * q[2]) + q[3] * q[3])  # np.linalg.norm's order
    q /= np.where(n > 0.0, n, 1.0)
    return np.where(q[3] < 0.0, -q, q)


def continuous_sign_flips(q: np.ndarray) -> np.ndarray:
    """Component-major quaternions q (4, F, ...) with the sequence on axis 1 → (F, ...) bool, where
    :func:`continuous_signs` flips them."""
    flips = np.zeros(q.shape[1:], dtype=bool)
    if q.shape[1] > 1:
        a, b = q[:, 1:], q[:, :-1]
        dots = ((a[0] * b[0] + a[1] * b[1]) + a[2] * b[2]) + a[3] * b[3]  # np.sum's order
        flips[1:] = np.cumsum(dots < 0.0, axis=0) % 2 == 1
    return flips
