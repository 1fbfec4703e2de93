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


@kernel(inline="always")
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


@kernel(inline="always")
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
    lt (3, N, F), lq (4, N, F), ls (N, F) local translations, unit rotations and uniform scales
    (contiguous, every frame: :func:`compose` broadcasts a constant one; then each loop over frames
    reads and writes along its rows, without a branch); bone_slot (B,) each bone's node; q_ibm (4, B),
    sigma (B,),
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
            wp = w[max(p, 0)]  # the parent's (unused for a root)
            if p < 0:
                for k in range(nf):
                    f = f0 + k
                    wn[0, k], wn[1, k], wn[2, k], wn[3, k] = (
                        lq[0, n, f],
                        lq[1, n, f],
                        lq[2, n, f],
                        lq[3, n, f],
                    )
                    wn[4, k], wn[5, k], wn[6, k] = lt[0, n, f], lt[1, n, f], lt[2, n, f]
                    wn[16, k] = ls[n, f] if has_scale else 1.0
            else:
                for k in range(nf):
                    f = f0 + k
                    b0, b1, b2, b3 = lq[0, n, f], lq[1, n, f], lq[2, n, f], lq[3, n, f]
                    v0, v1, v2 = lt[0, n, f], lt[1, n, f], lt[2, n, f]
                    q0, q1, q2, q3 = _qmul(wp[0, k], wp[1, k], wp[2, k], wp[3, k], b0, b1, b2, b3)
                    # R_parent t_local (_matvec_into's order), scaled by the parent, then moved
                    t0 = (wp[7, k] * v0 + wp[8, k] * v1) + wp[9, k] * v2
                    t1 = (wp[10, k] * v0 + wp[11, k] * v1) + wp[12, k] * v2
                    t2 = (wp[13, k] * v0 + wp[14, k] * v1) + wp[15, k] * v2
                    if has_scale:
                        gs = wp[16, k]
                        t0, t1, t2 = t0 * gs, t1 * gs, t2 * gs
                        s = gs * ls[n, f]
                    else:
                        s = 1.0
                    wn[0, k], wn[1, k], wn[2, k], wn[3, k] = q0, q1, q2, q3
                    wn[4, k], wn[5, k], wn[6, k] = t0 + wp[4, k], t1 + wp[5, k], t2 + wp[6, k]
                    wn[16, k] = s
            for k in range(nf):
                r0, r1, r2, r3, r4, r5, r6, r7, r8 = _rotation(wn[0, k], wn[1, k], wn[2, k], wn[3, k])
                wn[7, k], wn[8, k], wn[9, k], wn[10, k], wn[11, k] = r0, r1, r2, r3, r4
                wn[12, k], wn[13, k], wn[14, k], wn[15, k] = r5, r6, r7, r8
        for bone in range(bone_slot.shape[0]):
            wn = w[bone_slot[bone]]
            i0, i1, i2 = t_ibm[0, bone], t_ibm[1, bone], t_ibm[2, bone]
            c0, c1, c2 = q_ibm[0, bone], q_ibm[1, bone], q_ibm[2, bone]
            c3 = q_ibm[3, bone]
            sb = sigma[bone]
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
                if has_q_ibm:
                    d0, d1, d2, d3 = _qmul(wn[0, k], wn[1, k], wn[2, k], wn[3, k], c0, c1, c2, c3)
                    r0, r1, r2, r3, r4, r5, r6, r7, r8 = _rotation(d0, d1, d2, d3)
                else:
                    d0, d1, d2, d3 = wn[0, k], wn[1, k], wn[2, k], wn[3, k]
                    r0, r1, r2, r3, r4 = wn[7, k], wn[8, k], wn[9, k], wn[10, k], wn[11, k]
                    r5, r6, r7, r8 = wn[12, k], wn[13, k], wn[14, k], wn[15, k]
                q_out[0, bone, f] = d0
                q_out[1, bone, f] = d1
                q_out[2, bone, f] = d2
                q_out[3, bone, f] = d3
                if scaled:
                    ds = wn[16, k] * sb if has_scale else sb
                    s_out[bone, f] = ds
                    r0, r1, r2, r3, r4, r5, r6, r7, r8 = (
                        r0 * ds,
                        r1 * ds,
                        r2 * ds,
                        r3 * ds,
                        r4 * ds,
                        r5 * ds,
                        r6 * ds,
                        r7 * ds,
                        r8 * ds,
                    )
                comp[0, 0, bone, f] = r0
                comp[0, 1, bone, f] = r1
                comp[0, 2, bone, f] = r2
                comp[1, 0, bone, f] = r3
                comp[1, 1, bone, f] = r4
                comp[1, 2, bone, f] = r5
                comp[2, 0, bone, f] = r6
                comp[2, 1, bone, f] = r7
                comp[2, 2, bone, f] = r8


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

    def frames(a):  # a (…, T) with T the frame count or 1 → (…, count), contiguous
        return np.ascontiguousarray(np.broadcast_to(a, (*a.shape[:-1], count)))

    _compose(
        parent,
        frames(lt),
        frames(lq),
        frames(ls) if ls is not None else np.ones((1, 1)),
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


@kernel
def _slerp(per, near, k, u, slots, out):  # pragma: no cover - compiled
    """out[:, slots[c], f] = the slerp of channel c at frame f, from its key interval k[f] at
    fraction u[f]: per (10, C, K − 1) each interval's q0 (4), q1 on q0's side (4), arc θ and 1 / sin θ,
    near (C, K − 1) where sin θ < 1e-9 (then the lerp). Rounded as
    :func:`bonevat.anim.rigid._slerp_into` rounds it."""
    for c in range(per.shape[1]):
        s = slots[c]
        for f in range(k.shape[0]):
            i = k[f]
            uf = u[f]
            if near[c, i]:
                a, b = 1.0 - uf, uf
            else:
                theta, inv = per[8, c, i], per[9, c, i]
                a = np.sin(theta * (1.0 - uf)) * inv
                b = np.sin(theta * uf) * inv
            x0 = per[0, c, i] * a + per[4, c, i] * b
            x1 = per[1, c, i] * a + per[5, c, i] * b
            x2 = per[2, c, i] * a + per[6, c, i] * b
            x3 = per[3, c, i] * a + per[7, c, i] * b
            g = np.sqrt(((x0 * x0 + x1 * x1) + x2 * x2) + x3 * x3)
            if g == 0.0:
                g = 1.0
            g = 1.0 / g
            out[0, s, f], out[1, s, f], out[2, s, f], out[3, s, f] = x0 * g, x1 * g, x2 * g, x3 * g


def slerp_into(out: np.ndarray, slots: np.ndarray, values: np.ndarray, times: np.ndarray, t: np.ndarray):
    """out[:, slots] (4, C, T) = the LINEAR rotation channels ``values`` (C, K, 4) keyed at ``times``
    at t (T,): :func:`bonevat.anim.rigid._slerp_into` (the same arcs per key interval, the same
    roundings per frame), written in place through ``slots`` (C,) positions in out's axis 1."""
    from bonevat.anim.curves import _segments

    k, u, _ = _segments(times, t)
    v = np.moveaxis(values, -1, 0)  # (4, C, K)
    q0, q1 = v[:, :, :-1], v[:, :, 1:]
    d = ((q0[0] * q1[0] + q0[1] * q1[1]) + q0[2] * q1[2]) + q0[3] * q1[3]
    q1 = np.where(d < 0.0, -q1, q1)
    theta = np.arccos(np.clip(np.abs(d), -1.0, 1.0))
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-9
    per = np.empty((10, values.shape[0], len(times) - 1))
    per[:4], per[4:8], per[8], per[9] = q0, q1, theta, 1.0 / np.where(near, 1.0, sin_theta)
    _slerp(per, near, np.ascontiguousarray(k, np.int64), np.ascontiguousarray(u, np.float64), slots, out)
