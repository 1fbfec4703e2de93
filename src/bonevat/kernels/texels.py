"""Compiled lbs texels of rigid poses: :func:`bonevat.encode.bones._lbs_rigid`'s numpy passes (the
pivots' motion, sign-continuous quaternions, the transposing copy) as one loop per bone.

The same float64 operations in the same order (tests/test_kernels_pose.py: bit for bit).
"""

from __future__ import annotations

import numpy as np

from bonevat.jit import kernel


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


def lbs_texels(comp: np.ndarray, q: np.ndarray, s: np.ndarray, pivots: np.ndarray) -> np.ndarray:
    """(F, B, 2, 4) lbs texels of a rigid pose's parts (see :func:`_lbs_texels`)."""
    bones, frames = comp.shape[2:]
    out = np.empty((frames, bones, 2, 4))
    _lbs_texels(comp, q, np.broadcast_to(s, (bones, frames)), np.ascontiguousarray(pivots, np.float64), out)
    return out
