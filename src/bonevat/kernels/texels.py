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
                o = comp[i, 0, b, f] * p0
                o += comp[i, 1, b, f] * p1
                o += comp[i, 2, b, f] * p2
                o += comp[i, 3, b, f]
                out[f, b, 0, i] = o - pivots[b, i]
            out[f, b, 0, 3] = s[b, f]
            sign = -1.0 if q[3, b, f] < 0.0 else 1.0
            if f > 0:
                dot = q[0, b, f] * q[0, b, f - 1]
                dot += q[1, b, f] * q[1, b, f - 1]
                dot += q[2, b, f] * q[2, b, f - 1]
                dot += q[3, b, f] * q[3, b, f - 1]
                dot *= sign
                dot *= prev_sign
                if dot < 0.0:
                    flips ^= 1
            prev_sign = sign
            if flips:
                sign *= -1.0
            for i in range(4):
                out[f, b, 1, i] = q[i, b, f] * sign


@kernel
def _lbs_texels_parts(t, q, s, pivots, out):  # pragma: no cover - compiled
    """:func:`_lbs_texels` of a pose given as t (3, B, F), q (4, B, F), s (B, F), its matrices'
    elements R(q)_ij · s formed here (:func:`bonevat.kernels.pose._bones`' rounding; times a scale
    of 1 is exact, so an unscaled pose's matrices are R(q) itself)."""
    bones, frames = q.shape[1], q.shape[2]
    for b in range(bones):
        p0, p1, p2 = pivots[b, 0], pivots[b, 1], pivots[b, 2]
        flips = 0
        prev_sign = 1.0
        for f in range(frames):
            x, y, z, w = q[0, b, f], q[1, b, f], q[2, b, f], q[3, b, f]
            ds = s[b, f]
            r0, r1, r2, r3, r4, r5, r6, r7, r8 = _rotation(x, y, z, w)
            o = (r0 * ds) * p0
            o += (r1 * ds) * p1
            o += (r2 * ds) * p2
            o += t[0, b, f]
            out[f, b, 0, 0] = o - p0
            o = (r3 * ds) * p0
            o += (r4 * ds) * p1
            o += (r5 * ds) * p2
            o += t[1, b, f]
            out[f, b, 0, 1] = o - p1
            o = (r6 * ds) * p0
            o += (r7 * ds) * p1
            o += (r8 * ds) * p2
            o += t[2, b, f]
            out[f, b, 0, 2] = o - p2
            out[f, b, 0, 3] = ds
            sign = -1.0 if w < 0.0 else 1.0
            if f > 0:
                dot = x * q[0, b, f - 1]
                dot += y * q[1, b, f - 1]
                dot += z * q[2, b, f - 1]
                dot += w * q[3, b, f - 1]
                dot *= sign
                dot *= prev_sign
                if dot < 0.0:
                    flips ^= 1
            prev_sign = sign
            if flips:
                sign *= -1.0
            out[f, b, 1, 0] = x * sign
            out[f, b, 1, 1] = y * sign
            out[f, b, 1, 2] = z * sign
            out[f, b, 1, 3] = w * sign


@kernel
def _lbs_texels_frames(parts, pivots, out, prev_sign, flips):  # pragma: no cover - compiled
    """:func:`_lbs_texels_parts` of a pose given as frame-major parts (F, B, 8) (translation, scale,
    rotation: :func:`bonevat.kernels.pose._bone_parts`), frame by frame, so that it reads and writes
    each frame's bones as one run; prev_sign, flips (B,) scratch (each bone's sign state)."""
    frames, bones = parts.shape[0], parts.shape[1]
    for f in range(frames):
        for b in range(bones):
            p0, p1, p2 = pivots[b, 0], pivots[b, 1], pivots[b, 2]
            x, y, z, w = parts[f, b, 4], parts[f, b, 5], parts[f, b, 6], parts[f, b, 7]
            ds = parts[f, b, 3]
            r0, r1, r2, r3, r4, r5, r6, r7, r8 = _rotation(x, y, z, w)
            o = (r0 * ds) * p0
            o += (r1 * ds) * p1
            o += (r2 * ds) * p2
            o += parts[f, b, 0]
            out[f, b, 0, 0] = o - p0
            o = (r3 * ds) * p0
            o += (r4 * ds) * p1
            o += (r5 * ds) * p2
            o += parts[f, b, 1]
            out[f, b, 0, 1] = o - p1
            o = (r6 * ds) * p0
            o += (r7 * ds) * p1
            o += (r8 * ds) * p2
            o += parts[f, b, 2]
            out[f, b, 0, 2] = o - p2
            out[f, b, 0, 3] = ds
            sign = -1.0 if w < 0.0 else 1.0
            flip = 0
            if f > 0:
                dot = x * parts[f - 1, b, 4]
                dot += y * parts[f - 1, b, 5]
                dot += z * parts[f - 1, b, 6]
                dot += w * parts[f - 1, b, 7]
                dot *= sign
                dot *= prev_sign[b]
                flip = flips[b] ^ (1 if dot < 0.0 else 0)
            flips[b] = flip
            prev_sign[b] = sign
            if flip:
                sign *= -1.0
            out[f, b, 1, 0] = x * sign
            out[f, b, 1, 1] = y * sign
            out[f, b, 1, 2] = z * sign
            out[f, b, 1, 3] = w * sign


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
