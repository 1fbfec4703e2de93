"""The blends of per-bone matrices that the compiled lbs and matrix decoder
(:mod:`bonevat.decode.compiled`) and verify's chain (:mod:`bonevat.verify_kernel`) share.

A vertex's influences of nonzero weight are gathered once (:func:`nonzero`); an influence of zero
weight adds an exact zero to a blend (for finite tables), so it is skipped. Tables are (B, R, T):
a bone's R rows of a 3×4 matrix [A | c] (R = 12) or of a 3×3 matrix (R = 9) with the times (or
frames) as the innermost, contiguous axis, so every loop over the times vectorises.

Every blend here is M = Σ_k w_k M_k summed left to right from zero, ((0 + w₀M₀) + w₁M₁) + …, in
the tables' dtype and with no fused multiply-add (:data:`bonevat.jit.OPTIONS`), then applied once,
M (x, y, z, 1) or M (x, y, z), as row · point summed left to right. :func:`skin_point` and
:func:`skin_vector` evaluate a blend and its application in one pass over the times, holding the
blended entries in registers, for 1 to 4 influences (the shaders' count), and through
:func:`blend_rows` and an accumulator otherwise: the same operations in the same order either way,
so the same bits (tests/test_linear_kernels.py).

Kernels here call only kernels of this module (see :mod:`bonevat.jit`, "Stale caches"); the decoder's
and verify's kernels therefore live here too.
"""

from __future__ import annotations

import numpy as np

from bonevat.jit import kernel


@kernel
def nonzero(bones, weights, v, nzb, nzw):
    """The vertex v's influences of nonzero weight, left to right, into nzb and nzw; their count."""
    n = 0
    for k in range(bones.shape[1]):
        w = weights[v, k]
        if w != w - w:
            nzb[n] = bones[v, k]
            nzw[n] = w
            n += 1
    return n


@kernel
def blend_rows(tab, nzb, nzw, n, acc):
    """acc (R, T) ← Σ_k nzw[k] tab[nzb[k]] over k < n, left to right from zeros, four or two
    influences per pass over acc (acc + w₀a₀ + w₁a₁ + … in that order: the sums of one at a time)."""
    acc[:] = acc.dtype.type(0)
    k = 0
    while k + 3 < n:
        a0, a1, a2, a3 = tab[nzb[k]], tab[nzb[k + 1]], tab[nzb[k + 2]], tab[nzb[k + 3]]
        w0, w1, w2, w3 = nzw[k], nzw[k + 1], nzw[k + 2], nzw[k + 3]
        for j in range(acc.shape[0]):
            for t in range(acc.shape[1]):
                acc[j, t] = (((acc[j, t] + w0 * a0[j, t]) + w1 * a1[j, t]) + w2 * a2[j, t]) + w3 * a3[j, t]
        k += 4
    while k + 1 < n:
        a0, a1 = tab[nzb[k]], tab[nzb[k + 1]]
        w0, w1 = nzw[k], nzw[k + 1]
        for j in range(acc.shape[0]):
            for t in range(acc.shape[1]):
                acc[j, t] = (acc[j, t] + w0 * a0[j, t]) + w1 * a1[j, t]
        k += 2
    if k < n:
        a0, w0 = tab[nzb[k]], nzw[k]
        for j in range(acc.shape[0]):
            for t in range(acc.shape[1]):
                acc[j, t] += w0 * a0[j, t]


@kernel
def _e4(a0, a1, a2, a3, w0, w1, w2, w3, r, t, zero):
    return (((zero + w0 * a0[r, t]) + w1 * a1[r, t]) + w2 * a2[r, t]) + w3 * a3[r, t]


@kernel
def _e3(a0, a1, a2, w0, w1, w2, r, t, zero):
    return ((zero + w0 * a0[r, t]) + w1 * a1[r, t]) + w2 * a2[r, t]


@kernel
def _e2(a0, a1, w0, w1, r, t, zero):
    return (zero + w0 * a0[r, t]) + w1 * a1[r, t]


@kernel
def skin_point(tab, nzb, nzw, n, x, y, z, acc, out):
    """out (3, T) ← (Σ_k nzw[k] tab[nzb[k]]) (x, y, z, 1) over k < n, tab (B, 12, T): each row's
    blend left to right from zero, then row · (x, y, z) + c. acc (12, T) is scratch for n > 4."""
    zero = nzw.dtype.type(0)
    if n == 4:
        a0, a1, a2, a3 = tab[nzb[0]], tab[nzb[1]], tab[nzb[2]], tab[nzb[3]]
        w0, w1, w2, w3 = nzw[0], nzw[1], nzw[2], nzw[3]
        for i in range(3):
            r = 4 * i
            for t in range(out.shape[1]):
                out[i, t] = (
                    _e4(a0, a1, a2, a3, w0, w1, w2, w3, r, t, zero) * x
                    + _e4(a0, a1, a2, a3, w0, w1, w2, w3, r + 1, t, zero) * y
                    + _e4(a0, a1, a2, a3, w0, w1, w2, w3, r + 2, t, zero) * z
                    + _e4(a0, a1, a2, a3, w0, w1, w2, w3, r + 3, t, zero)
                )
    elif n == 3:
        a0, a1, a2 = tab[nzb[0]], tab[nzb[1]], tab[nzb[2]]
        w0, w1, w2 = nzw[0], nzw[1], nzw[2]
        for i in range(3):
            r = 4 * i
            for t in range(out.shape[1]):
                out[i, t] = (
                    _e3(a0, a1, a2, w0, w1, w2, r, t, zero) * x
                    + _e3(a0, a1, a2, w0, w1, w2, r + 1, t, zero) * y
                    + _e3(a0, a1, a2, w0, w1, w2, r + 2, t, zero) * z
                    + _e3(a0, a1, a2, w0, w1, w2, r + 3, t, zero)
                )
    elif n == 2:
        a0, a1, w0, w1 = tab[nzb[0]], tab[nzb[1]], nzw[0], nzw[1]
        for i in range(3):
            r = 4 * i
            for t in range(out.shape[1]):
                out[i, t] = (
                    _e2(a0, a1, w0, w1, r, t, zero) * x
                    + _e2(a0, a1, w0, w1, r + 1, t, zero) * y
                    + _e2(a0, a1, w0, w1, r + 2, t, zero) * z
                    + _e2(a0, a1, w0, w1, r + 3, t, zero)
                )
    elif n == 1:
        a0, w0 = tab[nzb[0]], nzw[0]
        for i in range(3):
            r = 4 * i
            for t in range(out.shape[1]):
                out[i, t] = (
                    (zero + w0 * a0[r, t]) * x
                    + (zero + w0 * a0[r + 1, t]) * y
                    + (zero + w0 * a0[r + 2, t]) * z
                    + (zero + w0 * a0[r + 3, t])
                )
    else:
        blend_rows(tab, nzb, nzw, n, acc)
        for i in range(3):
            r = 4 * i
            for t in range(out.shape[1]):
                out[i, t] = acc[r, t] * x + acc[r + 1, t] * y + acc[r + 2, t] * z + acc[r + 3, t]


@kernel
def skin_vector(tab, nzb, nzw, n, x, y, z, acc, out):
    """out (3, T) ← (Σ_k nzw[k] tab[nzb[k]]) (x, y, z) over k < n, tab (B, 9, T): each row's blend
    left to right from zero, then row · (x, y, z). acc (9, T) is scratch for n > 4."""
    zero = nzw.dtype.type(0)
    if n == 4:
        a0, a1, a2, a3 = tab[nzb[0]], tab[nzb[1]], tab[nzb[2]], tab[nzb[3]]
        w0, w1, w2, w3 = nzw[0], nzw[1], nzw[2], nzw[3]
        for i in range(3):
            r = 3 * i
            for t in range(out.shape[1]):
                out[i, t] = (
                    _e4(a0, a1, a2, a3, w0, w1, w2, w3, r, t, zero) * x
                    + _e4(a0, a1, a2, a3, w0, w1, w2, w3, r + 1, t, zero) * y
                    + _e4(a0, a1, a2, a3, w0, w1, w2, w3, r + 2, t, zero) * z
                )
    elif n == 3:
        a0, a1, a2 = tab[nzb[0]], tab[nzb[1]], tab[nzb[2]]
        w0, w1, w2 = nzw[0], nzw[1], nzw[2]
        for i in range(3):
            r = 3 * i
            for t in range(out.shape[1]):
                out[i, t] = (
                    _e3(a0, a1, a2, w0, w1, w2, r, t, zero) * x
                    + _e3(a0, a1, a2, w0, w1, w2, r + 1, t, zero) * y
                    + _e3(a0, a1, a2, w0, w1, w2, r + 2, t, zero) * z
                )
    elif n == 2:
        a0, a1, w0, w1 = tab[nzb[0]], tab[nzb[1]], nzw[0], nzw[1]
        for i in range(3):
            r = 3 * i
            for t in range(out.shape[1]):
                out[i, t] = (
                    _e2(a0, a1, w0, w1, r, t, zero) * x
                    + _e2(a0, a1, w0, w1, r + 1, t, zero) * y
                    + _e2(a0, a1, w0, w1, r + 2, t, zero) * z
                )
    elif n == 1:
        a0, w0 = tab[nzb[0]], nzw[0]
        for i in range(3):
            r = 3 * i
            for t in range(out.shape[1]):
                out[i, t] = (
                    (zero + w0 * a0[r, t]) * x
                    + (zero + w0 * a0[r + 1, t]) * y
                    + (zero + w0 * a0[r + 2, t]) * z
                )
    else:
        blend_rows(tab, nzb, nzw, n, acc)
        for i in range(3):
            r = 3 * i
            for t in range(out.shape[1]):
                out[i, t] = acc[r, t] * x + acc[r + 1, t] * y + acc[r + 2, t] * z


@kernel
def skin_point_normal(tab, nzb, nzw, n, x, y, z, nx, ny, nz, acc, out, nout):
    """:func:`skin_point` into out (3, T) and, from the same blended entries, nout (3, T) ← the
    blend's 3×3 part applied to the normal (nx, ny, nz): row · n, the result :func:`skin_vector`
    gives for a table of those parts (each entry the same blend, so the same bits)."""
    zero = nzw.dtype.type(0)
    if n == 4:
        a0, a1, a2, a3 = tab[nzb[0]], tab[nzb[1]], tab[nzb[2]], tab[nzb[3]]
        w0, w1, w2, w3 = nzw[0], nzw[1], nzw[2], nzw[3]
        for i in range(3):
            r = 4 * i
            for t in range(out.shape[1]):
                m0 = _e4(a0, a1, a2, a3, w0, w1, w2, w3, r, t, zero)
                m1 = _e4(a0, a1, a2, a3, w0, w1, w2, w3, r + 1, t, zero)
                m2 = _e4(a0, a1, a2, a3, w0, w1, w2, w3, r + 2, t, zero)
                out[i, t] = m0 * x + m1 * y + m2 * z + _e4(a0, a1, a2, a3, w0, w1, w2, w3, r + 3, t, zero)
                nout[i, t] = m0 * nx + m1 * ny + m2 * nz
    elif n == 3:
        a0, a1, a2 = tab[nzb[0]], tab[nzb[1]], tab[nzb[2]]
        w0, w1, w2 = nzw[0], nzw[1], nzw[2]
        for i in range(3):
            r = 4 * i
            for t in range(out.shape[1]):
                m0 = _e3(a0, a1, a2, w0, w1, w2, r, t, zero)
                m1 = _e3(a0, a1, a2, w0, w1, w2, r + 1, t, zero)
                m2 = _e3(a0, a1, a2, w0, w1, w2, r + 2, t, zero)
                out[i, t] = m0 * x + m1 * y + m2 * z + _e3(a0, a1, a2, w0, w1, w2, r + 3, t, zero)
                nout[i, t] = m0 * nx + m1 * ny + m2 * nz
    elif n == 2:
        a0, a1, w0, w1 = tab[nzb[0]], tab[nzb[1]], nzw[0], nzw[1]
        for i in range(3):
            r = 4 * i
            for t in range(out.shape[1]):
                m0 = _e2(a0, a1, w0, w1, r, t, zero)
                m1 = _e2(a0, a1, w0, w1, r + 1, t, zero)
                m2 = _e2(a0, a1, w0, w1, r + 2, t, zero)
                out[i, t] = m0 * x + m1 * y + m2 * z + _e2(a0, a1, w0, w1, r + 3, t, zero)
                nout[i, t] = m0 * nx + m1 * ny + m2 * nz
    else:
        blend_rows(tab, nzb, nzw, n, acc)
        for i in range(3):
            r = 4 * i
            for t in range(out.shape[1]):
                out[i, t] = acc[r, t] * x + acc[r + 1, t] * y + acc[r + 2, t] * z + acc[r + 3, t]
                nout[i, t] = acc[r, t] * nx + acc[r + 1, t] * ny + acc[r + 2, t] * nz


@kernel
def linear_kernel(positions, normals, bones, weights, mats, nmats, pos_out, nrm_out, tiny, shared):
    """The compiled lbs and matrix decoder (:mod:`bonevat.decode.compiled`): pos_out[f, v] =
    (Σ_k w_k mats[b_k, :, f]) (v, 1); with normals, nrm_out[f, v] the normalised
    (Σ_k w_k nmats[b_k, :, f]) n. mats (B, 12, F): rows of [A | c] by frame; nmats (B, 9, F), unread
    where ``shared`` (the normals take the blend of mats' 3×3 parts, which equal nmats). Each
    vertex's rows are skinned contiguously (:func:`skin_point`, :func:`skin_vector`) and copied
    into the (F, V, 3) outputs."""
    frames = mats.shape[2]
    influences = bones.shape[1]
    with_normals = nrm_out.shape[0] > 0
    one = tiny / tiny
    acc = np.empty((12, frames), mats.dtype)
    nacc = np.empty((9, frames), mats.dtype)
    rows = np.empty((3, frames), mats.dtype)
    nrows = np.empty((3, frames), mats.dtype)
    inv = np.empty(frames, mats.dtype)
    nzb = np.empty(influences, np.int64)
    nzw = np.empty(influences, mats.dtype)
    for v in range(positions.shape[0]):
        n = nonzero(bones, weights, v, nzb, nzw)
        px, py, pz = positions[v, 0], positions[v, 1], positions[v, 2]
        if with_normals and shared:
            nx, ny, nz = normals[v, 0], normals[v, 1], normals[v, 2]
            skin_point_normal(mats, nzb, nzw, n, px, py, pz, nx, ny, nz, acc, rows, nrows)
        else:
            skin_point(mats, nzb, nzw, n, px, py, pz, acc, rows)
        if with_normals:
            if not shared:
                skin_vector(nmats, nzb, nzw, n, normals[v, 0], normals[v, 1], normals[v, 2], nacc, nrows)
            for f in range(frames):
                x, y, z = nrows[0, f], nrows[1, f], nrows[2, f]
                length = np.sqrt(x * x + y * y + z * z)
                inv[f] = one / (tiny if tiny > length else length)  # max(length, tiny), as a select
            # one pass over the frames writes both outputs, the normal scaled on the way
            for f in range(frames):
                pos_out[f, v, 0] = rows[0, f]
                pos_out[f, v, 1] = rows[1, f]
                pos_out[f, v, 2] = rows[2, f]
                s = inv[f]
                nrm_out[f, v, 0] = nrows[0, f] * s
                nrm_out[f, v, 1] = nrows[1, f] * s
                nrm_out[f, v, 2] = nrows[2, f] * s
        else:
            for f in range(frames):
                pos_out[f, v, 0] = rows[0, f]
                pos_out[f, v, 1] = rows[1, f]
                pos_out[f, v, 2] = rows[2, f]


@kernel
def _move(curve, p, translate):
    """p (3, T) ← p moved by each time's root motion, curve (4, T) rows cos yaw, sin yaw, x, z, with
    bonevat.decode.root_apply's operations."""
    for t in range(p.shape[1]):
        c, s = curve[0, t], curve[1, t]
        px, py, pz = p[0, t], p[1, t], p[2, t]
        p[0, t] = c * px + s * pz
        p[2, t] = -s * px + c * pz
        if translate:
            p[0, t] += curve[2, t]
            p[2, t] += curve[3, t]
        p[1, t] = py


@kernel
def _row2(a0, a1, w0, w1, r, t):
    return w0 * a0[r, t] + w1 * a1[r, t]


@kernel
def state_point(tab, nzb, nzw, n, x, y, z, acc, out):
    """:func:`skin_point` without the blend's leading zero: each entry w₀a₀ + w₁a₁ + … rather than
    ((0 + w₀a₀) + w₁a₁) + …, and a lone influence of weight 1 the table's entry itself (1 · a is
    a). 0 + p is p for every p but −0 (+0), so every entry, and every result, is skin_point's but for
    the sign of a zero; verify's figures read states only through differences, squared (a zero's
    sign never reaches them). 1 and 2 influences here, others by skin_point."""
    if n == 1:
        a0, w0 = tab[nzb[0]], nzw[0]
        if w0 == 1:
            for i in range(3):
                r = 4 * i
                for t in range(out.shape[1]):
                    out[i, t] = a0[r, t] * x + a0[r + 1, t] * y + a0[r + 2, t] * z + a0[r + 3, t]
        else:
            for i in range(3):
                r = 4 * i
                for t in range(out.shape[1]):
                    out[i, t] = (
                        (w0 * a0[r, t]) * x + (w0 * a0[r + 1, t]) * y + (w0 * a0[r + 2, t]) * z
                    ) + w0 * a0[r + 3, t]
    elif n == 2:
        a0, a1, w0, w1 = tab[nzb[0]], tab[nzb[1]], nzw[0], nzw[1]
        for i in range(3):
            r = 4 * i
            for t in range(out.shape[1]):
                out[i, t] = (
                    _row2(a0, a1, w0, w1, r, t) * x
                    + _row2(a0, a1, w0, w1, r + 1, t) * y
                    + _row2(a0, a1, w0, w1, r + 2, t) * z
                    + _row2(a0, a1, w0, w1, r + 3, t)
                )
    else:
        skin_point(tab, nzb, nzw, n, x, y, z, acc, out)


@kernel
def same_blend(nzb, nzw, n, mzb, mzw, m):
    """Whether two influence lists (from :func:`nonzero`) are the same bones with the same weights in
    the same order: blends of one table by them are then the same operations on the same values.
    (The chain reads this per vertex from :func:`bonevat.verify_kernel.influence_lists`, tested
    against it.)"""
    if n != m:
        return False
    for k in range(n):
        if nzb[k] != mzb[k] or nzw[k] != mzw[k]:
            return False
    return True


@kernel
def _f4(tab, b0, b1, b2, b3, w0, w1, w2, w3, r, t, zero):
    """:func:`_e4` on rows of tab (B, R, W) read by bone index (no per-bone view)."""
    return (((zero + w0 * tab[b0, r, t]) + w1 * tab[b1, r, t]) + w2 * tab[b2, r, t]) + w3 * tab[b3, r, t]


@kernel
def _f3(tab, b0, b1, b2, w0, w1, w2, r, t, zero):
    return ((zero + w0 * tab[b0, r, t]) + w1 * tab[b1, r, t]) + w2 * tab[b2, r, t]


@kernel
def _f2(tab, b0, b1, w0, w1, r, t, zero):
    return (zero + w0 * tab[b0, r, t]) + w1 * tab[b1, r, t]


@kernel
def _g2(tab, b0, b1, w0, w1, r, t):
    return w0 * tab[b0, r, t] + w1 * tab[b1, r, t]


@kernel
def chain_state(shared, tab, nzb, nzw, n, x, y, z, acc, out, k):
    """out[k] (3, W) ← a state of verify's chain: :func:`state_point` where ``shared``, else
    :func:`skin_point`, with the same operations in the same order (so the same bits), reading
    tab's rows by bone index and writing out's k-th state in place. Numba builds an array view
    (and counts its references) for each ``tab[b]`` or ``out[k]``; the chain blends five to eight
    states per vertex per call, and those views measured about 0.25 µs a state whatever the count
    of times (the held-out character: ~1.8 of ~6 µs per vertex at 122 times). The chain uses it for
    a vertex alone; a run of vertices with the same lists takes a stored blend applied
    (:func:`set_blend`, :func:`set_point`), tested against this form bit for bit."""
    width = out.shape[2]
    zero = nzw.dtype.type(0)
    if n == 1:
        b0, w0 = nzb[0], nzw[0]
        if shared and w0 == 1:
            for i in range(3):
                r = 4 * i
                for t in range(width):
                    out[k, i, t] = (
                        tab[b0, r, t] * x + tab[b0, r + 1, t] * y + tab[b0, r + 2, t] * z + tab[b0, r + 3, t]
                    )
        elif shared:
            for i in range(3):
                r = 4 * i
                for t in range(width):
                    out[k, i, t] = (
                        (w0 * tab[b0, r, t]) * x + (w0 * tab[b0, r + 1, t]) * y + (w0 * tab[b0, r + 2, t]) * z
                    ) + w0 * tab[b0, r + 3, t]
        else:
            for i in range(3):
                r = 4 * i
                for t in range(width):
                    out[k, i, t] = (
                        (zero + w0 * tab[b0, r, t]) * x
                        + (zero + w0 * tab[b0, r + 1, t]) * y
                        + (zero + w0 * tab[b0, r + 2, t]) * z
                        + (zero + w0 * tab[b0, r + 3, t])
                    )
    elif n == 2:
        b0, b1, w0, w1 = nzb[0], nzb[1], nzw[0], nzw[1]
        if shared:
            for i in range(3):
                r = 4 * i
                for t in range(width):
                    out[k, i, t] = (
                        _g2(tab, b0, b1, w0, w1, r, t) * x
                        + _g2(tab, b0, b1, w0, w1, r + 1, t) * y
                        + _g2(tab, b0, b1, w0, w1, r + 2, t) * z
                        + _g2(tab, b0, b1, w0, w1, r + 3, t)
                    )
        else:
            for i in range(3):
                r = 4 * i
                for t in range(width):
                    out[k, i, t] = (
                        _f2(tab, b0, b1, w0, w1, r, t, zero) * x
                        + _f2(tab, b0, b1, w0, w1, r + 1, t, zero) * y
                        + _f2(tab, b0, b1, w0, w1, r + 2, t, zero) * z
                        + _f2(tab, b0, b1, w0, w1, r + 3, t, zero)
                    )
    elif n == 3:
        b0, b1, b2, w0, w1, w2 = nzb[0], nzb[1], nzb[2], nzw[0], nzw[1], nzw[2]
        for i in range(3):
            r = 4 * i
            for t in range(width):
                out[k, i, t] = (
                    _f3(tab, b0, b1, b2, w0, w1, w2, r, t, zero) * x
                    + _f3(tab, b0, b1, b2, w0, w1, w2, r + 1, t, zero) * y
                    + _f3(tab, b0, b1, b2, w0, w1, w2, r + 2, t, zero) * z
                    + _f3(tab, b0, b1, b2, w0, w1, w2, r + 3, t, zero)
                )
    elif n == 4:
        b0, b1, b2, b3 = nzb[0], nzb[1], nzb[2], nzb[3]
        w0, w1, w2, w3 = nzw[0], nzw[1], nzw[2], nzw[3]
        for i in range(3):
            r = 4 * i
            for t in range(width):
                out[k, i, t] = (
                    _f4(tab, b0, b1, b2, b3, w0, w1, w2, w3, r, t, zero) * x
                    + _f4(tab, b0, b1, b2, b3, w0, w1, w2, w3, r + 1, t, zero) * y
                    + _f4(tab, b0, b1, b2, b3, w0, w1, w2, w3, r + 2, t, zero) * z
                    + _f4(tab, b0, b1, b2, b3, w0, w1, w2, w3, r + 3, t, zero)
                )
    else:
        blend_rows(tab, nzb, nzw, n, acc)
        for i in range(3):
            r = 4 * i
            for t in range(width):
                out[k, i, t] = acc[r, t] * x + acc[r + 1, t] * y + acc[r + 2, t] * z + acc[r + 3, t]


@kernel
def chain_step(states, ka, kb, times, best, d):
    """max(best, |states[ka, :, t] − states[kb, :, t]|² over t < times), each max as numba's max(m, x)
    (x if x > m, else m): from a best that is not NaN, a NaN distance never enters, so this is the
    largest of best and the distances that are not NaN whatever order they are taken in; the
    distances into d (scratch (W,)), then reduced by :func:`_largest`, so both loops vectorise."""
    for t in range(states.shape[2]):
        dx = states[ka, 0, t] - states[kb, 0, t]
        dy = states[ka, 1, t] - states[kb, 1, t]
        dz = states[ka, 2, t] - states[kb, 2, t]
        d[t] = dx * dx + dy * dy + dz * dz
    return _largest(d, times, best)


@kernel
def _largest(d, times, best):
    """max(best, d[t] over t < times) by four running maxima (so the loop vectorises; see
    :func:`chain_step`)."""
    m0, m1, m2, m3 = best, best, best, best
    t = 0
    while t + 3 < times:
        m0 = max(m0, d[t])
        m1 = max(m1, d[t + 1])
        m2 = max(m2, d[t + 2])
        m3 = max(m3, d[t + 3])
        t += 4
    while t < times:
        m0 = max(m0, d[t])
        t += 1
    return max(max(m0, m1), max(m2, m3))


@kernel
def chain_steps(states, lower, times, d3, d4, d5, e, step_sq, v):
    """The three steps every vertex measures and its error, in one pass over the W times of
    states (6, 3, W): d3, d4, d5 ← |S3 − S[lower]|², |S4 − S3|², |S5 − S4|² (lower: the state S2
    is, see :func:`chain_kernel`'s ``use``), e ← |S5 − S0|, each with :func:`chain_step`'s
    operations; then step_sq[v, 2 + j] ← max(step_sq[v, 2 + j], the j-th distances at t < times) as
    chain_step reduces them (its maxima hold whatever order the distances come in)."""
    for t in range(states.shape[2]):
        ax, ay, az = states[lower, 0, t], states[lower, 1, t], states[lower, 2, t]
        bx, by, bz = states[3, 0, t], states[3, 1, t], states[3, 2, t]
        cx, cy, cz = states[4, 0, t], states[4, 1, t], states[4, 2, t]
        gx, gy, gz = states[5, 0, t], states[5, 1, t], states[5, 2, t]
        dx, dy, dz = bx - ax, by - ay, bz - az
        d3[t] = dx * dx + dy * dy + dz * dz
        dx, dy, dz = cx - bx, cy - by, cz - bz
        d4[t] = dx * dx + dy * dy + dz * dz
        dx, dy, dz = gx - cx, gy - cy, gz - cz
        d5[t] = dx * dx + dy * dy + dz * dz
        dx = gx - states[0, 0, t]
        dy = gy - states[0, 1, t]
        dz = gz - states[0, 2, t]
        e[t] = np.sqrt(dx * dx + dy * dy + dz * dz)
    step_sq[v, 2] = _largest(d3, times, step_sq[v, 2])
    step_sq[v, 3] = _largest(d4, times, step_sq[v, 3])
    step_sq[v, 4] = _largest(d5, times, step_sq[v, 4])


@kernel
def segment_max(e, a, b):
    """numpy's max and argmax of e[a:b] (argmax counted from a): a NaN wins (the first), else the
    first of the largest. Where every value is finite (the sum of each e − e is then 0, else NaN) the
    largest is found by four running maxima and then its first place by equality, loops that
    vectorise; else by one scan as numpy reads it."""
    m0, m1, m2, m3 = -np.inf, -np.inf, -np.inf, -np.inf
    z0, z1, z2, z3 = 0.0, 0.0, 0.0, 0.0
    t = a
    while t + 3 < b:
        m0 = max(m0, e[t])
        m1 = max(m1, e[t + 1])
        m2 = max(m2, e[t + 2])
        m3 = max(m3, e[t + 3])
        z0 += e[t] - e[t]
        z1 += e[t + 1] - e[t + 1]
        z2 += e[t + 2] - e[t + 2]
        z3 += e[t + 3] - e[t + 3]
        t += 4
    while t < b:
        m0 = max(m0, e[t])
        z0 += e[t] - e[t]
        t += 1
    top = max(max(m0, m1), max(m2, m3))
    if (z0 + z1) + (z2 + z3) == 0.0:
        for t in range(a, b):
            if e[t] == top:
                return e[t], t - a
    best, first_best = -np.inf, 0
    for t in range(a, b):
        et = e[t]
        if et > best or (et != et and best == best):
            best, first_best = et, t - a
    return best, first_best


@kernel
def _move_state(curve, p, k, translate):
    """:func:`_move` of p[k] (3, W), read and written by index."""
    for t in range(p.shape[2]):
        c, s = curve[0, t], curve[1, t]
        px, py, pz = p[k, 0, t], p[k, 1, t], p[k, 2, t]
        p[k, 0, t] = c * px + s * pz
        p[k, 2, t] = -s * px + c * pz
        if translate:
            p[k, 0, t] += curve[2, t]
            p[k, 2, t] += curve[3, t]
        p[k, 1, t] = py


@kernel
def set_blend(shared, tab, nzb, nzw, n, out, s):
    """out[s] (R, W) ← the blended rows of tab (B, R, W) that :func:`chain_state` (R = 12, with its
    ``shared``) or :func:`skin_vector` (R = 9, shared False) forms for the influence list nzb, nzw
    (n of them), each entry with the same operations in the same order, stored: a lone influence of
    weight 1 (shared) its bone's rows copied, of another weight (shared) w₀a, two (shared) w₀a₀ +
    w₁a₁, else ((0 + w₀a₀) + w₁a₁) + … left to right from zero (zeros for n = 0). Applied to a
    vertex by :func:`set_point` or :func:`set_vector`: the state chain_state or skin_vector gives,
    bit for bit, for every vertex of that list (verify blends a run of such vertices once)."""
    rows, width = out.shape[1], out.shape[2]
    zero = nzw.dtype.type(0)
    if shared and n == 1 and nzw[0] == 1:
        b0 = nzb[0]
        for r in range(rows):
            for t in range(width):
                out[s, r, t] = tab[b0, r, t]
    elif shared and n == 1:
        b0, w0 = nzb[0], nzw[0]
        for r in range(rows):
            for t in range(width):
                out[s, r, t] = w0 * tab[b0, r, t]
    elif shared and n == 2:
        b0, b1, w0, w1 = nzb[0], nzb[1], nzw[0], nzw[1]
        for r in range(rows):
            for t in range(width):
                out[s, r, t] = w0 * tab[b0, r, t] + w1 * tab[b1, r, t]
    else:
        for r in range(rows):
            for t in range(width):
                out[s, r, t] = zero
        for k in range(n):
            b, w = nzb[k], nzw[k]
            for r in range(rows):
                for t in range(width):
                    out[s, r, t] = out[s, r, t] + w * tab[b, r, t]


@kernel
def set_point(m, s, x, y, z, out, k):
    """out[k] (3, W) ← the blended rows m[s] (12, W) (:func:`set_blend`) applied to (x, y, z, 1):
    row · (x, y, z) + c summed left to right, as :func:`chain_state` applies its blend."""
    for i in range(3):
        r = 4 * i
        for t in range(out.shape[2]):
            out[k, i, t] = m[s, r, t] * x + m[s, r + 1, t] * y + m[s, r + 2, t] * z + m[s, r + 3, t]


@kernel
def set_vector(m, s, x, y, z, out):
    """out (3, W) ← the blended rows m[s] (9, W) (:func:`set_blend`, shared False) applied to
    (x, y, z), as :func:`skin_vector` applies its blend."""
    for i in range(3):
        r = 3 * i
        for t in range(out.shape[1]):
            out[i, t] = m[s, r, t] * x + m[s, r + 1, t] * y + m[s, r + 2, t] * z


@kernel
def chain_kernel(mesh, tables, curves, flags, outputs):
    """verify's chain (:mod:`bonevat.verify_kernel`): the figures of every vertex v at the chunk's T
    times: err[t, v] = |S5 − S0|, nerr[t, v] the angle in degrees between the decoded and the rig's
    normals (``normals``), verr[t, v] the velocity error (``velocity``), step_sq[v, k] the largest
    |S(k+1) − S(k)|² over the times (from its value on entry, not NaN); and err's reductions as
    numpy's max and argmax give them: frame_max[t] (from −inf) over the vertices, vertex_max[s, v]
    and vertex_arg[s, v] over the times of segment s (segments[s] ≤ t < segments[s + 1], the
    argmax counted from the segment's first time: verify measures several chunks in one call).

    mesh = (pos64, nrm64, src_bones, src_w, top_bones, top_w, q_bones, q_w64, pos32, nrm32, q_w32,
    lists), lists = (cols (3, V, K) int8, counts (3, V) int8, same (2, V), run (V,) int8): the
    columns of each vertex's influences of nonzero weight, as :func:`nonzero` gathers them, in the
    source's (0), top-4 (1) and decoded (2) bones and weights
    (:func:`bonevat.verify_kernel.influence_lists`), whether :func:`same_blend` holds for source and
    top 4 (0), top 4 and decoded (1), and where a vertex has the same three lists as the vertex
    before (run 2; :func:`bonevat.verify_kernel.influence_runs`);
    tables = (deltas, texels, interp, cof, prev_deltas, gpu, gpu_n, prev_gpu), (B, 12, W) float64
    (cof (B, 9, W)), gpu / prev_gpu the decoder's (B, 12, W) float32 and gpu_n (B, 9, W), W ≥ T
    (columns past T are blended and never read, so W may round T up to what the loops vectorise
    over); curves = (rig, gpu, prev) root curves (4, W) (``roots``); flags = (T, normals, velocity,
    roots, dt, shared, segments); outputs = (err, nerr, verr, step_sq, frame_max, vertex_max,
    vertex_arg).

    ``shared``: a state that is provably another's is not blended again (S1 is S0 where the vertex's
    top 4 are its source influences, S2 is S1 where the decoded weights equal them): the same
    operations on the same values, so the same bits; and the step between two such states is not
    measured (its distances are 0, or NaN where the state is not finite, and neither changes a max
    from a best that is not NaN); and the position states are blended by :func:`state_point`, which
    differs from :func:`skin_point` in the sign of a zero only. Without ``shared`` every state is
    blended by skin_point and every step measured: the same figures (tests/test_verify_kernel.py).

    Runs (``run``): a vertex alone (run 0) is blended and applied in one pass (:func:`chain_state`,
    :func:`skin_vector`). At a run's first vertex (run 1) each state's blend (the table rows its
    influences weigh, with chain_state's or skin_vector's operations) is formed by
    :func:`set_blend` and stored; it and every later vertex of the run (run 2, the same lists bit
    for bit) apply it by :func:`set_point` or :func:`set_vector`: the operations of chain_state and
    skin_vector in their order, so their bits, with the blend formed once per run."""
    pos64, nrm64, src_bones, src_w, top_bones, top_w, q_bones, q_w64, pos32, nrm32, q_w32, lists = mesh
    cols, counts, same, run = lists
    deltas, texels, interp, cof, prev_deltas, gpu, gpu_n, prev_gpu = tables
    rig_curve, gpu_curve, prev_curve = curves
    times, normals, velocity, roots, dt, shared, segments = flags
    err, nerr, verr, step_sq, frame_max, vertex_max, vertex_arg = outputs
    width = deltas.shape[2]
    acc = np.empty((12, width))
    acc32 = np.empty((12, width), np.float32)
    acc9 = np.empty((9, width))
    acc32n = np.empty((9, width), np.float32)
    states = np.empty((6, 3, width))
    prev = np.empty((2, 3, width))
    n5 = np.empty((3, width))
    nref = np.empty((3, width))
    n32 = np.empty((3, width), np.float32)
    e = np.empty(width)
    d = np.empty(width)
    d4 = np.empty(width)
    d5 = np.empty(width)
    tiny32 = np.float32(1e-30)
    one32 = np.float32(1.0)
    src_b = np.empty(src_bones.shape[1], np.int64)
    src_nw = np.empty(src_bones.shape[1])
    top_b = np.empty(top_bones.shape[1], np.int64)
    top_nw = np.empty(top_bones.shape[1])
    q_b = np.empty(q_bones.shape[1], np.int64)
    q_nw64 = np.empty(q_bones.shape[1])
    q_b32 = np.empty(q_bones.shape[1], np.int64)
    q_nw32 = np.empty(q_bones.shape[1], np.float32)
    use = np.arange(6)  # the state each of S0..S5 is
    m64 = np.empty((6, 12, width))  # a run's blended rows (set_blend): S0..S4, then S0 at t − dt
    m32 = np.empty((2, 12, width), np.float32)  # S5, then S5 at t − dt
    mn64 = np.empty((1, 9, width))
    mn32 = np.empty((1, 9, width), np.float32)
    # slots and states by index values, not literals: each helper then compiles one signature per
    # dtype rather than one per call site (less machine code for verify to load)
    k0, k1, k2, k3, k4, k5 = use[0], use[1], use[2], use[3], use[4], use[5]
    plain = shared and not shared  # False, as a bool value (skin_vector's blend for the normals)
    ns = nt = nq = nq32 = 0
    for v in range(pos64.shape[0]):
        x, y, z = pos64[v, 0], pos64[v, 1], pos64[v, 2]
        x32, y32, z32 = pos32[v, 0], pos32[v, 1], pos32[v, 2]
        mode = run[v]  # 0: blended alone, 1: a run's first vertex (blends it), 2: in the run
        if mode != 2:
            # the influence lists nonzero gathers, gathered once per mesh (lists): copied, not called for
            ns, nt, nq = counts[0, v], counts[1, v], counts[2, v]
            nq32 = nq
            for k in range(ns):
                c = cols[0, v, k]
                src_b[k], src_nw[k] = src_bones[v, c], src_w[v, c]
            for k in range(nt):
                c = cols[1, v, k]
                top_b[k], top_nw[k] = top_bones[v, c], top_w[v, c]
            for k in range(nq):
                c = cols[2, v, k]
                q_b[k], q_nw64[k] = q_bones[v, c], q_w64[v, c]
                q_b32[k], q_nw32[k] = q_bones[v, c], q_w32[v, c]
            use[1] = 0 if shared and same[0, v] else 1
            use[2] = use[1] if shared and same[1, v] else 2
        if mode == 1:
            set_blend(shared, deltas, src_b, src_nw, ns, m64, k0)
            if use[1] == 1:
                set_blend(shared, deltas, top_b, top_nw, nt, m64, k1)
            if use[2] == 2:
                set_blend(shared, deltas, q_b, q_nw64, nq, m64, k2)
            set_blend(shared, texels, q_b, q_nw64, nq, m64, k3)
            set_blend(shared, interp, q_b, q_nw64, nq, m64, k4)
            set_blend(shared, gpu, q_b32, q_nw32, nq32, m32, k0)
            if velocity:
                set_blend(shared, prev_deltas, src_b, src_nw, ns, m64, k5)
                set_blend(shared, prev_gpu, q_b32, q_nw32, nq32, m32, k1)
            if normals:
                set_blend(plain, gpu_n, q_b32, q_nw32, nq32, mn32, k0)
                set_blend(plain, cof, src_b, src_nw, ns, mn64, k0)
        if mode == 0:
            chain_state(shared, deltas, src_b, src_nw, ns, x, y, z, acc, states, k0)
            if use[1] == 1:
                chain_state(shared, deltas, top_b, top_nw, nt, x, y, z, acc, states, k1)
            if use[2] == 2:
                chain_state(shared, deltas, q_b, q_nw64, nq, x, y, z, acc, states, k2)
            chain_state(shared, texels, q_b, q_nw64, nq, x, y, z, acc, states, k3)
            chain_state(shared, interp, q_b, q_nw64, nq, x, y, z, acc, states, k4)
            chain_state(shared, gpu, q_b32, q_nw32, nq32, x32, y32, z32, acc32, states, k5)
        else:
            for k in range(5):
                if use[k] == k:
                    set_point(m64, use[k], x, y, z, states, use[k])
            set_point(m32, k0, x32, y32, z32, states, k5)
        if roots:
            _move_state(rig_curve, states, 4, True)
            _move_state(gpu_curve, states, 5, True)
        for k in range(2):  # influences and weights: measured where the states are not shared
            if use[k + 1] != use[k]:
                step_sq[v, k] = chain_step(states, use[k + 1], use[k], times, step_sq[v, k], d)
        # transform_fit, interpolation and precision (S3..S5 are never shared) with the error, in one pass
        chain_steps(states, use[2], times, d, d4, d5, e, step_sq, v)
        for t in range(times):
            if e[t] > frame_max[t] or e[t] != e[t]:
                frame_max[t] = e[t]
        for s in range(len(segments) - 1):
            for t in range(segments[s], segments[s + 1]):
                err[t, v] = e[t]
            vertex_max[s, v], vertex_arg[s, v] = segment_max(e, segments[s], segments[s + 1])
        if normals:
            if mode == 0:
                skin_vector(gpu_n, q_b32, q_nw32, nq32, nrm32[v, 0], nrm32[v, 1], nrm32[v, 2], acc32n, n32)
            else:
                set_vector(mn32, k0, nrm32[v, 0], nrm32[v, 1], nrm32[v, 2], n32)
            for t in range(width):
                ax, ay, az = n32[0, t], n32[1, t], n32[2, t]
                inv = one32 / max(np.sqrt(ax * ax + ay * ay + az * az), tiny32)
                n5[0, t] = ax * inv
                n5[1, t] = ay * inv
                n5[2, t] = az * inv
            if roots:
                _move(gpu_curve, n5, False)
            if mode == 0:
                skin_vector(cof, src_b, src_nw, ns, nrm64[v, 0], nrm64[v, 1], nrm64[v, 2], acc9, nref)
            else:
                set_vector(mn64, k0, nrm64[v, 0], nrm64[v, 1], nrm64[v, 2], nref)
            for t in range(times):
                ax, ay, az = n5[0, t], n5[1, t], n5[2, t]
                bx, by, bz = nref[0, t], nref[1, t], nref[2, t]
                na = max(np.sqrt(ax * ax + ay * ay + az * az), 1e-30)
                nb = max(np.sqrt(bx * bx + by * by + bz * bz), 1e-30)
                cosine = min(max((ax * bx + ay * by + az * bz) / (na * nb), -1.0), 1.0)
                nerr[t, v] = np.degrees(np.arccos(cosine))
        if velocity:
            if mode == 0:
                chain_state(shared, prev_deltas, src_b, src_nw, ns, x, y, z, acc, prev, k0)
                chain_state(shared, prev_gpu, q_b32, q_nw32, nq32, x32, y32, z32, acc32, prev, k1)
            else:
                set_point(m64, k5, x, y, z, prev, k0)
                set_point(m32, k1, x32, y32, z32, prev, k1)
            if roots:
                _move_state(prev_curve, prev, 1, True)
            for t in range(width):
                dx = (states[5, 0, t] - prev[1, 0, t]) - (states[0, 0, t] - prev[0, 0, t])
                dy = (states[5, 1, t] - prev[1, 1, t]) - (states[0, 1, t] - prev[0, 1, t])
                dz = (states[5, 2, t] - prev[1, 2, t]) - (states[0, 2, t] - prev[0, 2, t])
                e[t] = np.sqrt(dx * dx + dy * dy + dz * dz) / dt
            for t in range(times):
                verr[t, v] = e[t]
