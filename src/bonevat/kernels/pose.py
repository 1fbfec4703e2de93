"""A compiled rigid pose of a clip, from its keys to the deltas: :func:`bonevat.anim.rigid.rigid_pose`'s
numpy passes (LINEAR channels interpolated, the hierarchy composed level by level, the inverse binds
applied) as one loop over frames and, within a frame, over the nodes in hierarchy order, so a node's
parent is in cache and nothing but the outputs is written per frame.

The kernel performs, for every node and frame, the very float64 operations the numpy path performs
on whole levels (the same products, sums in the same order, the same libm sine, no fused
multiply-adds: numba compiles without fastmath), so its deltas, rotations and scales equal the numpy
path's bit for bit (tests/test_kernels_pose.py). It covers rigs whose inverse binds are σ · P
exactly (RigidPlan.m_ibm is None); the others keep the numpy path, which also measures the inverse
binds' departure.
"""

from __future__ import annotations

import numpy as np

from bonevat.jit import kernel

#: Frames posed together: their world transforms (17 floats per node and frame: 278 KiB for a
#: 128-node rig, within a core's L2 cache) stay in cache while the outputs are written, each bone's
#: along frames (the outputs' last axis) in runs of this many (bench library, 128 bones: 16 took
#: about 8% less time than 8, whose runs of 64 bytes straddle two cache lines of each output row).
FRAME_BLOCK = 16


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
def _pose(
    parent,
    rest_t,
    rest_q,
    rest_s,
    t_src,
    q_src,
    s_src,
    lt,
    lq,
    ls,
    has_scale,
    lerp_v,
    lerp_grp,
    slerp_keys,
    slerp_grp,
    seg_k,
    seg_u,
    bone_slot,
    q_ibm,
    has_q_ibm,
    sigma,
    t_ibm,
    scaled,
    matrices,
    comp,
    q_out,
    s_out,
    parts,
):  # pragma: no cover - compiled
    """Every bone's delta at every frame, from the clip's keys: each node's local (translation,
    rotation, scale) interpolated, composed down the hierarchy, times the inverse bind.

    parent (N,) each node's position in the plan order (−1 for a root; parents come first);
    rest_t (3, N), rest_q (4, N), rest_s (N,) the rest components; t_src, q_src (N,) where each
    node's local comes from: −1 its rest, −2 the arrays lt (3, N, F) / lq (4, N, F) (channels numpy
    evaluated), c ≥ 0 the LINEAR channel c: a lerp of lerp_v (C, K, 3) or a slerp of slerp_keys
    (C, K, 4) (by :func:`_arcs`), at the key interval seg_k[g, f] and fraction seg_u[g, f] of the
    channel's group g (lerp_grp, slerp_grp (C,)); s_src (N,) −1 rest, −2 ls (N, F) (used where ``has_scale``);
    bone_slot (B,) each bone's node; q_ibm (4, B), sigma (B,), t_ibm (3, B) the inverse binds'
    rotations, mean singular values and translations.
    → where ``matrices``: comp (4, 4, B, F), q_out (4, B, F), s_out (B, F) (written where ``scaled``);
    else parts (F, B, 8) alone, each bone-frame's translation, scale and rotation (each delta's
    linear part is R(q) · s exactly, so its matrix can be formed later from these:
    :attr:`bonevat.anim.rigid.RigidPose.comp`).

    Rounded as the numpy specification rounds (:func:`bonevat.anim.rigid._slerp_into`,
    :func:`bonevat.anim.curves._evaluate_group`'s lerp, :func:`bonevat.anim.rigid.rigid_pose_levels`)."""
    n_nodes = parent.shape[0]
    frames = q_out.shape[2] if matrices else parts.shape[0]
    slerp_per, slerp_near = _arcs(slerp_keys)
    block = FRAME_BLOCK
    w = np.empty((block, n_nodes, 17))  # per frame of the block and node: q (4), t (3), R (9), s
    loc = np.empty((block, n_nodes, 4))  # per frame of the block and node: its slerped local rotation
    for f0 in range(0, frames, block):
        nf = min(block, frames - f0)
        _slerps(f0, nf, loc, q_src, slerp_per, slerp_near, slerp_grp, seg_k, seg_u)
        for k in range(nf):
            _frame(
                f0 + k,
                k,
                w,
                loc,
                parent,
                rest_t,
                rest_q,
                rest_s,
                t_src,
                q_src,
                s_src,
                lt,
                lq,
                ls,
                has_scale,
                lerp_v,
                lerp_grp,
                seg_k,
                seg_u,
            )
        if matrices:
            _bones(
                f0, nf, w, bone_slot, q_ibm, has_q_ibm, sigma, t_ibm, has_scale, scaled, comp, q_out, s_out
            )
        else:
            _bone_parts(f0, nf, w, bone_slot, q_ibm, has_q_ibm, sigma, t_ibm, has_scale, scaled, parts)


@kernel
def _arcs(keys):  # pragma: no cover - compiled
    """Rotation keys (C, K, 4) → per (C, K − 1, 11): each key interval's q0 (4), q1 on q0's side (4),
    arc θ, 1 / sin θ and sin θ; near (C, K − 1) where sin θ < 1e-9 (then a lerp). Rounded as
    :func:`bonevat.anim.rigid._slerp_into` rounds them."""
    chans, intervals = keys.shape[0], max(keys.shape[1] - 1, 0)
    per = np.empty((chans, intervals, 11))
    near = np.empty((chans, intervals), dtype=np.bool_)
    for c in range(chans):
        for i in range(intervals):
            a0, a1, a2, a3 = keys[c, i, 0], keys[c, i, 1], keys[c, i, 2], keys[c, i, 3]
            b0, b1, b2, b3 = keys[c, i + 1, 0], keys[c, i + 1, 1], keys[c, i + 1, 2], keys[c, i + 1, 3]
            d = ((a0 * b0 + a1 * b1) + a2 * b2) + a3 * b3
            if d < 0.0:
                b0, b1, b2, b3 = -b0, -b1, -b2, -b3
            theta = np.arccos(min(max(abs(d), -1.0), 1.0))
            sin_theta = np.sin(theta)
            close = sin_theta < 1e-9
            per[c, i, 0], per[c, i, 1], per[c, i, 2], per[c, i, 3] = a0, a1, a2, a3
            per[c, i, 4], per[c, i, 5], per[c, i, 6], per[c, i, 7] = b0, b1, b2, b3
            per[c, i, 8] = theta
            per[c, i, 9] = 1.0 / (1.0 if close else sin_theta)
            per[c, i, 10] = sin_theta
            near[c, i] = close
    return per, near


@kernel(inline="always")
def _slerps(f0, nf, loc, q_src, slerp_per, slerp_near, slerp_grp, seg_k, seg_u):  # pragma: no cover
    """loc[k, n] (block, N, 4) = the local rotation of every node n whose rotation is a LINEAR channel
    at frame f0 + k of the block, for the block's nf frames: each frame's slerp apart from the
    hierarchy, so that the frames' sines and square roots overlap (rounded as :func:`_frame` would
    round them in place)."""
    for n in range(q_src.shape[0]):
        src = q_src[n]
        if src < 0:
            continue
        for k in range(nf):
            f = f0 + k
            g = slerp_grp[src]
            i = seg_k[g, f]
            uf = seg_u[g, f]
            if slerp_near[src, i]:
                a, b = 1.0 - uf, uf
            elif uf == 0.0:  # on key i: θ (1 − 0) is θ, sin(θ · 0) is 0, exactly, so no sine is taken
                a, b = slerp_per[src, i, 10] * slerp_per[src, i, 9], 0.0 * slerp_per[src, i, 9]
            elif uf == 1.0:  # on key i + 1, likewise
                a, b = 0.0 * slerp_per[src, i, 9], slerp_per[src, i, 10] * slerp_per[src, i, 9]
            else:
                a = np.sin(slerp_per[src, i, 8] * (1.0 - uf)) * slerp_per[src, i, 9]
                b = np.sin(slerp_per[src, i, 8] * uf) * slerp_per[src, i, 9]
            x0 = slerp_per[src, i, 0] * a + slerp_per[src, i, 4] * b
            x1 = slerp_per[src, i, 1] * a + slerp_per[src, i, 5] * b
            x2 = slerp_per[src, i, 2] * a + slerp_per[src, i, 6] * b
            x3 = slerp_per[src, i, 3] * a + slerp_per[src, i, 7] * b
            nrm = np.sqrt(((x0 * x0 + x1 * x1) + x2 * x2) + x3 * x3)
            if nrm == 0.0:
                nrm = 1.0
            nrm = 1.0 / nrm
            loc[k, n, 0], loc[k, n, 1] = x0 * nrm, x1 * nrm
            loc[k, n, 2], loc[k, n, 3] = x2 * nrm, x3 * nrm


@kernel(inline="always")
def _frame(
    f,
    k,
    w,
    loc,
    parent,
    rest_t,
    rest_q,
    rest_s,
    t_src,
    q_src,
    s_src,
    lt,
    lq,
    ls,
    has_scale,
    lerp_v,
    lerp_grp,
    seg_k,
    seg_u,
):  # pragma: no cover - compiled
    """w[k] (N, 17) = every node's world q, t, R and s at frame f (see :func:`_pose`), the slerped
    local rotations read from loc[k] (:func:`_slerps`); no array views in the loop (each would
    count references)."""
    n_nodes = parent.shape[0]
    for n in range(n_nodes):
        # the local rotation
        src = q_src[n]
        if src == -1:
            b0, b1, b2, b3 = rest_q[0, n], rest_q[1, n], rest_q[2, n], rest_q[3, n]
        elif src == -2:
            b0, b1, b2, b3 = lq[0, n, f], lq[1, n, f], lq[2, n, f], lq[3, n, f]
        else:
            b0, b1, b2, b3 = loc[k, n, 0], loc[k, n, 1], loc[k, n, 2], loc[k, n, 3]
        # the local translation
        src = t_src[n]
        if src == -1:
            v0, v1, v2 = rest_t[0, n], rest_t[1, n], rest_t[2, n]
        elif src == -2:
            v0, v1, v2 = lt[0, n, f], lt[1, n, f], lt[2, n, f]
        else:
            g = lerp_grp[src]
            i = seg_k[g, f]
            uf = seg_u[g, f]
            v0 = lerp_v[src, i, 0] + (lerp_v[src, i + 1, 0] - lerp_v[src, i, 0]) * uf
            v1 = lerp_v[src, i, 1] + (lerp_v[src, i + 1, 1] - lerp_v[src, i, 1]) * uf
            v2 = lerp_v[src, i, 2] + (lerp_v[src, i + 1, 2] - lerp_v[src, i, 2]) * uf
        ls_n = 1.0
        if has_scale:
            ls_n = rest_s[n] if s_src[n] == -1 else ls[n, f]
        p = parent[n]
        if p < 0:
            q0, q1, q2, q3 = b0, b1, b2, b3
            t0, t1, t2 = v0, v1, v2
            s = ls_n
        else:
            q0, q1, q2, q3 = _qmul(w[k, p, 0], w[k, p, 1], w[k, p, 2], w[k, p, 3], b0, b1, b2, b3)
            # R_parent t_local (_matvec_into's order), scaled by the parent, then moved
            t0 = (w[k, p, 7] * v0 + w[k, p, 8] * v1) + w[k, p, 9] * v2
            t1 = (w[k, p, 10] * v0 + w[k, p, 11] * v1) + w[k, p, 12] * v2
            t2 = (w[k, p, 13] * v0 + w[k, p, 14] * v1) + w[k, p, 15] * v2
            if has_scale:
                gs = w[k, p, 16]
                t0, t1, t2 = t0 * gs, t1 * gs, t2 * gs
                s = gs * ls_n
            else:
                s = 1.0
            t0, t1, t2 = t0 + w[k, p, 4], t1 + w[k, p, 5], t2 + w[k, p, 6]
        r0, r1, r2, r3, r4, r5, r6, r7, r8 = _rotation(q0, q1, q2, q3)
        w[k, n, 0], w[k, n, 1], w[k, n, 2], w[k, n, 3] = q0, q1, q2, q3
        w[k, n, 4], w[k, n, 5], w[k, n, 6] = t0, t1, t2
        w[k, n, 7], w[k, n, 8], w[k, n, 9], w[k, n, 10], w[k, n, 11] = r0, r1, r2, r3, r4
        w[k, n, 12], w[k, n, 13], w[k, n, 14], w[k, n, 15], w[k, n, 16] = r5, r6, r7, r8, s


@kernel(inline="always")
def _bones(
    f0, nf, w, bone_slot, q_ibm, has_q_ibm, sigma, t_ibm, has_scale, scaled, comp, q_out, s_out
):  # pragma: no cover - compiled
    """The outputs of frames f0 … f0 + nf − 1 from their world transforms w (block, N, 17), bone by
    bone, each output written along frames (see :func:`_pose`)."""
    for bone in range(bone_slot.shape[0]):
        slot = bone_slot[bone]
        for k in range(nf):
            f = f0 + k
            i0, i1, i2 = t_ibm[0, bone], t_ibm[1, bone], t_ibm[2, bone]
            m0 = (w[k, slot, 7] * i0 + w[k, slot, 8] * i1) + w[k, slot, 9] * i2
            m1 = (w[k, slot, 10] * i0 + w[k, slot, 11] * i1) + w[k, slot, 12] * i2
            m2 = (w[k, slot, 13] * i0 + w[k, slot, 14] * i1) + w[k, slot, 15] * i2
            if has_scale:
                m0, m1, m2 = m0 * w[k, slot, 16], m1 * w[k, slot, 16], m2 * w[k, slot, 16]
            comp[0, 3, bone, f] = m0 + w[k, slot, 4]
            comp[1, 3, bone, f] = m1 + w[k, slot, 5]
            comp[2, 3, bone, f] = m2 + w[k, slot, 6]
            if has_q_ibm:
                d0, d1, d2, d3 = _qmul(
                    w[k, slot, 0],
                    w[k, slot, 1],
                    w[k, slot, 2],
                    w[k, slot, 3],
                    q_ibm[0, bone],
                    q_ibm[1, bone],
                    q_ibm[2, bone],
                    q_ibm[3, bone],
                )
                r0, r1, r2, r3, r4, r5, r6, r7, r8 = _rotation(d0, d1, d2, d3)
            else:
                d0, d1, d2, d3 = w[k, slot, 0], w[k, slot, 1], w[k, slot, 2], w[k, slot, 3]
                r0, r1, r2, r3, r4 = (
                    w[k, slot, 7],
                    w[k, slot, 8],
                    w[k, slot, 9],
                    w[k, slot, 10],
                    w[k, slot, 11],
                )
                r5, r6, r7, r8 = w[k, slot, 12], w[k, slot, 13], w[k, slot, 14], w[k, slot, 15]
            q_out[0, bone, f] = d0
            q_out[1, bone, f] = d1
            q_out[2, bone, f] = d2
            q_out[3, bone, f] = d3
            if scaled:
                ds = w[k, slot, 16] * sigma[bone] if has_scale else sigma[bone]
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
            comp[3, 0, bone, f] = 0.0
            comp[3, 1, bone, f] = 0.0
            comp[3, 2, bone, f] = 0.0
            comp[3, 3, bone, f] = 1.0


@kernel(inline="always")
def _bone_parts(
    f0, nf, w, bone_slot, q_ibm, has_q_ibm, sigma, t_ibm, has_scale, scaled, parts
):  # pragma: no cover - compiled
    """:func:`_bones` without the matrices: frames f0 … f0 + nf − 1 into parts (F, B, 8) (each bone-frame's
    translation, scale (1 where not ``scaled``), rotation), frame by frame, each frame's bones in
    order (one run of 64-byte records), the same values rounded as :func:`_bones` rounds them."""
    for k in range(nf):
        f = f0 + k
        for bone in range(bone_slot.shape[0]):
            slot = bone_slot[bone]
            i0, i1, i2 = t_ibm[0, bone], t_ibm[1, bone], t_ibm[2, bone]
            m0 = (w[k, slot, 7] * i0 + w[k, slot, 8] * i1) + w[k, slot, 9] * i2
            m1 = (w[k, slot, 10] * i0 + w[k, slot, 11] * i1) + w[k, slot, 12] * i2
            m2 = (w[k, slot, 13] * i0 + w[k, slot, 14] * i1) + w[k, slot, 15] * i2
            if has_scale:
                m0, m1, m2 = m0 * w[k, slot, 16], m1 * w[k, slot, 16], m2 * w[k, slot, 16]
            parts[f, bone, 0] = m0 + w[k, slot, 4]
            parts[f, bone, 1] = m1 + w[k, slot, 5]
            parts[f, bone, 2] = m2 + w[k, slot, 6]
            ds = 1.0
            if scaled:
                ds = w[k, slot, 16] * sigma[bone] if has_scale else sigma[bone]
            parts[f, bone, 3] = ds
            if has_q_ibm:
                d0, d1, d2, d3 = _qmul(
                    w[k, slot, 0],
                    w[k, slot, 1],
                    w[k, slot, 2],
                    w[k, slot, 3],
                    q_ibm[0, bone],
                    q_ibm[1, bone],
                    q_ibm[2, bone],
                    q_ibm[3, bone],
                )
            else:
                d0, d1, d2, d3 = w[k, slot, 0], w[k, slot, 1], w[k, slot, 2], w[k, slot, 3]
            parts[f, bone, 4] = d0
            parts[f, bone, 5] = d1
            parts[f, bone, 6] = d2
            parts[f, bone, 7] = d3


def compose_clip(rp, inputs: dict, bones: int, count: int, matrices: bool = True):
    """(comp (4, 4, B, F) or None, t (3, B, F), q (4, B, F), s (B, F) or a broadcast 1, parts (F, B, 8)
    or None) of the plan ``rp`` (a :class:`bonevat.anim.rigid.RigidPlan` with m_ibm None) at
    ``count`` frames, from a clip's locals as :func:`bonevat.anim.rigid.kernel_locals` prepares
    them. matrices : False leaves the deltas' matrices out (comp None): t, q and s are then views of
    one frame-major array, parts (s ones where the pose is unscaled); else parts is None."""
    parent, bone_slot = rp.kernel_links
    has_scale = inputs["has_scale"]
    scaled = has_scale or bool(np.any(rp.sigma != 1.0))
    if matrices:
        comp = np.empty((4, 4, bones, count))
        q_out = np.empty((4, bones, count))
        s_out = np.empty((bones, count)) if scaled else np.empty((0, 0))
        parts = np.empty((0, 0, 8))
    else:
        comp, q_out, s_out = np.empty((4, 4, 0, 0)), np.empty((4, 0, 0)), np.empty((0, 0))
        parts = np.empty((count, bones, 8))
    has_q = rp.q_ibm is not None
    _pose(
        parent,
        rp.kernel_rest[0],
        rp.kernel_rest[1],
        rp.kernel_rest[2],
        inputs["t_src"],
        inputs["q_src"],
        inputs["s_src"],
        inputs["lt"],
        inputs["lq"],
        inputs["ls"],
        has_scale,
        inputs["lerp_v"],
        inputs["lerp_grp"],
        inputs["slerp_keys"],
        inputs["slerp_grp"],
        inputs["seg_k"],
        inputs["seg_u"],
        bone_slot,
        rp.kernel_ibm[0],
        has_q,
        rp.kernel_ibm[1],
        rp.kernel_ibm[2],
        scaled,
        matrices,
        comp,
        q_out,
        s_out,
        parts,
    )
    if not matrices:
        view = parts.transpose(2, 1, 0)  # (8, B, F)
        return None, view[:3], view[4:], view[3], parts
    return comp, comp[:3, 3], q_out, (s_out if scaled else np.broadcast_to(1.0, (bones, count))), None
