"""Keyframe curves evaluated per the glTF 2.0 specification (Appendix C).

Outside the key range a curve holds its first or last value.
"""

from __future__ import annotations

import numpy as np

from bonevat.anim.transforms import quat_normalize, slerp
from bonevat.model import Channel


def _segments(times: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Key index k with times[k] ≤ t < times[k+1], the fraction u in [0, 1] and the interval."""
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, max(len(times) - 2, 0))
    if len(times) == 1:
        z = np.zeros_like(t)
        return k, z, z
    dt = times[k + 1] - times[k]
    u = np.clip((t - times[k]) / dt, 0.0, 1.0)
    return k, u, dt


def evaluate(channel: Channel, t: np.ndarray) -> np.ndarray:
    """Value of ``channel`` at times t : (T,) seconds → (T, C) float64."""
    times = channel.times
    t = np.asarray(t, dtype=np.float64)
    k, u, dt = _segments(times, t)
    rotation = channel.path == "rotation"
    if channel.interpolation == "CUBICSPLINE":
        v = channel.values[:, 1]
        if len(times) == 1:
            return np.repeat(v[:1], len(t), axis=0)
        p0, p1 = v[k], v[k + 1]
        m0 = channel.values[k, 2] * dt[:, None]  # out-tangent of key k
        m1 = channel.values[k + 1, 0] * dt[:, None]  # in-tangent of key k+1
        u1 = u[:, None]
        u2, u3 = u1 * u1, u1 * u1 * u1
        out = (2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u1) * m0 + (-2 * u3 + 3 * u2) * p1 + (u3 - u2) * m1
        return quat_normalize(out) if rotation else out
    v = channel.values
    if len(times) == 1:
        return np.repeat(v[:1], len(t), axis=0)
    if channel.interpolation == "STEP":
        # The last key is reached exactly at its time, not before.
        idx = np.where(t >= times[-1], len(times) - 1, k)
        return v[idx].copy()
    if rotation:
        return slerp(v[k], v[k + 1], u)
    return v[k] + (v[k + 1] - v[k]) * u[:, None]
