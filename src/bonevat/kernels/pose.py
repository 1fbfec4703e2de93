"""A compiled rigid pose of a clip, from its keys to the deltas: :func:`bonevat.anim.rigid.rigid_pose`'s
numpy passes (LINEAR channels interpolated, the hierarchy composed level by level, the inverse binds
applied) as one loop over blocks of frames and, within a block, over the nodes in hierarchy order,
each node's work a loop over the block's frames (vectorised by LLVM where no sine is taken), so a
node's parent is in cache and nothing but the outputs is written per block.

The kernel performs, for every node and frame, the very float64 operations the numpy path performs
on whole levels (the same products, sums in the same order, the same libm sine, no fused
multiply-adds: numba compiles without fastmath; vector lanes round as scalars do), so its deltas,
rotations and scales equal the numpy path's bit for bit (tests/test_kernels_pose.py). It covers rigs
whose inverse binds are σ · P exactly (RigidPlan.m_ibm is None); the others keep the numpy path,
which also measures the inverse binds' departure.
"""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np

from bonevat.jit import kernel

#: Frames posed together. A block's world transforms are laid out frames innermost, (nodes, 17, block),
#: so that each node's composition, rotation matrix and slerp normalisation are loops over the block's
#: frames, whose lanes LLVM vectorises (independent lanes: the same IEEE operations, the same bits); the
#: sines stay libm's, one frame at a time. 64 frames amortise the vectorised loops' run-time overlap
#: checks of a node's row against its parent's (bench library, 128 bones: 16 and 32 measured no faster
#: than the frame-by-frame kernel before; 1.1 MiB of world transforms for a 129-node rig).
FRAME_BLOCK = 64

#: LLVM's cost budget for a vectorised loop's run-time overlap checks (its option
#: ``-vectorize-memory-check-threshold``, 128 by default in LLVM 22, llvmlite 0.50's): a node's
#: composition reads 21 rows and writes 8, more pairs than the default allows, so LLVM would keep it
#: scalar ("too many memory checks needed" in its loop-vectorize remarks). Raised for the pose kernel's
#: first call in a process (where it compiles, on a cache miss, or loads) and put back after, so that
#: no other kernel's code depends on which compiled first (setting it costs about 85 µs, too much for
#: every clip); it changes which loops are vectorised, never an operation's rounding.
MEMORY_CHECK_BUDGET = 100_000
LLVM_MEMORY_CHECK_DEFAULT = 128
_first_call = [True]


@contextmanager
def _overlap_checks_allowed():
    """LLVM's overlap-check budget at :data:`MEMORY_CHECK_BUDGET` within the pose kernel's first call,
    its default after."""
    if not _first_call[0]:
        yield
        return
    import llvmlite.binding as llvm

    llvm.set_option("bonevat", f"-vectorize-memory-check-threshold={MEMORY_CHECK_BUDGET}")
    try:
        yield
    finally:
        _first_call[0] = False
        llvm.set_option("bonevat", f"-vectorize-memory-check-threshold={LLVM_MEMORY_CHECK_DEFAULT}")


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

    Each block of :data:`FRAME_BLOCK` frames is posed node by node in hierarchy order: the node's
    locals along the block's frames (:func:`_locals_block`), then its world transform from its
    parent's (:func:`_compose_block`), then every bone's outputs (:func:`_bones`, :func:`_bone_parts`).
    Rounded as the numpy specification rounds (:func:`bonevat.anim.rigid._slerp_into`,
    :func:`bonevat.anim.curves._evaluate_group`'s lerp, :func:`bonevat.anim.rigid.rigid_pose_levels`)."""
    n_nodes = parent.shape[0]
    frames = q_out.shape[2] if matrices else parts.shape[0]
    slerp_per, slerp_near = _arcs(slerp_keys)
    block = FRAME_BLOCK
    mirror = _mirrors(seg_k, seg_u, block)
    w = np.empty((n_nodes, 17, block))  # per node: q (4), t (3), R (9), s, each along the block's frames
    loc = np.empty((8, block))  # a node's local rotation (4), translation (3) and scale along the frames
    arc = np.empty((10, block))  # a slerp's weights a, b and its key interval's q0, q1 along the frames
    for f0 in range(0, frames, block):
        nf = min(block, frames - f0)
        for n in range(n_nodes):
            _locals_block(
                n, f0, nf, loc, arc, rest_t, rest_q, rest_s, t_src, q_src, s_src, lt, lq, ls, has_scale,
                lerp_v, lerp_grp, slerp_per, slerp_near, slerp_grp, seg_k, seg_u, mirror,
            )  # fmt: skip
            _compose_block(n, nf, parent[n], w, loc, has_scale)
        if matrices:
            _bones(
                f0, nf, w, bone_slot, q_ibm, has_q_ibm, sigma, t_ibm, has_scale, scaled, comp, q_out, s_out
            )
        else:
            _bone_parts(f0, nf, w, bone_slot, q_ibm, has_q_ibm, sigma, t_ibm, has_scale, scaled, parts)


@kernel
def _mirrors(seg_k, seg_u, block):  # pragma: no cover - compiled
    """(G, F) for each frame f of each segment group, the position within f's block of
    :data:`FRAME_BLOCK` frames of an earlier frame f' of the block on the same key interval whose
    fraction mirrors f's exactly (1 − u_f == u_f' and 1 − u_f' == u_f, as float64), else −1.

    A slerp's weights at f are then those at f' swapped, bit for bit: sin(θ (1 − u_f)) is
    sin(θ u_f') and sin(θ u_f) is sin(θ (1 − u_f')), the same sines of the same products, times the
    same 1 / sin θ (a lerp's 1 − u and u, and the weights on a key, likewise). Frames spaced evenly
    within a key interval mirror each other about its middle, so a block takes about half the sines."""
    groups, frames = seg_k.shape
    out = np.full((groups, frames), -1, dtype=np.int64)
    for g in range(groups):
        for f in range(frames):
            f0 = f - f % block
            i, uf = seg_k[g, f], seg_u[g, f]
            for e in range(f - 1, f0 - 1, -1):
                ue = seg_u[g, e]
                if seg_k[g, e] == i and 1.0 - uf == ue and 1.0 - ue == uf:
                    out[g, f] = e - f0
                    break
    return out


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
def _locals_block(
    n,
    f0,
    nf,
    loc,
    arc,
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
    slerp_per,
    slerp_near,
    slerp_grp,
    seg_k,
    seg_u,
    mirror,
):  # pragma: no cover - compiled
    """loc (8, block) = node n's local rotation, translation and scale at frames f0 … f0 + nf − 1."""
    src = q_src[n]
    if src == -1:
        for j in range(4):
            v = rest_q[j, n]
            for k in range(nf):
                loc[j, k] = v
    elif src == -2:
        for j in range(4):
            for k in range(nf):
                loc[j, k] = lq[j, n, f0 + k]
    else:
        g = slerp_grp[src]
        for k in range(nf):
            f = f0 + k
            i = seg_k[g, f]
            uf = seg_u[g, f]
            m = mirror[g, f]
            if m >= 0:  # the weights of an earlier frame of the block, swapped (see _mirrors)
                a, b = arc[1, m], arc[0, m]
            elif slerp_near[src, i]:
                a, b = 1.0 - uf, uf
            elif uf == 0.0:  # on key i: θ (1 − 0) is θ, sin(θ · 0) is 0, exactly, so no sine is taken
                a, b = slerp_per[src, i, 10] * slerp_per[src, i, 9], 0.0 * slerp_per[src, i, 9]
            elif uf == 1.0:  # on key i + 1, likewise
                a, b = 0.0 * slerp_per[src, i, 9], slerp_per[src, i, 10] * slerp_per[src, i, 9]
            else:
                a = np.sin(slerp_per[src, i, 8] * (1.0 - uf)) * slerp_per[src, i, 9]
                b = np.sin(slerp_per[src, i, 8] * uf) * slerp_per[src, i, 9]
            arc[0, k], arc[1, k] = a, b
            for j in range(8):
                arc[2 + j, k] = slerp_per[src, i, j]
        for k in range(nf):
            x0 = arc[2, k] * arc[0, k] + arc[6, k] * arc[1, k]
            x1 = arc[3, k] * arc[0, k] + arc[7, k] * arc[1, k]
            x2 = arc[4, k] * arc[0, k] + arc[8, k] * arc[1, k]
            x3 = arc[5, k] * arc[0, k] + arc[9, k] * arc[1, k]
            nrm = np.sqrt(((x0 * x0 + x1 * x1) + x2 * x2) + x3 * x3)
            nrm = 1.0 / (1.0 if nrm == 0.0 else nrm)
            loc[0, k], loc[1, k], loc[2, k], loc[3, k] = x0 * nrm, x1 * nrm, x2 * nrm, x3 * nrm
    src = t_src[n]
    if src == -1:
        for j in range(3):
            v = rest_t[j, n]
            for k in range(nf):
                loc[4 + j, k] = v
    elif src == -2:
        for j in range(3):
            for k in range(nf):
                loc[4 + j, k] = lt[j, n, f0 + k]
    else:
        g = lerp_grp[src]
        for k in range(nf):
            f = f0 + k
            i = seg_k[g, f]
            uf = seg_u[g, f]
            for j in range(3):
                loc[4 + j, k] = lerp_v[src, i, j] + (lerp_v[src, i + 1, j] - lerp_v[src, i, j]) * uf
    if has_scale:
        if s_src[n] == -1:
            v = rest_s[n]
            for k in range(nf):
                loc[7, k] = v
        else:
            for k in range(nf):
                loc[7, k] = ls[n, f0 + k]


@kernel(inline="always")
def _compose_block(n, nf, p, w, loc, has_scale):  # pragma: no cover - compiled
    """w[n] (17, block) = node n's world q, t, R, s from its locals loc and its parent p's w[p]."""
    if p < 0:
        for k in range(nf):
            w[n, 0, k], w[n, 1, k], w[n, 2, k], w[n, 3, k] = loc[0, k], loc[1, k], loc[2, k], loc[3, k]
            w[n, 4, k], w[n, 5, k], w[n, 6, k] = loc[4, k], loc[5, k], loc[6, k]
            w[n, 16, k] = loc[7, k] if has_scale else 1.0
    elif has_scale:
        for k in range(nf):
            q0, q1, q2, q3 = _qmul(
                w[p, 0, k], w[p, 1, k], w[p, 2, k], w[p, 3, k], loc[0, k], loc[1, k], loc[2, k], loc[3, k]
            )
            v0, v1, v2 = loc[4, k], loc[5, k], loc[6, k]
            gs = w[p, 16, k]
            t0 = ((w[p, 7, k] * v0 + w[p, 8, k] * v1) + w[p, 9, k] * v2) * gs + w[p, 4, k]
            t1 = ((w[p, 10, k] * v0 + w[p, 11, k] * v1) + w[p, 12, k] * v2) * gs + w[p, 5, k]
            t2 = ((w[p, 13, k] * v0 + w[p, 14, k] * v1) + w[p, 15, k] * v2) * gs + w[p, 6, k]
            w[n, 0, k], w[n, 1, k], w[n, 2, k], w[n, 3, k] = q0, q1, q2, q3
            w[n, 4, k], w[n, 5, k], w[n, 6, k] = t0, t1, t2
            w[n, 16, k] = gs * loc[7, k]
    else:
        for k in range(nf):
            q0, q1, q2, q3 = _qmul(
                w[p, 0, k], w[p, 1, k], w[p, 2, k], w[p, 3, k], loc[0, k], loc[1, k], loc[2, k], loc[3, k]
            )
            v0, v1, v2 = loc[4, k], loc[5, k], loc[6, k]
            t0 = ((w[p, 7, k] * v0 + w[p, 8, k] * v1) + w[p, 9, k] * v2) + w[p, 4, k]
            t1 = ((w[p, 10, k] * v0 + w[p, 11, k] * v1) + w[p, 12, k] * v2) + w[p, 5, k]
            t2 = ((w[p, 13, k] * v0 + w[p, 14, k] * v1) + w[p, 15, k] * v2) + w[p, 6, k]
            w[n, 0, k], w[n, 1, k], w[n, 2, k], w[n, 3, k] = q0, q1, q2, q3
            w[n, 4, k], w[n, 5, k], w[n, 6, k] = t0, t1, t2
            w[n, 16, k] = 1.0
    for k in range(nf):
        r = _rotation(w[n, 0, k], w[n, 1, k], w[n, 2, k], w[n, 3, k])
        w[n, 7, k], w[n, 8, k], w[n, 9, k], w[n, 10, k], w[n, 11, k] = r[0], r[1], r[2], r[3], r[4]
        w[n, 12, k], w[n, 13, k], w[n, 14, k], w[n, 15, k] = r[5], r[6], r[7], r[8]


@kernel(inline="always")
def _bones(
    f0, nf, w, bone_slot, q_ibm, has_q_ibm, sigma, t_ibm, has_scale, scaled, comp, q_out, s_out
):  # pragma: no cover - compiled
    """The outputs of frames f0 … f0 + nf − 1 from their world transforms w (N, 17, block), bone by
    bone, each output written along frames (see :func:`_pose`)."""
    for bone in range(bone_slot.shape[0]):
        slot = bone_slot[bone]
        i0, i1, i2 = t_ibm[0, bone], t_ibm[1, bone], t_ibm[2, bone]
        for k in range(nf):
            f = f0 + k
            m0 = (w[slot, 7, k] * i0 + w[slot, 8, k] * i1) + w[slot, 9, k] * i2
            m1 = (w[slot, 10, k] * i0 + w[slot, 11, k] * i1) + w[slot, 12, k] * i2
            m2 = (w[slot, 13, k] * i0 + w[slot, 14, k] * i1) + w[slot, 15, k] * i2
            if has_scale:
                gs = w[slot, 16, k]
                m0, m1, m2 = m0 * gs, m1 * gs, m2 * gs
            comp[0, 3, bone, f] = m0 + w[slot, 4, k]
            comp[1, 3, bone, f] = m1 + w[slot, 5, k]
            comp[2, 3, bone, f] = m2 + w[slot, 6, k]
            comp[3, 0, bone, f] = 0.0
            comp[3, 1, bone, f] = 0.0
            comp[3, 2, bone, f] = 0.0
            comp[3, 3, bone, f] = 1.0
        if has_q_ibm:
            b0, b1, b2, b3 = q_ibm[0, bone], q_ibm[1, bone], q_ibm[2, bone], q_ibm[3, bone]
            for k in range(nf):
                f = f0 + k
                d0, d1, d2, d3 = _qmul(
                    w[slot, 0, k], w[slot, 1, k], w[slot, 2, k], w[slot, 3, k], b0, b1, b2, b3
                )
                q_out[0, bone, f], q_out[1, bone, f], q_out[2, bone, f], q_out[3, bone, f] = d0, d1, d2, d3
                r = _rotation(d0, d1, d2, d3)
                for j in range(9):
                    comp[j // 3, j % 3, bone, f] = r[j]
        else:
            for k in range(nf):
                f = f0 + k
                for j in range(4):
                    q_out[j, bone, f] = w[slot, j, k]
                for j in range(9):
                    comp[j // 3, j % 3, bone, f] = w[slot, 7 + j, k]
        if scaled:
            sg = sigma[bone]
            for k in range(nf):
                f = f0 + k
                ds = w[slot, 16, k] * sg if has_scale else sg
                s_out[bone, f] = ds
                for j in range(9):
                    comp[j // 3, j % 3, bone, f] = comp[j // 3, j % 3, bone, f] * ds


@kernel(inline="always")
def _bone_parts(
    f0, nf, w, bone_slot, q_ibm, has_q_ibm, sigma, t_ibm, has_scale, scaled, parts
):  # pragma: no cover - compiled
    """:func:`_bones` without the matrices: frames f0 … f0 + nf − 1 into parts (F, B, 8) (each bone-frame's
    translation, scale (1 where not ``scaled``), rotation), the same values rounded as :func:`_bones`
    rounds them."""
    for bone in range(bone_slot.shape[0]):
        slot = bone_slot[bone]
        i0, i1, i2 = t_ibm[0, bone], t_ibm[1, bone], t_ibm[2, bone]
        sg = sigma[bone]
        b0, b1, b2, b3 = q_ibm[0, bone], q_ibm[1, bone], q_ibm[2, bone], q_ibm[3, bone]
        for k in range(nf):
            f = f0 + k
            m0 = (w[slot, 7, k] * i0 + w[slot, 8, k] * i1) + w[slot, 9, k] * i2
            m1 = (w[slot, 10, k] * i0 + w[slot, 11, k] * i1) + w[slot, 12, k] * i2
            m2 = (w[slot, 13, k] * i0 + w[slot, 14, k] * i1) + w[slot, 15, k] * i2
            if has_scale:
                gs = w[slot, 16, k]
                m0, m1, m2 = m0 * gs, m1 * gs, m2 * gs
            parts[f, bone, 0] = m0 + w[slot, 4, k]
            parts[f, bone, 1] = m1 + w[slot, 5, k]
            parts[f, bone, 2] = m2 + w[slot, 6, k]
            ds = 1.0
            if scaled:
                ds = w[slot, 16, k] * sg if has_scale else sg
            parts[f, bone, 3] = ds
            if has_q_ibm:
                d0, d1, d2, d3 = _qmul(
                    w[slot, 0, k], w[slot, 1, k], w[slot, 2, k], w[slot, 3, k], b0, b1, b2, b3
                )
            else:
                d0, d1, d2, d3 = w[slot, 0, k], w[slot, 1, k], w[slot, 2, k], w[slot, 3, k]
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
    with _overlap_checks_allowed():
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
