"""A compiled composition of rigid poses down the hierarchy: :func:`bonevat.anim.rigid.rigid_pose`'s
level-by-level numpy passes as one loop over frames and nodes.

The kernel performs, for every node and frame, the very float64 operations the numpy path performs
on whole levels (the same products, sums in the same order, no fused multiply-adds: numba compiles
without fastmath), so its deltas, rotations and scales equal the numpy path's bit for bit
(tests/test_kernels_pose.py). It covers rigs whose inverse binds are σ · P exactly (RigidPlan.m_ibm is
None); the others keep the numpy path, which also measures the inverse binds' departure.
"""

from __future__ import annotations

import numpy as np

from bonevat.jit import kernel

#: Frames composed together: each node's world transforms for a block of frames stay in cache,
#: and the outputs are written along frames (their last axis).
FRAME_BLOCK = 64


@kernel
def _rotation(x, y, z, w):
    """R(x, y, z, w) row by row, rounded as :func:`bonevat.anim.rigid._qmatrix_into` rounds it."""
    tx, ty, tz = x + x, y + y, z + z
    xx, yy, zz = x * tx, y * ty, z * tz
    xy, xz, yz = x * ty, x * tz, y * tz
    wx, wy, wz = w * tx, w * ty, w * tz
    return (
        1.0 - (yy + zz),
        xy - wz,
        xz + wy,
        xy + wz,
        1.0 - (xx + zz),
        yz - wx,
        xz - wy,
        yz + wx,
        1.0 - (xx + yy),
    )


@kernel
def _qmul(a0, a1, a2, a3, b0, b1, b2, b3):
    """a ⊗ b, each component summed as :func:`bonevat.anim.rigid._qmul_into` sums it."""
    return (
        ((a3 * b0 + a0 * b3) + a1 * b2) - a2 * b1,
        ((a3 * b1 - a0 * b2) + a1 * b3) + a2 * b0,
        ((a3 * b2 + a0 * b1) - a1 * b0) + a2 * b3,
        ((a3 * b3 - a0 * b0) - a1 * b1) - a2 * b2,
    )


@kernel
def _compose(
    parent, lt, lq, ls, has_scale, bone_slot, q_ibm, has_q_ibm, sigma, t_ibm, scaled, comp, q_out, s_out
):
    """parent (N,) each node's position in the plan order (−1 for a root; parents come first);
    lt (3, N, Tt), lq (4, N, Tq), ls (N, Ts) local translations, unit rotations and uniform scales
    (each T the frame count or 1); bone_slot (B,) each bone's node; q_ibm (4, B), sigma (B,),
    t_ibm (3, B) the inverse binds' rotations, mean singular values and translations.
    → comp (4, 4, B, F), q_out (4, B, F), s_out (B, F) (written where ``scaled``)."""
    n_nodes = parent.shape[0]
    frames = comp.shape[3]
    block = FRAME_BLOCK
    w = np.empty((n_nodes, 17, block))  # per node and frame: q (4), t (3), R (9), s
    for f0 in range(0, frames, block):
        nf = min(block, frames - f0)
        for n in range(n_nodes):
            p = parent[n]
            wn = w[n]
            for k in range(nf):
                f = f0 + k
                ft, fq, fs = min(f, lt.shape[2] - 1), min(f, lq.shape[2] - 1), min(f, ls.shape[1] - 1)
                b0, b1, b2, b3 = lq[0, n, fq], lq[1, n, fq], lq[2, n, fq], lq[3, n, fq]
                v0, v1, v2 = lt[0, n, ft], lt[1, n, ft], lt[2, n, ft]
                if p < 0:
                    q0, q1, q2, q3 = b0, b1, b2, b3
                    t0, t1, t2 = v0, v1, v2
                    s = ls[n, fs] if has_scale else 1.0
                else:
                    wp = w[p]
                    q0, q1, q2, q3 = _qmul(wp[0, k], wp[1, k], wp[2, k], wp[3, k], b0, b1, b2, b3)
                    # R_parent t_local (_matvec_into's order), scaled by the parent, then moved
                    t0 = (wp[7, k] * v0 + wp[8, k] * v1) + wp[9, k] * v2
                    t1 = (wp[10, k] * v0 + wp[11, k] * v1) + wp[12, k] * v2
                    t2 = (wp[13, k] * v0 + wp[14, k] * v1) + wp[15, k] * v2
                    if has_scale:
                        gs = wp[16, k]
                        t0, t1, t2 = t0 * gs, t1 * gs, t2 * gs
                        s = gs * ls[n, fs]
                    else:
                        s = 1.0
                    t0, t1, t2 = t0 + wp[4, k], t1 + wp[5, k], t2 + wp[6, k]
                r = _rotation(q0, q1, q2, q3)
                wn[0, k], wn[1, k], wn[2, k], wn[3, k] = q0, q1, q2, q3
                wn[4, k], wn[5, k], wn[6, k] = t0, t1, t2
                for i in range(9):
                    wn[7 + i, k] = r[i]
                wn[16, k] = s
        for bone in range(bone_slot.shape[0]):
            wn = w[bone_slot[bone]]
            i0, i1, i2 = t_ibm[0, bone], t_ibm[1, bone], t_ibm[2, bone]
            for k in range(nf):
                f = f0 + k
                m0 = (wn[7, k] * i0 + wn[8, k] * i1) + wn[9, k] * i2
                m1 = (wn[10, k] * i0 + wn[11, k] * i1) + wn[12, k] * i2
                m2 = (wn[13, k] * i0 + wn[14, k] * i1) + wn[15, k] * i2
                if has_scale:
                    m0, m1, m2 = m0 * wn[16, k], m1 * wn[16, k], m2 * wn[16, k]
                comp[0, 3, bone, f] = m0 + wn[4, k]
                comp[1, 3, bone, f] = m1 + wn[5, k]
                comp[2, 3, bone, f] = m2 + wn[6, k]
                a0, a1, a2, a3 = wn[0, k], wn[1, k], wn[2, k], wn[3, k]
                if has_q_ibm:
                    d = _qmul(a0, a1, a2, a3, q_ibm[0, bone], q_ibm[1, bone], q_ibm[2, bone], q_ibm[3, bone])
                    r = _rotation(d[0], d[1], d[2], d[3])
                else:
                    d = (a0, a1, a2, a3)
                    r = (
                        wn[7, k],
                        wn[8, k],
                        wn[9, k],
                        wn[10, k],
                        wn[11, k],
                        wn[12, k],
                        wn[13, k],
                        wn[14, k],
                        wn[15, k],
                    )
                for i in range(4):
                    q_out[i, bone, f] = d[i]
                if scaled:
                    ds = wn[16, k] * sigma[bone] if has_scale else sigma[bone]
                    s_out[bone, f] = ds
                    for i in range(9):
                        comp[i // 3, i % 3, bone, f] = r[i] * ds
                else:
                    for i in range(9):
                        comp[i // 3, i % 3, bone, f] = r[i]


def compose(rp, lt, lq, ls, bones: int, count: int):
    """(comp (4, 4, B, F), q (4, B, F), s (B, F) or None-scaled broadcast) of the plan ``rp``
    (a :class:`bonevat.anim.rigid.RigidPlan` with m_ibm None) from its nodes' locals (as
    :func:`bonevat.anim.rigid._locals` gives them)."""
    parent, bone_slot = rp.kernel_links
    comp = np.empty((4, 4, bones, count))
    comp[3] = np.array([0.0, 0.0, 0.0, 1.0])[:, None, None]
    q_out = np.empty((4, bones, count))
    scaled = ls is not None or rp.rest_s is not None or bool(np.any(rp.sigma != 1.0))
    s_out = np.empty((bones, count)) if scaled else np.empty((0, 0))
    has_q = rp.q_ibm is not None
    q_ibm = rp.q_ibm[:, :, 0] if has_q else np.zeros((4, 1))
    _compose(
        parent,
        lt,
        lq,
        ls if ls is not None else np.ones((1, 1)),
        ls is not None,
        bone_slot,
        np.ascontiguousarray(q_ibm),
        has_q,
        np.ascontiguousarray(rp.sigma[:, 0]),
        np.ascontiguousarray(rp.t_ibm[:, :, 0]),
        scaled,
        comp,
        q_out,
        s_out,
    )
    return comp, q_out, (s_out if scaled else np.broadcast_to(1.0, (bones, count)))
