"""Compiled lbs texels of rigid poses: :func:`bonevat.encode.bones._lbs_rigid`'s numpy passes (the
pivots' motion, sign-continuous quaternions, the transposing copy) as one loop per bone.

The same float64 operations in the same order (tests/test_kernels_pose.py: bit for bit). A pose
whose deltas' linear parts are R(q) · s exactly (no residual) is read as its parts alone (t, q, s:
64 bytes per bone-frame, where its matrices and parts are 168): each matrix element is formed
here as :func:`bonevat.kernels.pose._bones` forms it, so the texels are the same bits.
"""

from __future__ import annotations

import numpy as np

from bonevat.jit import kernel
from bonevat.kernels.pose import _rotation


@kernel(inline="always")
def _moved(a0, a1, a2, t, p0, p1, p2, p):
    """One coordinate of D(p) − p: the matrix row (a0, a1, a2 | t) applied to the pivot (p0, p1, p2),
    summed left to right, minus the pivot's coordinate p (:func:`bonevat.encode.bones._lbs_rigid`'s
    rounding)."""
    return (((a0 * p0 + a1 * p1) + a2 * p2) + t) - p


@kernel(inline="always")
def _continuous(x, y, z, w, px, py, pz, pw, first, prev_sign, flips):
    """The sign that makes the quaternion (x, y, z, w) w ≥ 0 and then continuous with the frame
    before (px, py, pz, pw, itself so signed by prev_sign; ignored at the ``first`` frame), as
    :func:`bonevat.encode.bones._continuous_bf` chooses it → (sign, its w ≥ 0 part, the flips so
    far)."""
    sign = -1.0 if w < 0.0 else 1.0
    if not first:
        dot = ((((x * px + y * py) + z * pz) + w * pw) * sign) * prev_sign
        if dot < 0.0:
            flips ^= 1
    return (-sign if flips else sign), sign, flips


@kernel
def _lbs_texels(comp, q, s, pivots, out):  # pragma: no cover - compiled
    """out (F, B, 2, 4): texel 0 (D(p) − p, s), texel 1 the quaternion made w ≥ 0 and then sign-continuous
    along frames (:func:`bonevat.encode.bones._continuous_bf`); comp (4, 4, B, F), q (4, B, F),
    s (B, F), pivots (B, 3)."""
    bones, frames = comp.shape[2], comp.shape[3]
    for b in range(bones):
        p0, p1, p2 = pivots[b, 0], pivots[b, 1], pivots[b, 2]
        flips = 0
        prev_sign = 1.0
        for f in range(frames):
            for i in range(3):
                row = (comp[i, 0, b, f], comp[i, 1, b, f], comp[i, 2, b, f], comp[i, 3, b, f])
                out[f, b, 0, i] = _moved(row[0], row[1], row[2], row[3], p0, p1, p2, pivots[b, i])
            out[f, b, 0, 3] = s[b, f]
            g = max(f - 1, 0)
            sign, prev_sign, flips = _continuous(
                q[0, b, f], q[1, b, f], q[2, b, f], q[3, b, f],
                q[0, b, g], q[1, b, g], q[2, b, g], q[3, b, g],
                f == 0, prev_sign, flips,
            )  # fmt: skip
            for i in range(4):
                out[f, b, 1, i] = q[i, b, f] * sign


@kernel(inline="always")
def _texel_pair(x, y, z, w, ds, t0, t1, t2, p0, p1, p2, sign, out, f, b):
    """out[f, b] of a pose given by its parts: its matrix elements R(q)_ij · s formed here
    (:func:`bonevat.kernels.pose._bones`' rounding; times a scale of 1 is exact, so an unscaled
    pose's matrices are R(q) itself), the quaternion times ``sign``."""
    r0, r1, r2, r3, r4, r5, r6, r7, r8 = _rotation(x, y, z, w)
    out[f, b, 0, 0] = _moved(r0 * ds, r1 * ds, r2 * ds, t0, p0, p1, p2, p0)
    out[f, b, 0, 1] = _moved(r3 * ds, r4 * ds, r5 * ds, t1, p0, p1, p2, p1)
    out[f, b, 0, 2] = _moved(r6 * ds, r7 * ds, r8 * ds, t2, p0, p1, p2, p2)
    out[f, b, 0, 3] = ds
    out[f, b, 1, 0] = x * sign
    out[f, b, 1, 1] = y * sign
    out[f, b, 1, 2] = z * sign
    out[f, b, 1, 3] = w * sign


@kernel
def _lbs_texels_parts(t, q, s, pivots, out):  # pragma: no cover - compiled
    """:func:`_lbs_texels` of a pose given as t (3, B, F), q (4, B, F), s (B, F) (:func:`_texel_pair`)."""
    bones, frames = q.shape[1], q.shape[2]
    for b in range(bones):
        p0, p1, p2 = pivots[b, 0], pivots[b, 1], pivots[b, 2]
        flips = 0
        prev_sign = 1.0
        for f in range(frames):
            x, y, z, w = q[0, b, f], q[1, b, f], q[2, b, f], q[3, b, f]
            g = max(f - 1, 0)
            sign, prev_sign, flips = _continuous(
                x, y, z, w, q[0, b, g], q[1, b, g], q[2, b, g], q[3, b, g], f == 0, prev_sign, flips
            )
            _texel_pair(x, y, z, w, s[b, f], t[0, b, f], t[1, b, f], t[2, b, f], p0, p1, p2, sign, out, f, b)


@kernel
def _lbs_texels_frames(parts, pivots, out, prev_sign, flips):  # pragma: no cover - compiled
    """:func:`_lbs_texels_parts` of a pose given as frame-major parts (F, B, 8) (translation, scale,
    rotation: :func:`bonevat.kernels.pose._bone_parts`), frame by frame, so that it reads and writes
    each frame's bones as one run; prev_sign, flips (B,) scratch (each bone's sign state)."""
    frames, bones = parts.shape[0], parts.shape[1]
    for f in range(frames):
        g = max(f - 1, 0)
        for b in range(bones):
            x, y, z, w = parts[f, b, 4], parts[f, b, 5], parts[f, b, 6], parts[f, b, 7]
            sign, prev_sign[b], flips[b] = _continuous(
                x, y, z, w,
                parts[g, b, 4], parts[g, b, 5], parts[g, b, 6], parts[g, b, 7],
                f == 0, prev_sign[b], flips[b] if f > 0 else 0,
            )  # fmt: skip
            ds = parts[f, b, 3]
            p0, p1, p2 = pivots[b, 0], pivots[b, 1], pivots[b, 2]
            _texel_pair(
                x, y, z, w, ds, parts[f, b, 0], parts[f, b, 1], parts[f, b, 2], p0, p1, p2, sign, out, f, b
            )


def lbs_texels(pose, pivots: np.ndarray) -> np.ndarray:
    """(F, B, 2, 4) lbs texels of a rigid pose (a :class:`bonevat.anim.rigid.RigidPose`; see
    :func:`_lbs_texels`), from its parts alone where it has no residual."""
    bones, frames = pose.q.shape[1:]
    out = np.empty((frames, bones, 2, 4))
    pivots = np.ascontiguousarray(pivots, np.float64)
    if pose.parts is not None:
        _lbs_texels_frames(pose.parts, pivots, out, np.empty(bones), np.empty(bones, np.int64))
        return out
    s = np.broadcast_to(pose.s, (bones, frames))
    if pose.residual is None:
        _lbs_texels_parts(pose.t, pose.q, s, pivots, out)
    else:
        _lbs_texels(pose.comp, pose.q, s, pivots, out)
    return out
