"""Fast gathers: the specification's skinners rearranged in memory, the same numbers bit for bit.

The skinners of :mod:`bonevat.decode.spec` are the specification, written for clarity. Those here
compute the same numbers, bit for bit (tests/test_fastdecode.py), faster (bench/bench_verify.py
measures them), for the same arguments: the same operations in the same order on the same dtype,
rearranged only in memory. Each bone's per-frame values are gathered once per (vertex, influence)
from a table of the bones' rows, every component is a contiguous (frames, influences, vertices)
array, vectors are handled component by component (no small trailing axes, no np.stack), and the
vertices go in blocks whose arrays stay in the CPU's cache. What is exact to rearrange: a gather
commutes with elementwise arithmetic (pivot + D(p) − p is formed per bone, then gathered), and a sum
over the influences is the left to right sum w0·m0 + w1·m1 + w2·m2 + w3·m3 that np.sum over that
axis and the shaders' loop do.
"""

from __future__ import annotations

from types import MappingProxyType

import numpy as np

from bonevat.decode.spec import _unit, skin_matrix, skin_vertex

#: Frames the fast skinners take at once, and the (frames × influences × vertices) elements of a
#: block's arrays (256 KiB of float32): a block's temporaries stay in the CPU's cache.
FAST_FRAMES = 8
FAST_ELEMENTS = 65536


def _fast(core):
    """A fast skinner with :func:`skin_lbs`' signature from ``core(positions, normals, bones,
    weights, texels (F, B, T, 4), pivots, block) → (F, V, 3) arrays``: the texels' leading axes are
    flattened into F frames (1 if none), taken FAST_FRAMES at a time, and given back their shape."""

    def skin(positions, normals, bones, weights, texels, pivots=None):
        lead = texels.shape[:-3]
        tx = texels.reshape((-1, *texels.shape[-3:]))
        block = max(256, FAST_ELEMENTS // max(min(len(tx), FAST_FRAMES) * bones.shape[1], 1))
        parts = [
            core(positions, normals, bones, weights, tx[f : f + FAST_FRAMES], pivots, block)
            for f in range(0, len(tx), FAST_FRAMES)
        ] or [(np.empty((0, len(positions), 3), texels.dtype),) * 2]  # no frames at all
        shape = (*lead, len(positions), 3)
        pos = np.concatenate([p for p, _ in parts]).reshape(shape)
        nrm = None if normals is None else np.concatenate([n for _, n in parts]).reshape(shape)
        return pos, nrm

    skin.__doc__ = core.__doc__
    return skin


def _bone_table(parts: list[np.ndarray]) -> np.ndarray:
    """Per-bone components (F, B) each → one contiguous row per component: (C, F · B)."""
    return np.ascontiguousarray(np.stack(parts).reshape(len(parts), -1))


class _Gather:
    """The components of a bone table (C, F · B) for (K, n) bone indices in every frame →
    (C, F, K, n): a contiguous (F, K, n) array per component, written into one buffer kept for the
    whole call. Bone indices are checked once, so the gathers can skip the check (mode="clip")."""

    def __init__(self, table: np.ndarray, frames: int, bones: np.ndarray, block: int):
        nb = table.shape[1] // frames
        if bones.size and (bones.min() < 0 or bones.max() >= nb):
            raise IndexError(f"bone indices must lie in [0, {nb})")
        self.table, self.frames = table, frames
        self.comps = np.empty((len(table), frames * bones.shape[1] * block), table.dtype)
        self.offsets = np.arange(frames)[:, None, None] * nb

    def __call__(self, bt: np.ndarray) -> np.ndarray:
        idx = (self.offsets + bt[None]).reshape(-1)
        comps = self.comps[:, : len(idx)]
        for row, out in zip(self.table, comps, strict=True):
            np.take(row, idx, out=out, mode="clip")
        return comps.reshape((len(comps), self.frames, *bt.shape))


def _cross3(ax, ay, az, bx, by, bz):
    """a × b by components: (ay bz − az by, az bx − ax bz, ax by − ay bx), as :func:`_cross`."""
    x = ay * bz
    x -= az * by
    y = az * bx
    y -= ax * bz
    z = ax * by
    z -= ay * bx
    return x, y, z


def _rotate3(qx, qy, qz, qw, vx, vy, vz):
    """:func:`quat_rotate` by components: t = 2 (q.xyz × v), v' = (v + w t) + q.xyz × t (in place
    where it can: a + b = b + a exactly, so w t + v is v + w t)."""
    t = _cross3(qx, qy, qz, vx, vy, vz)
    for c in t:
        c *= 2.0
    out = []
    for tc, vc, cc in zip(t, (vx, vy, vz), _cross3(qx, qy, qz, *t), strict=True):
        r = qw * tc
        r += vc
        r += cc
        out.append(r)
    return out


def _weighted_sum(w: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Σ_k w_k m_k over the influences, left to right as np.sum does: w (K, n) or (F, K, n),
    m (F, K, n) → (F, n)."""
    acc = w[..., 0, :] * m[:, 0]
    for k in range(1, m.shape[1]):
        acc += w[..., k, :] * m[:, k]
    return acc


def _blocks(n: int, block: int):
    return (slice(v0, min(n, v0 + block)) for v0 in range(0, n, block))


def _lbs_core(positions, normals, bones, weights, tx, pivots, block):
    """:func:`skin_lbs`, the same numbers, faster (see the module's head)."""
    dt = tx.dtype
    q = tx[:, :, 1, :]
    q = q / np.sqrt(np.sum(q * q, axis=-1, keepdims=True))
    piv = pivots.astype(dt)
    slots = np.zeros((tx.shape[1], 3), dt)  # texture slots past the pivots' (root motion) get 0:
    slots[: len(piv)] = piv[: tx.shape[1]]  # skinning never reads them (piv[bt] below checks)
    moved = slots + tx[:, :, 0, :3]  # p + (D(p) − p) per bone, as the spec adds them per influence
    table = _bone_table([q[..., i] for i in range(4)] + [moved[..., i] for i in range(3)] + [tx[:, :, 0, 3]])
    gather = _Gather(table, len(tx), bones, block)
    pos_in, w_in = positions.astype(dt), weights.astype(dt)
    nrm_in = None if normals is None else normals.astype(dt)
    pos = np.empty((len(tx), len(positions), 3), dt)
    nrm = None if normals is None else np.empty_like(pos)
    for vs in _blocks(len(positions), block):
        bt, w = bones[vs].T, w_in[vs].T  # (K, n)
        qx, qy, qz, qw, mx, my, mz, s = gather(bt)  # (F, K, n) each
        p = pos_in[vs]
        local = [p[:, i] - piv[bt, i] for i in range(3)]  # v − p, (K, n): the same in every frame
        rot = _rotate3(qx, qy, qz, qw, *local)
        for i, m in enumerate((mx, my, mz)):
            r = rot[i]
            r *= s  # s · rotate(q, v − p), then + (p + D(p) − p)
            r += m
            pos[:, vs, i] = _weighted_sum(w, r)
        if nrm is not None:
            n = nrm_in[vs]
            rot = _rotate3(qx, qy, qz, qw, n[:, 0], n[:, 1], n[:, 2])
            for i in range(3):
                nrm[:, vs, i] = _weighted_sum(w, rot[i])
    return pos, (None if nrm is None else _unit(nrm))


def _matrix_core(positions, normals, bones, weights, tx, pivots, block):
    """:func:`skin_matrix`, the same numbers, faster (see the module's head)."""
    dt = tx.dtype
    table = _bone_table([tx[:, :, i, j] for i in range(3) for j in range(4)])  # rows [A | D(p) − p]
    gather = _Gather(table, len(tx), bones, block)
    piv = pivots.astype(dt)
    pos_in, w_in = positions.astype(dt), weights.astype(dt)
    nrm_in = None if normals is None else normals.astype(dt)
    pos = np.empty((len(tx), len(positions), 3), dt)
    nrm = None if normals is None else np.empty_like(pos)
    for vs in _blocks(len(positions), block):
        bt, w = bones[vs].T, w_in[vs].T  # (K, n)
        m = gather(bt).reshape((3, 4, len(tx), *bt.shape))  # m[i, j] : (F, K, n)
        p = pos_in[vs]
        pb = [piv[bt, i] for i in range(3)]
        lx, ly, lz = (p[:, i] - pb[i] for i in range(3))  # v − p
        for i in range(3):  # row i of A (v − p), then + p, then + (D(p) − p)
            pos[:, vs, i] = _weighted_sum(w, m[i, 0] * lx + m[i, 1] * ly + m[i, 2] * lz + pb[i] + m[i, 3])
        if nrm is not None:
            n = nrm_in[vs]
            for i in range(3):
                nrm[:, vs, i] = _weighted_sum(w, m[i, 0] * n[:, 0] + m[i, 1] * n[:, 1] + m[i, 2] * n[:, 2])
    return pos, (None if nrm is None else _unit(nrm))


def _dqs_core(positions, normals, bones, weights, tx, pivots, block):
    """:func:`skin_dqs`, the same numbers, faster (see the module's head)."""
    dt = tx.dtype
    table = _bone_table([tx[:, :, i, j] for i in range(2) for j in range(4)])  # real, dual
    gather = _Gather(table, len(tx), bones, block)
    w_in = weights.astype(dt)
    br = np.empty((4, len(tx), len(positions)), dt)  # the blended real part by components
    bd = np.empty_like(br)  # and the dual part
    for vs in _blocks(len(positions), block):
        bt, w = bones[vs].T, w_in[vs].T  # (K, n)
        g = gather(bt)  # real xyzw, dual xyzw : (F, K, n) each
        dot = g[0] * g[0][:, :1] + g[1] * g[1][:, :1] + g[2] * g[2][:, :1] + g[3] * g[3][:, :1]
        ws = w * np.where(dot < 0, -1.0, 1.0).astype(dt)  # the antipodality fix
        for c in range(4):
            br[c, :, vs] = _weighted_sum(ws, g[c])
            bd[c, :, vs] = _weighted_sum(ws, g[4 + c])
    inv = 1.0 / np.sqrt(br[0] * br[0] + br[1] * br[1] + br[2] * br[2] + br[3] * br[3])
    br, bd = br * inv, bd * inv
    rv, dv = br[:3], bd[:3]
    cross = _cross3(*rv, *dv)
    p = positions.astype(dt)
    rot = _rotate3(*br, p[:, 0], p[:, 1], p[:, 2])
    pos = np.empty((len(tx), len(positions), 3), dt)
    for i in range(3):  # rotate(real, v) + 2 (w_r d − w_d r + r × d)
        pos[..., i] = rot[i] + 2.0 * (br[3] * dv[i] - bd[3] * rv[i] + cross[i])
    nrm = None
    if normals is not None:
        n = normals.astype(dt)
        nrm = np.stack(_rotate3(*br, n[:, 0], n[:, 1], n[:, 2]), axis=-1)
    return pos, nrm


skin_lbs_fast = _fast(_lbs_core)
_matrix_fast32 = _fast(_matrix_core)


def skin_matrix_fast(positions, normals, bones, weights, texels, pivots):
    """:func:`skin_matrix`, the same numbers, faster in float32. In float64 it is skin_matrix:
    numpy's float64 einsum sums a row's three products as (a0 + a2) + a1, where its float32 one,
    the shaders and the fast path go left to right, so only the spec itself gives its bits there
    (verify's float64 states stay the same to the last digit)."""
    if texels.dtype != np.float32:
        return skin_matrix(positions, normals, bones, weights, texels, pivots)
    return _matrix_fast32(positions, normals, bones, weights, texels, pivots)


skin_dqs_fast = _fast(_dqs_core)

#: The fast gathers by mode, equal to :data:`bonevat.decode.spec.SPEC_SKINNERS` bit for bit
#: (tests/test_fastdecode.py).
FAST_SKINNERS = MappingProxyType(
    {"lbs": skin_lbs_fast, "matrix": skin_matrix_fast, "dqs": skin_dqs_fast, "vertex": skin_vertex}
)
