"""Compiled skinners: numba kernels (:func:`bonevat.jit.kernel`) equal to the specification's skinners
within float rounding, in the texels' dtype (float32 texels: float32 arithmetic, as on a GPU).

lbs and matrix: every bone's 3×4 matrix [A | c] is formed once per frame in numpy as
:func:`bonevat.decode.spec.affine_components` forms it (A = s R(q / |q|) or the stored rows, c = p +
(D(p) − p) − A p; B × F work), and the kernel blends each vertex's influences' matrices, M = Σ_k w_k
[A_k | c_k] left to right (from the first product, where dqs's blend starts from zero as np.sum does:
the same value but for the sign of an exact zero), then applies M once: v' = M (v, 1), n' = N n (N the
blended rotations for lbs, the blended A for matrix) normalised as :func:`bonevat.decode.spec.skin_lbs`
normalises it. Where N's tables are bit for bit A's (every matrix bake; an lbs bake whose scales are
all exactly 1, checked per call) the normals take the positions' blended A, formed once, the same bits
as a blend of their own. Influences of zero weight add exact zeros (for finite texels): linear_kernel
skips them, the tiled kernels below add them. That is the specification's expression in another order;
tests/test_compiled_decode.py states the bound.

dqs: the kernel follows :func:`bonevat.decode.spec.skin_dqs` operation by operation (antipodality
sign against the first influence, the blend left to right, division by the real part's norm, the
rotation v + w t + q⃗ × t with t = 2 q⃗ × v and the translation 2 (r_w d⃗ − d_w r⃗ + r⃗ × d⃗)), every
constant in the texels' dtype.

The kernels take the vertices in the outer loop and the frames in the inner one (the tables' innermost,
contiguous axis, so the blends vectorise over frames). Each vertex's skinned rows go contiguously
into a scratch of _BLOCK vertices, which is then written into the (F, V, 3) outputs _GROUP frames at
a time across the block (:func:`_write_block`): the outputs' rows of one frame are far apart, and
visiting fewer of them at a time measured faster than a vertex's whole run of frames. No loop over
frames holds a branch, a choice of normals or a checked division (bonevat.jit compiles with numpy's
error model), so each vectorises.

Up to four influences (the shaders' count; fewer are filled to four with the first's bone at weight
zero, exact zeros in every blend) the kernels read a table tiled by _TILE frames, a row per tile and
bone (:func:`_tiled`), by row index: rows at constant offsets keep LLVM's runtime alias checks within
its limit (one per bone, not per entry), and no vertex makes array slices, whose reference counts
cost a quarter of a loop's time. dqs then runs three loops over a tile's frames (:func:`_dqs_tile`:
signed weights, blend, normalisation and translation; the position's rotation; the normal's), its
antipodality signs computed once per pair of bones (:func:`_dqs_pairs`); lbs and matrix blend
and apply a row of M at a time (:func:`_linear_tile`), with normals only where they take the
positions' blend. Otherwise (more influences; an lbs bake's own normal matrices)
:func:`bonevat.kernels.linear.linear_kernel` (whose blends verify's chain shares: its influences of
nonzero weight gathered once, each frame's entries formed and applied in one pass) and
:func:`_dqs_any_kernel` run. They run on one thread: verify's chain kernel, built the same way,
measured no faster with numba's prange on this machine's 2 shared cores (:mod:`bonevat.verify_kernel`);
the figures are in docs/benchmarks.md ("Compiled decoder alone against a commit").
"""

from __future__ import annotations

from types import MappingProxyType

import numpy as np

from bonevat.decode.spec import affine_components, rotation_components, skin_vertex
from bonevat.jit import kernel
from bonevat.kernels.linear import linear_kernel

#: Frames per tile of the dqs kernel's table: a literal, so that the rows of one bone's tile lie at
#: constant offsets from each other. LLVM then needs one runtime alias check per table pointer in the
#: fused loop over the frames rather than one per row (at the table's runtime stride it needs more
#: than its limit, "too many memory checks", and leaves the loop scalar).
_TILE = 64


@kernel
def _rotate(rx, ry, rz, rw, x, y, z):
    """The point (x, y, z) rotated by the unit quaternion r as skin_dqs rotates it: t = 2 (r⃗ × v),
    v + r_w t + r⃗ × t (2 u as u + u: the same bits, on the adders rather than the multipliers)."""
    ax = ry * z - rz * y
    ay = rz * x - rx * z
    az = rx * y - ry * x
    ax, ay, az = ax + ax, ay + ay, az + az
    return (
        x + rw * ax + (ry * az - rz * ay),
        y + rw * ay + (rz * ax - rx * az),
        z + rw * az + (rx * ay - ry * ax),
    )


#: Vertices per block of the tiled kernels: each vertex of a block is skinned at a tile's frames into
#: a row of its own of the block's scratch (:func:`_dqs_tile`, :func:`_linear_tile`), and the block's
#: rows are then written into the (F, V, 3) outputs a few frames at a time (:func:`_write_block`).
_BLOCK = 128

#: Frames per pass of :func:`_write_block` over a block's vertices.
_GROUP = 4

#: The most bones for which :func:`_dqs_pairs` indexes every (first, other) pair in a table of B²
#: entries; a larger rig's vertices compute their signs each (the same bits, a little slower).
_PAIR_BONES = 512


@kernel
def _sign_row(tab, r, r0, out, g, count, one):
    """out[g, :count] ← +1, or −1 where the real part in the table's row r points away from row
    r0's: the dot product left to right, as np.sum over the four components adds it."""
    zero = one - one
    for f in range(count):
        dot = (
            tab[r, f] * tab[r0, f]
            + tab[r, _TILE + f] * tab[r0, _TILE + f]
            + tab[r, 2 * _TILE + f] * tab[r0, 2 * _TILE + f]
            + tab[r, 3 * _TILE + f] * tab[r0, 3 * _TILE + f]
        )
        out[g, f] = -one if dot < zero else one


@kernel
def _dqs_pairs(bones, table, tiles, one):
    """The antipodality signs by pair of bones, since they depend on the bones alone: ids (V, 3), the
    pair (bones[v, 0], bones[v, k]) of each vertex's influence k ≥ 1, and signs (tiles · P, _TILE),
    ±1 for each of the P pairs at each frame (:func:`_sign_row`)."""
    b = table.shape[0] // tiles
    index = np.full(b * b, -1, np.int32)
    ids = np.empty((bones.shape[0], 3), np.int64)
    first = np.empty(3 * bones.shape[0], np.int64)
    other = np.empty(3 * bones.shape[0], np.int64)
    pairs = 0
    for v in range(bones.shape[0]):
        for k in range(1, 4):
            key = bones[v, 0] * b + bones[v, k]
            if index[key] < 0:
                index[key] = pairs
                first[pairs], other[pairs] = bones[v, 0], bones[v, k]
                pairs += 1
            ids[v, k - 1] = index[key]
    signs = np.empty((tiles * pairs, _TILE), table.dtype)
    for tile in range(tiles):
        for i in range(pairs):
            _sign_row(table, tile * b + other[i], tile * b + first[i], signs, tile * pairs + i, _TILE, one)
    return ids, signs


@kernel
def _blend4(tab, r0, r1, r2, r3, s0, s1, s2, s3, c, f, zero):
    """Component c of the blend of the table's rows r0…r3 at the frame f, left to right from zero."""
    i = c * _TILE + f
    return (((zero + s0 * tab[r0, i]) + s1 * tab[r1, i]) + s2 * tab[r2, i]) + s3 * tab[r3, i]


@kernel
def _dqs_tile(
    tab,
    q0,
    q1,
    q2,
    q3,
    w0,
    w1,
    w2,
    w3,
    signs,
    g1,
    g2,
    g3,
    px,
    py,
    pz,
    nx,
    ny,
    nz,
    one,
    rows,
    j,
    quat,
    count,
    normals,
):
    """rows[j] (6 × _TILE: x, y, z and, with ``normals``, the normal's x, y, z, each _TILE long) ← the
    vertex skinned at the tile's first ``count`` frames by four influences, q0…q3 the rows of their
    bones' tiles in tab (8 × _TILE each: real xyzw, dual xyzw), signs[g1…g3] the antipodality signs
    of influences 1…3 (the first's is +1, its dot product a sum of squares), as
    :func:`bonevat.decode.spec.skin_dqs` computes it, in three loops over the frames: the signed
    weights (w · ±1, exactly ±w), the blend and 1 / √|r|² times each part into quat (8 × _TILE: r,
    d); the translation 2 (r_w d⃗ − d_w r⃗ + r⃗ × d⃗) and the rotation of the position; with
    ``normals``, the normal's rotation (a loop holding the choice of normals measured about 15%
    slower for the whole decoder, the translation in the first loop 3–5% slower, and splitting the
    first loop in two slower)."""
    zero = one - one
    for f in range(count):
        s1, s2, s3 = w1 * signs[g1, f], w2 * signs[g2, f], w3 * signs[g3, f]
        a0 = _blend4(tab, q0, q1, q2, q3, w0, s1, s2, s3, 0, f, zero)
        a1 = _blend4(tab, q0, q1, q2, q3, w0, s1, s2, s3, 1, f, zero)
        a2 = _blend4(tab, q0, q1, q2, q3, w0, s1, s2, s3, 2, f, zero)
        a3 = _blend4(tab, q0, q1, q2, q3, w0, s1, s2, s3, 3, f, zero)
        inv = one / np.sqrt(a0 * a0 + a1 * a1 + a2 * a2 + a3 * a3)
        rx, ry, rz, rw = a0 * inv, a1 * inv, a2 * inv, a3 * inv
        dx = _blend4(tab, q0, q1, q2, q3, w0, s1, s2, s3, 4, f, zero) * inv
        dy = _blend4(tab, q0, q1, q2, q3, w0, s1, s2, s3, 5, f, zero) * inv
        dz = _blend4(tab, q0, q1, q2, q3, w0, s1, s2, s3, 6, f, zero) * inv
        dw = _blend4(tab, q0, q1, q2, q3, w0, s1, s2, s3, 7, f, zero) * inv
        quat[f], quat[_TILE + f], quat[2 * _TILE + f], quat[3 * _TILE + f] = rx, ry, rz, rw
        quat[4 * _TILE + f], quat[5 * _TILE + f], quat[6 * _TILE + f], quat[7 * _TILE + f] = dx, dy, dz, dw
    for f in range(count):
        rx, ry, rz, rw = quat[f], quat[_TILE + f], quat[2 * _TILE + f], quat[3 * _TILE + f]
        dx, dy, dz, dw = quat[4 * _TILE + f], quat[5 * _TILE + f], quat[6 * _TILE + f], quat[7 * _TILE + f]
        tx = rw * dx - dw * rx + (ry * dz - rz * dy)
        ty = rw * dy - dw * ry + (rz * dx - rx * dz)
        tz = rw * dz - dw * rz + (rx * dy - ry * dx)
        x, y, z = _rotate(rx, ry, rz, rw, px, py, pz)
        rows[j, f] = x + (tx + tx)
        rows[j, _TILE + f] = y + (ty + ty)
        rows[j, 2 * _TILE + f] = z + (tz + tz)
    if normals:
        for f in range(count):
            rx, ry, rz, rw = quat[f], quat[_TILE + f], quat[2 * _TILE + f], quat[3 * _TILE + f]
            x, y, z = _rotate(rx, ry, rz, rw, nx, ny, nz)
            rows[j, 3 * _TILE + f] = x
            rows[j, 4 * _TILE + f] = y
            rows[j, 5 * _TILE + f] = z


@kernel
def _write_position(rows, j, f, t, v, pos_out):
    """The frame t of the vertex v in the (F, V, 3) positions ← column f of rows[j]."""
    pos_out[t, v, 0] = rows[j, f]
    pos_out[t, v, 1] = rows[j, _TILE + f]
    pos_out[t, v, 2] = rows[j, 2 * _TILE + f]


@kernel
def _write_both(rows, j, f, t, v, pos_out, nrm_out):
    """The frame t of the vertex v in the (F, V, 3) positions and normals ← column f of rows[j]."""
    _write_position(rows, j, f, t, v, pos_out)
    nrm_out[t, v, 0] = rows[j, 3 * _TILE + f]
    nrm_out[t, v, 1] = rows[j, 4 * _TILE + f]
    nrm_out[t, v, 2] = rows[j, 5 * _TILE + f]


@kernel
def _write_block(rows, t0, count, v0, nb, pos_out, nrm_out, normals):
    """Frames t0… t0 + count of the vertices v0… v0 + nb in the (F, V, 3) outputs ← rows (nb rows of
    :func:`_dqs_tile`'s or :func:`_linear_tile`'s), _GROUP frames at a time across the block: each
    pass writes _GROUP runs of nb consecutive vertices, where a vertex at a time writes 2 × count
    rows _TILE frames apart (measured 10–15% faster for the whole dqs decoder, 25–35% for lbs and
    matrix, with 64 vertices by 4 frames; 128 vertices measured a few per cent faster still, passes
    of 2, 8 or 16 frames and blocks of 16, 32 or 256 vertices no faster). No loop holds the choice
    of normals (a loop holding it measured slower)."""
    whole = count - count % _GROUP
    if normals:
        for g in range(0, whole, _GROUP):
            for j in range(nb):
                for f in range(g, g + _GROUP):
                    _write_both(rows, j, f, t0 + f, v0 + j, pos_out, nrm_out)
        for j in range(nb):
            for f in range(whole, count):
                _write_both(rows, j, f, t0 + f, v0 + j, pos_out, nrm_out)
    else:
        for g in range(0, whole, _GROUP):
            for j in range(nb):
                for f in range(g, g + _GROUP):
                    _write_position(rows, j, f, t0 + f, v0 + j, pos_out)
        for j in range(nb):
            for f in range(whole, count):
                _write_position(rows, j, f, t0 + f, v0 + j, pos_out)


@kernel
def _dqs4_kernel(positions, normals, bones, weights, table, pos_out, nrm_out, one):
    """skin_dqs per vertex and frame for four influences per vertex (:func:`_tiled` table of dual
    quaternions (tiles · B, 8 · _TILE); one = 1 in its dtype): a tile at a time, each block of
    _BLOCK vertices skinned into rows (:func:`_dqs_tile`, reading the table by rows, not slices: a
    slice per bone and vertex costs reference counts, a quarter of the loop's time) and written into
    the (F, V, 3) outputs (:func:`_write_block`). The signs come from :func:`_dqs_pairs` (up to
    _PAIR_BONES bones), else each vertex's own."""
    frames = pos_out.shape[0]
    tiles = (frames + _TILE - 1) // _TILE
    per_tile = table.shape[0] // tiles
    with_normals = nrm_out.shape[0] > 0
    by_pair = per_tile <= _PAIR_BONES
    zero = one - one
    rows = np.empty((_BLOCK, 6 * _TILE), table.dtype)
    quat = np.empty(8 * _TILE, table.dtype)
    own = np.empty((3, _TILE), table.dtype)
    ids = np.zeros((0, 3), np.int64)
    pairs = 0
    signs = own
    if by_pair:
        ids, signs = _dqs_pairs(bones, table, tiles, one)
        pairs = signs.shape[0] // tiles
    vertices = positions.shape[0]
    for tile in range(tiles):
        t0 = tile * _TILE
        count = min(_TILE, frames - t0)
        for v0 in range(0, vertices, _BLOCK):
            nb = min(_BLOCK, vertices - v0)
            for j in range(nb):
                v = v0 + j
                px, py, pz = positions[v, 0], positions[v, 1], positions[v, 2]
                nx, ny, nz = zero, zero, zero
                if with_normals:
                    nx, ny, nz = normals[v, 0], normals[v, 1], normals[v, 2]
                w0, w1, w2, w3 = weights[v, 0], weights[v, 1], weights[v, 2], weights[v, 3]
                q0, q1 = tile * per_tile + bones[v, 0], tile * per_tile + bones[v, 1]
                q2, q3 = tile * per_tile + bones[v, 2], tile * per_tile + bones[v, 3]
                if by_pair:
                    g1, g2, g3 = tile * pairs + ids[v, 0], tile * pairs + ids[v, 1], tile * pairs + ids[v, 2]
                else:
                    _sign_row(table, q1, q0, own, 0, count, one)
                    _sign_row(table, q2, q0, own, 1, count, one)
                    _sign_row(table, q3, q0, own, 2, count, one)
                    g1, g2, g3 = 0, 1, 2
                _dqs_tile(
                    table,
                    q0,
                    q1,
                    q2,
                    q3,
                    w0,
                    w1,
                    w2,
                    w3,
                    signs,
                    g1,
                    g2,
                    g3,
                    px,
                    py,
                    pz,
                    nx,
                    ny,
                    nz,
                    one,
                    rows,
                    j,
                    quat,
                    count,
                    with_normals,
                )
            _write_block(rows, t0, count, v0, nb, pos_out, nrm_out, with_normals)


@kernel
def _dqs_rows(acc, px, py, pz, nx, ny, nz, two, rows, count):
    """rows[:count] (3 or 6, F) ← the position (and, count 6, the normal) skinned by the blended
    dual quaternions acc (8, F), as :func:`bonevat.decode.spec.skin_dqs` computes them (one loop
    for either count: no branch in a loop)."""
    one = two / two
    if count == 6:
        for f in range(acc.shape[1]):
            inv = one / np.sqrt(
                acc[0, f] * acc[0, f] + acc[1, f] * acc[1, f] + acc[2, f] * acc[2, f] + acc[3, f] * acc[3, f]
            )
            rx, ry, rz, rw = acc[0, f] * inv, acc[1, f] * inv, acc[2, f] * inv, acc[3, f] * inv
            dx, dy, dz, dw = acc[4, f] * inv, acc[5, f] * inv, acc[6, f] * inv, acc[7, f] * inv
            x, y, z = _rotate(rx, ry, rz, rw, px, py, pz)
            # plus the translation 2 (r_w d⃗ − d_w r⃗ + r⃗ × d⃗)
            rows[0, f] = x + two * (rw * dx - dw * rx + (ry * dz - rz * dy))
            rows[1, f] = y + two * (rw * dy - dw * ry + (rz * dx - rx * dz))
            rows[2, f] = z + two * (rw * dz - dw * rz + (rx * dy - ry * dx))
            rows[3, f], rows[4, f], rows[5, f] = _rotate(rx, ry, rz, rw, nx, ny, nz)
    else:
        for f in range(acc.shape[1]):
            inv = one / np.sqrt(
                acc[0, f] * acc[0, f] + acc[1, f] * acc[1, f] + acc[2, f] * acc[2, f] + acc[3, f] * acc[3, f]
            )
            rx, ry, rz, rw = acc[0, f] * inv, acc[1, f] * inv, acc[2, f] * inv, acc[3, f] * inv
            dx, dy, dz, dw = acc[4, f] * inv, acc[5, f] * inv, acc[6, f] * inv, acc[7, f] * inv
            x, y, z = _rotate(rx, ry, rz, rw, px, py, pz)
            rows[0, f] = x + two * (rw * dx - dw * rx + (ry * dz - rz * dy))
            rows[1, f] = y + two * (rw * dy - dw * ry + (rz * dx - rx * dz))
            rows[2, f] = z + two * (rw * dz - dw * rz + (rx * dy - ry * dx))


@kernel
def _dqs_any_kernel(positions, normals, bones, weights, dq, pos_out, nrm_out, two):
    """skin_dqs per vertex and frame for any count of influences (:func:`_dqs4_kernel` is the
    faster one for up to four): dq (B, 8, F) real xyzw, dual xyzw by frame; two = 2 in their
    dtype. Frames are the innermost, contiguous axis, and every loop over them is free of branches
    and writes contiguous rows (the signed weights, the blend, the skinned rows), so each vectorises;
    the rows are copied into the (F, V, 3) outputs at the end."""
    frames = dq.shape[2]
    influences = bones.shape[1]
    with_normals = nrm_out.shape[0] > 0
    zero = two - two
    one = two / two
    acc = np.empty((8, frames), dq.dtype)
    signed = np.empty((influences, frames), dq.dtype)
    rows = np.empty((6, frames), dq.dtype)
    for v in range(positions.shape[0]):
        first = dq[bones[v, 0]]
        for k in range(influences):
            q = dq[bones[v, k]]
            wk = weights[v, k]
            for f in range(frames):
                dot = (
                    q[0, f] * first[0, f]
                    + q[1, f] * first[1, f]
                    + q[2, f] * first[2, f]
                    + q[3, f] * first[3, f]
                )
                signed[k, f] = wk * (-one if dot < zero else one)
        # the blend left to right, four or two influences per pass over acc (the same sums)
        acc[:] = zero
        k = 0
        while k + 3 < influences:
            q0, q1, q2, q3 = dq[bones[v, k]], dq[bones[v, k + 1]], dq[bones[v, k + 2]], dq[bones[v, k + 3]]
            s0, s1, s2, s3 = signed[k], signed[k + 1], signed[k + 2], signed[k + 3]
            for c in range(8):
                for f in range(frames):
                    acc[c, f] = (((acc[c, f] + s0[f] * q0[c, f]) + s1[f] * q1[c, f]) + s2[f] * q2[c, f]) + s3[
                        f
                    ] * q3[c, f]
            k += 4
        while k < influences:
            q0, s0 = dq[bones[v, k]], signed[k]
            for c in range(8):
                for f in range(frames):
                    acc[c, f] += s0[f] * q0[c, f]
            k += 1
        px, py, pz = positions[v, 0], positions[v, 1], positions[v, 2]
        if with_normals:
            _dqs_rows(acc, px, py, pz, normals[v, 0], normals[v, 1], normals[v, 2], two, rows, 6)
        else:
            _dqs_rows(acc, px, py, pz, zero, zero, zero, two, rows, 3)
        if with_normals:
            for f in range(frames):
                pos_out[f, v, 0] = rows[0, f]
                pos_out[f, v, 1] = rows[1, f]
                pos_out[f, v, 2] = rows[2, f]
                nrm_out[f, v, 0] = rows[3, f]
                nrm_out[f, v, 1] = rows[4, f]
                nrm_out[f, v, 2] = rows[5, f]
        else:
            for f in range(frames):
                pos_out[f, v, 0] = rows[0, f]
                pos_out[f, v, 1] = rows[1, f]
                pos_out[f, v, 2] = rows[2, f]


@kernel
def _entry4(tab, r0, r1, r2, r3, w0, w1, w2, w3, j, f):
    """Entry j of the blend of the table's rows r0…r3 at the frame f, left to right from the first
    product (not from zero as dqs's blend: one addition fewer, and the same value but for the sign
    of an exact zero, which the rounding bound of lbs and matrix leaves free)."""
    i = j * _TILE + f
    return ((w0 * tab[r0, i] + w1 * tab[r1, i]) + w2 * tab[r2, i]) + w3 * tab[r3, i]


@kernel
def _linear_tile(tab, q0, q1, q2, q3, w0, w1, w2, w3, px, py, pz, nx, ny, nz, tiny, rows, j, count, normals):
    """rows[j] (6 × _TILE, as :func:`_dqs_tile`'s) ← the vertex skinned at the tile's first ``count``
    frames by the blend M of four influences' [A | c], q0…q3 the rows of their bones' tiles in tab
    (12 × _TILE each), a row of M at a time: M (p, 1) and, with ``normals``, the blend's A applied
    to n and normalised, max(|A n|, tiny) as a select; the operations, in their order, of
    :func:`bonevat.kernels.linear.skin_point_normal` and of linear_kernel's normalisation, but for
    each entry's blend starting from its first product (:func:`_entry4`)."""
    one = tiny / tiny
    for i in range(3):
        r = 4 * i
        if normals:
            for f in range(count):
                m0 = _entry4(tab, q0, q1, q2, q3, w0, w1, w2, w3, r, f)
                m1 = _entry4(tab, q0, q1, q2, q3, w0, w1, w2, w3, r + 1, f)
                m2 = _entry4(tab, q0, q1, q2, q3, w0, w1, w2, w3, r + 2, f)
                m3 = _entry4(tab, q0, q1, q2, q3, w0, w1, w2, w3, r + 3, f)
                rows[j, i * _TILE + f] = m0 * px + m1 * py + m2 * pz + m3
                rows[j, (3 + i) * _TILE + f] = m0 * nx + m1 * ny + m2 * nz
        else:
            for f in range(count):
                m0 = _entry4(tab, q0, q1, q2, q3, w0, w1, w2, w3, r, f)
                m1 = _entry4(tab, q0, q1, q2, q3, w0, w1, w2, w3, r + 1, f)
                m2 = _entry4(tab, q0, q1, q2, q3, w0, w1, w2, w3, r + 2, f)
                m3 = _entry4(tab, q0, q1, q2, q3, w0, w1, w2, w3, r + 3, f)
                rows[j, i * _TILE + f] = m0 * px + m1 * py + m2 * pz + m3
    if normals:
        for f in range(count):
            x, y, z = rows[j, 3 * _TILE + f], rows[j, 4 * _TILE + f], rows[j, 5 * _TILE + f]
            length = np.sqrt(x * x + y * y + z * z)
            inv = one / (tiny if tiny > length else length)
            rows[j, 3 * _TILE + f] = x * inv
            rows[j, 4 * _TILE + f] = y * inv
            rows[j, 5 * _TILE + f] = z * inv


@kernel
def _linear4_kernel(positions, normals, bones, weights, table, pos_out, nrm_out, tiny):
    """The lbs and matrix decoder for four influences per vertex whose normals take the positions'
    blend: :func:`_tiled` rows of [A | c] (tiles · B, 12 · _TILE), a tile at a time, each block of
    _BLOCK vertices skinned into rows (:func:`_linear_tile`) and written into the (F, V, 3) outputs
    (:func:`_write_block`); tiny = 1e-30 in their dtype."""
    frames = pos_out.shape[0]
    tiles = (frames + _TILE - 1) // _TILE
    per_tile = table.shape[0] // tiles
    with_normals = nrm_out.shape[0] > 0
    zero = tiny - tiny
    rows = np.empty((_BLOCK, 6 * _TILE), table.dtype)
    vertices = positions.shape[0]
    for tile in range(tiles):
        t0 = tile * _TILE
        count = min(_TILE, frames - t0)
        for v0 in range(0, vertices, _BLOCK):
            nb = min(_BLOCK, vertices - v0)
            for j in range(nb):
                v = v0 + j
                px, py, pz = positions[v, 0], positions[v, 1], positions[v, 2]
                nx, ny, nz = zero, zero, zero
                if with_normals:
                    nx, ny, nz = normals[v, 0], normals[v, 1], normals[v, 2]
                w0, w1, w2, w3 = weights[v, 0], weights[v, 1], weights[v, 2], weights[v, 3]
                q0, q1 = tile * per_tile + bones[v, 0], tile * per_tile + bones[v, 1]
                q2, q3 = tile * per_tile + bones[v, 2], tile * per_tile + bones[v, 3]
                _linear_tile(
                    table,
                    q0,
                    q1,
                    q2,
                    q3,
                    w0,
                    w1,
                    w2,
                    w3,
                    px,
                    py,
                    pz,
                    nx,
                    ny,
                    nz,
                    tiny,
                    rows,
                    j,
                    count,
                    with_normals,
                )
            _write_block(rows, t0, count, v0, nb, pos_out, nrm_out, with_normals)


def _tiled(table):
    """A per-bone table (B, R, F) as :func:`_dqs4_kernel` reads it: (tiles · B, R · _TILE), a row per tile
    and bone (its R entries, each _TILE frames long), frames padded with zeros (never read) to whole
    tiles."""
    b, r, f = table.shape
    tiles = -(-f // _TILE)
    if f == _TILE:
        return np.ascontiguousarray(table).reshape(b, r * f)
    padded = np.zeros((b, r, tiles * _TILE), table.dtype)
    padded[..., :f] = table
    return np.ascontiguousarray(padded.reshape(b, r, tiles, _TILE).transpose(2, 0, 1, 3)).reshape(
        tiles * b, -1
    )


def _four(bones, weights):
    """Bones and weights (V, K ≤ 4) as four influences: the first's bone at weight zero fills the
    rest, adding exact zeros (±0 · entry) to every blend, which leaves its bits (a blend from +0 is
    never −0; for finite tables)."""
    k = bones.shape[1]
    if k == 4:
        return bones, weights
    fill = np.repeat(bones[:, :1], 4 - k, axis=1)
    zeros = np.zeros((len(weights), 4 - k), weights.dtype)
    return np.concatenate([bones, fill], axis=1), np.concatenate([weights, zeros], axis=1)


def _inputs(positions, normals, bones, weights, texels, limit: int):
    """The kernels' operands: texels flattened to (F, B, T, 4), vertices in the texels' dtype, bones
    int64 checked against ``limit`` (the kernels do not check indices)."""
    dt = texels.dtype
    tx = texels.reshape((-1, *texels.shape[-3:]))
    b = np.ascontiguousarray(bones, dtype=np.int64)
    if b.size and (b.min() < 0 or b.max() >= limit):
        raise IndexError(f"bone indices must lie in [0, {limit})")
    pos = np.ascontiguousarray(positions, dtype=dt)
    w = np.ascontiguousarray(weights, dtype=dt)
    nrm_in = np.zeros((0, 3), dt) if normals is None else np.ascontiguousarray(normals, dtype=dt)
    return tx, pos, nrm_in, b, w


def _outputs(frames: int, vertices: int, normals: bool, dtype):
    """The skinners' (F, V, 3) outputs, positions and normals ((0, V, 3) without normals). With
    normals both are halves of one allocation: the first touches of a call's fresh output memory
    are a large part of its time, and cost less in one allocation than in two (docs/benchmarks.md,
    "Compiled decoder alone against a commit", measures it with the fused output pass and the
    shared normals' blend). The normals then hold the positions' memory while either lives."""
    if not normals:
        return np.empty((frames, vertices, 3), dtype), np.empty((0, vertices, 3), dtype)
    both = np.empty((2, frames, vertices, 3), dtype)
    return both[0], both[1]


def linear_tables(mode: str, texels: np.ndarray, pivots: np.ndarray, normals: bool = True):
    """The linear kernel's per-bone tables of texels (F, B, T, 4) (B no more than the pivots'): rows
    of [A | c] (B, 12, F) and, with normals, the normals' matrices (B, 9, F) (lbs: R(q / |q|);
    matrix: A), in the texels' dtype, as the specification's affine_components and
    rotation_components form them."""
    dt = texels.dtype
    f, b = texels.shape[0], texels.shape[1]
    comps = affine_components(mode, texels, pivots[:b], dtype=dt)  # (3, 4, F, B)
    mats = np.ascontiguousarray(comps.transpose(3, 0, 1, 2)).reshape(b, 12, f)
    if not normals:
        return mats, np.zeros((b, 9, f), dt)
    lin = rotation_components(np.moveaxis(texels[:, :, 1, :], -1, 0)) if mode == "lbs" else comps[:, :3]
    return mats, np.ascontiguousarray(lin.transpose(3, 0, 1, 2)).reshape(b, 9, f)


def blend_tables(positions, normals, bones, weights, mats, nmats, shared=None):
    """Positions (F, V, 3) and normals (F, V, 3) or None of vertices (V, 3) in the tables' dtype,
    bones (V, K) int64 within the tables' bones (unchecked), weights (V, K), skinned by
    :func:`linear_tables`' tables, as the compiled lbs and matrix skinners compute them. ``shared``
    True says nmats equal mats' 3×3 parts (nmats is then not read); None compares them."""
    dt = mats.dtype
    f = mats.shape[2]
    pos_out, nrm_out = _outputs(f, len(positions), normals is not None, dt)
    nrm_in = np.zeros((0, 3), dt) if normals is None else normals
    b = len(mats)
    # the normals' matrices equal to the positions' 3×3 parts (a matrix bake's, an lbs bake's of unit
    # scales): the positions' blend holds theirs, bit for bit
    if shared is None:
        shared = normals is not None and np.array_equal(
            nmats, mats.reshape(b, 3, 4, f)[:, :, :3].reshape(b, 9, f)
        )
    if f and len(positions):
        linear_kernel(
            positions, nrm_in, bones, weights, mats, nmats, pos_out, nrm_out, dt.type(1e-30), shared
        )
    return pos_out, (None if normals is None else nrm_out)


def _linear(mode: str):
    def skin(positions, normals, bones, weights, texels, pivots):
        piv = np.asarray(pivots)
        limit = min(texels.shape[-3], len(piv))
        tx, pos, nrm_in, b, w = _inputs(positions, normals, bones, weights, texels, limit)
        tab = tx[:, :limit]
        # the normals' matrices are the positions' 3×3 parts A in a matrix bake, and in an lbs bake
        # whose scales are all exactly 1 (A = 1 · R, R's bits): their blend is then the positions'
        shared = normals is not None and (mode == "matrix" or bool(np.all(tab[:, :, 0, 3] == 1)))
        mats, nmats = linear_tables(mode, tab, piv, normals is not None and not shared)
        if b.shape[1] <= 4 and (normals is None or shared):
            pos_out, nrm_out = _outputs(len(tx), len(pos), normals is not None, tx.dtype)
            if len(tx) and len(pos):
                b4, w4 = _four(b, w)
                _linear4_kernel(pos, nrm_in, b4, w4, _tiled(mats), pos_out, nrm_out, tx.dtype.type(1e-30))
            nrm_out = None if normals is None else nrm_out
        else:
            pos_out, nrm_out = blend_tables(
                pos, None if normals is None else nrm_in, b, w, mats, nmats, shared
            )
        shape = (*texels.shape[:-3], len(positions), 3)
        return pos_out.reshape(shape), (None if nrm_out is None else nrm_out.reshape(shape))

    skin.__name__ = f"skin_{mode}_compiled"
    skin.__doc__ = (
        f":func:`bonevat.decode.spec.skin_{mode}` compiled (see the module's head): the same result within"
        " float rounding."
    )
    return skin


skin_lbs_compiled = _linear("lbs")
skin_matrix_compiled = _linear("matrix")


def skin_dqs_compiled(positions, normals, bones, weights, texels, pivots=None):
    """:func:`bonevat.decode.spec.skin_dqs` compiled (see the module's head): the same operations
    in the same order, the same bits as it (for finite texels)."""
    tx, pos, nrm_in, b, w = _inputs(positions, normals, bones, weights, texels, texels.shape[-3])
    dt = tx.dtype
    pos_out, nrm_out = _outputs(len(tx), len(pos), normals is not None, dt)
    if len(tx) and len(pos):
        # (B, 8, F): real xyzw, dual xyzw by frame
        dq = np.ascontiguousarray(tx[:, :, :2, :].transpose(1, 2, 3, 0)).reshape(tx.shape[1], 8, len(tx))
        if b.shape[1] <= 4:
            b4, w4 = _four(b, w)
            _dqs4_kernel(pos, nrm_in, b4, w4, _tiled(dq), pos_out, nrm_out, dt.type(1.0))
        else:
            _dqs_any_kernel(pos, nrm_in, b, w, dq, pos_out, nrm_out, dt.type(2.0))
    shape = (*texels.shape[:-3], len(positions), 3)
    return pos_out.reshape(shape), (None if normals is None else nrm_out.reshape(shape))


#: The compiled skinners by mode (vertex VAT needs no arithmetic: the specification's).
COMPILED_SKINNERS = MappingProxyType(
    {
        "lbs": skin_lbs_compiled,
        "matrix": skin_matrix_compiled,
        "dqs": skin_dqs_compiled,
        "vertex": skin_vertex,
    }
)
