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


def evaluate_channels(channels: list[Channel], t: np.ndarray) -> list[tuple[list[int], np.ndarray]]:
    """Many channels at times t : (T,) at once → [(indices into ``channels``, values (C, W, T))].

    The same values as :func:`evaluate` per channel, bit for bit, computed per group of
    channels that share an interpolation, a path and their key times (what exporters write: one
    key per frame on every channel of a clip), so one ``searchsorted`` and one pass of numpy over
    the group serve every channel in it. Values come component-major (C, W, T), W the width.
    """
    t = np.asarray(t, dtype=np.float64)
    out = []
    for members, values in channel_groups(channels):
        first = channels[members[0]]
        out.append(
            (members, _evaluate_group(first.interpolation, first.path == "rotation", first.times, values, t))
        )
    return out


def channel_groups(channels: list[Channel]) -> list[tuple[list[int], np.ndarray]]:
    """The groups :func:`evaluate_channels` evaluates together: [(indices into ``channels``, their
    values stacked (C, K, W) or (C, K, 3, W))], channels of one group sharing an interpolation, a
    path and their key times."""
    # channels keyed by what they share, their key times by their bytes: equal bytes are equal
    # times; equal times of other bytes (0.0 and -0.0) at most split a group, which evaluates the same.
    # Channels are first gathered by their times array's identity (one accessor that several
    # channels share, as exporters write a clip), then by their values' shape, and each times
    # array's bytes are read once.
    keys = [(ch.interpolation, ch.path, id(ch.times)) for ch in channels]
    firsts = dict.fromkeys(keys)  # in the order of their first channel
    if len(firsts) == 1:
        runs = [list(range(len(channels)))]
    else:
        runs = [[i for i, k in enumerate(keys) if k == key] for key in firsts]
    buckets: dict[tuple, list[int]] = {}
    for run in runs:
        shapes = [channels[i].values.shape[1:] for i in run]
        if len(set(shapes)) == 1:
            parts = [(shapes[0], run)]
        else:
            by_shape: dict[tuple, list[int]] = {}
            for i, shape in zip(run, shapes, strict=True):
                by_shape.setdefault(shape, []).append(i)
            parts = list(by_shape.items())
        first = channels[run[0]]
        times = first.times
        for shape, members in parts:
            key = (first.interpolation, first.path, shape, len(times), times.dtype.str, times.tobytes())
            buckets[key] = sorted(buckets[key] + members) if key in buckets else members
    groups = sorted(buckets.values(), key=lambda g: g[0])
    # a group's values share their shape (its key times' count, then the shape it was keyed by)
    return [(members, _stacked([channels[i].values for i in members])) for members in groups]


def _stacked(values: list[np.ndarray]) -> np.ndarray:
    """np.stack(values) of arrays of one shape, as one concatenation (half np.stack's time)."""
    shape = values[0].shape
    if not shape:
        return np.stack(values)
    return np.concatenate(values).reshape(len(values), *shape)


def _evaluate_group(interp: str, rotation: bool, times: np.ndarray, values: np.ndarray, t: np.ndarray):
    """Channels keyed at the same ``times``: values (C, K, W) (CUBICSPLINE (C, K, 3, W)) → (C, W, T)."""
    count = len(t)
    if len(times) == 1:
        v = values[:, 0, 1] if interp == "CUBICSPLINE" else values[:, 0]
        return np.repeat(v[:, :, None], count, axis=2)
    k, u, dt = _segments(times, t)
    if interp == "CUBICSPLINE":
        v = np.moveaxis(values, -1, 1)  # (C, W, K, 3)
        p0, p1 = v[:, :, k, 1], v[:, :, k + 1, 1]
        m0 = v[:, :, k, 2] * dt  # out-tangent of key k
        m1 = v[:, :, k + 1, 0] * dt  # in-tangent of key k+1
        u2, u3 = u * u, u * u * u
        out = (2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * m0 + (-2 * u3 + 3 * u2) * p1 + (u3 - u2) * m1
        return _normalize_rows(out) if rotation else out
    v = np.moveaxis(values, -1, 1)  # (C, W, K)
    if interp == "STEP":
        # The last key is reached exactly at its time, not before.
        idx = np.where(t >= times[-1], len(times) - 1, k)
        return v[:, :, idx]
    if rotation:
        return _slerp_keys(v, k, u)
    v0 = v[:, :, k]
    return v0 + (v[:, :, k + 1] - v0) * u


def _dot4(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Σ a_i b_i over axis 1 (4 components), summed in the order numpy's reduction over a last
    axis of 4 uses (((a0b0 + a1b1) + a2b2) + a3b3), so it rounds like ``np.sum(a * b, axis=-1)``."""
    return ((a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]) + a[:, 2] * b[:, 2]) + a[:, 3] * b[:, 3]


def _normalize_rows(q: np.ndarray) -> np.ndarray:
    """q : (C, 4, T) → unit quaternions along axis 1, as :func:`quat_normalize` (zero stays zero)."""
    n = np.sqrt(_dot4(q, q))
    return q / np.where(n > 0.0, n, 1.0)[:, None]


def _slerp_keys(v: np.ndarray, k: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Slerp between keys k and k+1 of quaternion keys v : (C, 4, K) at fractions u → (C, 4, T).

    The arc of each key interval (its angle, its sine, the sign that takes the short path) is
    computed once per interval, not once per frame; per frame remain the two sines of the blend.
    """
    q0, q1 = v[:, :, :-1], v[:, :, 1:]
    d = _dot4(q0, q1)  # (C, K-1)
    q1 = np.where((d < 0.0)[:, None], -q1, q1)
    theta = np.arccos(np.clip(np.abs(d), -1.0, 1.0))
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-9
    safe = np.where(near, 1.0, sin_theta)
    theta_k, safe_k = np.take(theta, k, axis=1), np.take(safe, k, axis=1)  # (C, T)
    a = np.multiply(1.0 - u, theta_k)
    np.sin(a, out=a)
    a /= safe_k
    b = np.multiply(u, theta_k)
    np.sin(b, out=b)
    b /= safe_k
    if near.any():
        near_k = np.take(near, k, axis=1)
        a = np.where(near_k, 1.0 - u, a)
        b = np.where(near_k, u, b)
    q = np.take(q0, k, axis=2)
    q *= a[:, None]
    q1 = np.take(q1, k, axis=2)
    q1 *= b[:, None]
    q += q1
    n = np.sqrt(_dot4(q, q))
    q /= np.where(n > 0.0, n, 1.0)[:, None]
    return q
