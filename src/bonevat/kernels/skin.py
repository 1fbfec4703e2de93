"""Compiled skinners of the bake's measurements: the rate search's midpoint error, the accuracy pass's
errors of the linear modes, and the weights chooser's rounding errors.

Each function here computes what one numpy function computes, the numpy function being the
specification it is tested against (tests/test_kernels.py):

* :func:`linear_skin_norms` — :func:`bonevat.stages.grids.linear_skin_norms`;
* :func:`linear_clip_pass` — the vertex × frame part of :func:`bonevat.accuracy.linear_clip_errors`;
* :func:`rounding_errors` — :func:`bonevat.encode.optweights.rounding_errors`.

Every skin is a sum over a vertex's four influences of w · M · (x, y, z, 1), M a bone's 3×4 matrix at
a frame. The kernels keep the per-bone matrices component-major, frames last, (B, ..., 3, 4, F), so
that the innermost loop runs over consecutive frames of one bone and compiles to vector
instructions; the numpy versions instead multiply dense rows of weights by all bones' matrices (BLAS
products mostly of zeros) and reduce the results in further passes. All arithmetic is float64.
"""

from __future__ import annotations

import numpy as np

from bonevat.jit import kernel

#: Frames a kernel works through at once: the per-bone matrices of a chunk stay in cache while
#: every vertex reads them (B × 12 × FRAMES_PER_PASS values, 0.75 MiB of float64 for 128 bones);
#: longer runs of frames measured no faster.
FRAMES_PER_PASS = 64


def _frames_last(mats: np.ndarray) -> np.ndarray:
    """(F, B, 3, 4) per-frame bone matrices → (B, 3, 4, F) contiguous float64."""
    return np.ascontiguousarray(np.asarray(mats, dtype=np.float64).transpose(1, 2, 3, 0))


@kernel(inline="always")
def _skin_frames(positions, bones, weights, v, table, f0, f1, acc):  # pragma: no cover - compiled
    """acc[c, f − f0] = Σ_i w_i table[b_i, c, :, f] · (x_v, 1) for f0 ≤ f < f1: vertex v's skinned
    difference, influence by influence in order; each matrix entry's row of frames is sliced once
    per influence, so the loop over frames reads consecutive values (and vectorises)."""
    n = f1 - f0
    acc[:] = 0.0
    x, y, z = positions[v, 0], positions[v, 1], positions[v, 2]
    for i in range(bones.shape[1]):
        w = weights[v, i]
        if w == 0.0:
            continue
        b = bones[v, i]
        wx, wy, wz = w * x, w * y, w * z
        for c in range(3):
            r0 = table[b, c, 0, f0:f1]
            r1 = table[b, c, 1, f0:f1]
            r2 = table[b, c, 2, f0:f1]
            r3 = table[b, c, 3, f0:f1]
            a = acc[c]
            for f in range(n):
                a[f] += ((r0[f] * wx + r1[f] * wy) + r2[f] * wz) + r3[f] * w


@kernel
def _skin_norms_max(positions, bones, weights, order, table, step, group, out):  # pragma: no cover
    """out[v, group[f]] = max(out[v, group[f]], |Σ_i w_i table[b_i, :, :, f] (x_v, 1)|²) over the
    frames f of ``table`` (B, 3, 4, F), ``step`` frames at a time, for the vertices v in ``order``;
    group (F,) each frame's column of ``out`` (V, G), −1: left out. Each frame's sums are formed
    in one order whatever the step (so the step does not change a bit); the inner loop reads one
    matrix entry's row of consecutive frames, sliced once per influence, which LLVM vectorises."""
    frames = table.shape[3]
    acc = np.empty((3, min(step, frames)))
    for f0 in range(0, frames, step):
        f1 = min(frames, f0 + step)
        n = f1 - f0
        for j in range(order.shape[0]):
            v = order[j]
            _skin_frames(positions, bones, weights, v, table, f0, f1, acc)
            row = out[v]
            for f in range(n):
                s = acc[0, f] * acc[0, f] + acc[1, f] * acc[1, f] + acc[2, f] * acc[2, f]
                g = group[f0 + f]
                if g >= 0 and s > row[g]:
                    row[g] = s


def linear_skin_norms(positions, bones, weights, delta: np.ndarray, groups=None) -> np.ndarray:
    """(V,) the largest |Σ_i w_i ΔM_{b_i}(f) (x, 1)| over the frames f of ``delta`` (F, B, 3, 4);
    (V, G) the largest over each run of frames from ``groups`` (G first frames, increasing; frames
    before the first are left out) when given: :func:`bonevat.stages.grids.linear_skin_norms` of the
    same vertex set."""
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    bones = np.ascontiguousarray(bones, dtype=np.int64)
    weights = np.ascontiguousarray(weights, dtype=np.float64)
    if groups is None:
        group = np.zeros(len(delta), dtype=np.int64)
        out = np.zeros((len(positions), 1))
    else:
        group = np.searchsorted(np.asarray(groups), np.arange(len(delta)), side="right") - 1
        out = np.zeros((len(positions), len(groups)))
    order = np.lexsort(bones.T[::-1])  # vertices sharing bones in a row: their matrices stay in cache
    table = delta[:, :, :3].transpose(1, 2, 3, 0)  # frames last: a view where delta is one
    if table.dtype != np.float64 or not table.flags.c_contiguous:  # (the rate search's differences are)
        table = _frames_last(delta[:, :, :3])
    if len(delta):
        _skin_norms_max(positions, bones, weights, order, table, FRAMES_PER_PASS, group, out)
    out = np.sqrt(out)
    return out[:, 0] if groups is None else out


@kernel
def _skin_norms_runs(
    positions, bones, weights, order, table, firsts, ends, want, step, out
):  # pragma: no cover
    """out[v, g] = max(out[v, g], |Σ_i w_i table[b_i, :, :, f] (x_v, 1)|²) over the frames
    firsts[g] ≤ f < ends[g] of ``table`` (B, 3, 4, F), for the vertices v in ``order`` and the runs g
    with want[v, g]: :func:`_skin_norms_max`'s sums, frame by frame in the same order, run by run
    (each run's matrices stay in cache while its vertices read them)."""
    acc = np.empty((3, step))
    for g in range(firsts.shape[0]):
        for f0 in range(firsts[g], ends[g], step):
            f1 = min(ends[g], f0 + step)
            n = f1 - f0
            for j in range(order.shape[0]):
                v = order[j]
                if not want[v, g]:
                    continue
                _skin_frames(positions, bones, weights, v, table, f0, f1, acc)
                best = out[v, g]
                for f in range(n):
                    s = acc[0, f] * acc[0, f] + acc[1, f] * acc[1, f] + acc[2, f] * acc[2, f]
                    if s > best:
                        best = s
                out[v, g] = best


def skin_norms_by_run(positions, bones, weights, delta: np.ndarray, groups, want: np.ndarray) -> np.ndarray:
    """(V, G) :func:`linear_skin_norms` ``(…, delta, groups)`` where ``want`` (V, G) bool, zero
    elsewhere: each vertex measured over the runs of frames asked of it alone, every value the one
    the whole measure finds, bit for bit (the same sums per frame; a maximum does not depend on the
    frames beside it)."""
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    bones = np.ascontiguousarray(bones, dtype=np.int64)
    weights = np.ascontiguousarray(weights, dtype=np.float64)
    firsts = np.asarray(groups, dtype=np.int64)
    ends = np.append(firsts[1:], len(delta)).astype(np.int64)
    out = np.zeros((len(positions), len(firsts)))
    order = np.lexsort(bones.T[::-1])
    table = delta[:, :, :3].transpose(1, 2, 3, 0)
    if table.dtype != np.float64 or not table.flags.c_contiguous:
        table = _frames_last(delta[:, :, :3])
    if len(delta):
        want = np.ascontiguousarray(want, dtype=np.bool_)
        _skin_norms_runs(positions, bones, weights, order, table, firsts, ends, want, FRAMES_PER_PASS, out)
    return np.sqrt(out)


@kernel(inline="always")
def _square(a0, a1, a2, f):  # pragma: no cover - compiled
    x, y, z = np.float64(a0[f]), np.float64(a1[f]), np.float64(a2[f])
    return (x * x + y * y) + z * z


@kernel(inline="always")
def _largest_square(a0, a1, a2, frames, best):  # pragma: no cover - compiled
    """max(best, max over f < frames of (x² + y²) + z²), (x, y, z) = (a0, a1, a2)[f] in float64: a
    scan of the frames in four interleaved lanes, each a running maximum of its own frames (so four
    independent chains where one scan waits on each comparison; LLVM vectorises no maximum of floats
    without fast-math). The same value as one scan in frame order: a maximum does not depend on the
    order, a NaN square is passed over by each lane's comparison as by the scan's, and the squares
    are never −0, so equal values have equal bits."""
    b0 = b1 = b2 = b3 = best
    f = 0
    while f + 4 <= frames:
        q0, q1 = _square(a0, a1, a2, f), _square(a0, a1, a2, f + 1)
        q2, q3 = _square(a0, a1, a2, f + 2), _square(a0, a1, a2, f + 3)
        b0 = q0 if q0 > b0 else b0
        b1 = q1 if q1 > b1 else b1
        b2 = q2 if q2 > b2 else b2
        b3 = q3 if q3 > b3 else b3
        f += 4
    while f < frames:
        q0 = _square(a0, a1, a2, f)
        b0 = q0 if q0 > b0 else b0
        f += 1
    b0 = b1 if b1 > b0 else b0
    b0 = b2 if b2 > b0 else b0
    return b3 if b3 > b0 else b0


@kernel(inline="always")
def _decoded_bounds(e, d, q, frames, lo, hi):  # pragma: no cover - compiled
    """(min, max) of lo, hi and the float32 values (e[f] + d[f]) + q[f] over f < frames, as float64:
    four interleaved lanes, as :func:`_largest_square`, in float32 (its widening keeps order and
    bits; lo and hi are float32 values or ±inf). Equal values have equal bits except ±0, which a
    lane scan could pick in another order than one scan in frame order: a zero bound is found again
    by that one scan (the sums here are never −0: each sum starts from +0, and a zero sum of two
    floats rounds to +0, but the rescan keeps this exact for any input)."""
    l0 = l1 = l2 = l3 = np.float32(lo)
    h0 = h1 = h2 = h3 = np.float32(hi)
    f = 0
    while f + 4 <= frames:
        g0, g1 = (e[f] + d[f]) + q[f], (e[f + 1] + d[f + 1]) + q[f + 1]
        g2, g3 = (e[f + 2] + d[f + 2]) + q[f + 2], (e[f + 3] + d[f + 3]) + q[f + 3]
        l0 = g0 if g0 < l0 else l0
        l1 = g1 if g1 < l1 else l1
        l2 = g2 if g2 < l2 else l2
        l3 = g3 if g3 < l3 else l3
        h0 = g0 if g0 > h0 else h0
        h1 = g1 if g1 > h1 else h1
        h2 = g2 if g2 > h2 else h2
        h3 = g3 if g3 > h3 else h3
        f += 4
    while f < frames:
        g0 = (e[f] + d[f]) + q[f]
        l0 = g0 if g0 < l0 else l0
        h0 = g0 if g0 > h0 else h0
        f += 1
    l0 = l1 if l1 < l0 else l0
    l0 = l2 if l2 < l0 else l0
    l0 = l3 if l3 < l0 else l0
    h0 = h1 if h1 > h0 else h0
    h0 = h2 if h2 > h0 else h0
    h0 = h3 if h3 > h0 else h0
    if l0 != 0.0 and h0 != 0.0:
        return np.float64(l0), np.float64(h0)
    for f in range(frames):
        g = np.float64((e[f] + d[f]) + q[f])
        if g < lo:
            lo = g
        if g > hi:
            hi = g
    return lo, hi


@kernel
def _clip_pass(positions, bones, weights, order, table, fit, drift, vlo, vhi):  # pragma: no cover
    """One chunk of frames of the accuracy pass, in float32 as its specification's products are.
    table (B, 4, K, 3, F) float32, [b, j, k, c, f] the entry (c, j) of bone b's matrix of kind k at
    frame f: kind 0 the exact deltas D, 1 the fit's difference D_fit − D, 2 + p precision p's
    D_p − D_fit (each matrix column's K × 3 × F values in one row, so that one influence's products
    are one loop over them all). Per vertex v (in ``order``) over the frames: fit[v] the largest
    |y_1|², drift[p, v] of |y_{2+p}|², vlo / vhi[p, v] the bounds of (y_0 + y_1) + y_{2+p}, with
    y_k = Σ_i w_i table[b_i, :, k] (x_v, 1)."""
    kinds, frames = table.shape[2], table.shape[4]
    n = kinds * 3 * frames
    rows = table.reshape(table.shape[0], 4, n)
    flat = np.empty(n, np.float32)
    acc = flat.reshape(kinds, 3, frames)
    for j in range(order.shape[0]):
        v = order[j]
        flat[:] = 0.0
        x, y, z = positions[v, 0], positions[v, 1], positions[v, 2]
        for i in range(bones.shape[1]):
            w = weights[v, i]
            if w == 0.0:
                continue
            b = bones[v, i]
            wx, wy, wz, w1 = np.float32(w * x), np.float32(w * y), np.float32(w * z), np.float32(w)
            m0, m1, m2, m3 = rows[b, 0], rows[b, 1], rows[b, 2], rows[b, 3]
            for f in range(n):
                flat[f] += ((m0[f] * wx + m1[f] * wy) + m2[f] * wz) + m3[f] * w1
        fit[v] = _largest_square(acc[1, 0], acc[1, 1], acc[1, 2], frames, fit[v])
        for p in range(kinds - 2):
            k = 2 + p
            drift[p, v] = _largest_square(acc[k, 0], acc[k, 1], acc[k, 2], frames, drift[p, v])
            for c in range(3):
                vlo[p, v, c], vhi[p, v, c] = _decoded_bounds(
                    acc[0, c], acc[1, c], acc[k, c], frames, vlo[p, v, c], vhi[p, v, c]
                )


@kernel
def _lod_pass(positions, bones, weights, sel, lod_bones, lod_weights, table, out):  # pragma: no cover
    """out[s] = max(out[s], max over f of |Σ_i (wk_i − w_i) D_{b_i} x + Σ_i wk_i (D_fit − D)_{bk_i} x|²)
    for the vertices sel[s], the k kept influences (bk, wk) (the first k of the vertex's) renormalised:
    the k-influence fitted skin less the exact one, in float32. table as in :func:`_clip_pass`."""
    frames = table.shape[4]
    n = 3 * frames
    rows = table.reshape(table.shape[0], 4, table.shape[2] * n)  # kind k's values: [k n, (k + 1) n)
    kept = lod_bones.shape[1]
    flat = np.empty(n, np.float32)
    acc = flat.reshape(3, frames)
    for s in range(sel.shape[0]):
        v = sel[s]
        flat[:] = 0.0
        x, y, z = positions[v, 0], positions[v, 1], positions[v, 2]
        for i in range(bones.shape[1]):
            # (X_k − X) D: the kept influences' weight change, the dropped ones' whole weight
            w = (lod_weights[s, i] if i < kept else 0.0) - weights[v, i]
            if w == 0.0:
                continue
            b = bones[v, i]
            wx, wy, wz, w1 = np.float32(w * x), np.float32(w * y), np.float32(w * z), np.float32(w)
            m0, m1, m2, m3 = rows[b, 0, :n], rows[b, 1, :n], rows[b, 2, :n], rows[b, 3, :n]
            for f in range(n):
                flat[f] += ((m0[f] * wx + m1[f] * wy) + m2[f] * wz) + m3[f] * w1
        for i in range(kept):
            w = lod_weights[s, i]
            if w == 0.0:
                continue
            b = lod_bones[s, i]
            wx, wy, wz, w1 = np.float32(w * x), np.float32(w * y), np.float32(w * z), np.float32(w)
            m0, m1, m2, m3 = (
                rows[b, 0, n : 2 * n],
                rows[b, 1, n : 2 * n],
                rows[b, 2, n : 2 * n],
                rows[b, 3, n : 2 * n],
            )
            for f in range(n):
                flat[f] += ((m0[f] * wx + m1[f] * wy) + m2[f] * wz) + m3[f] * w1
        out[s] = _largest_square(acc[0], acc[1], acc[2], frames, out[s])


def linear_clip_pass(positions, bones, weights, mats: list[np.ndarray], lods: dict, budget_frames: int = 0):
    """The vertex × frame part of :func:`bonevat.accuracy.linear_clip_errors` over every frame of
    ``mats``: [D, D_fit − D, D_p − D_fit for each precision p], each (3, 4, F, B) component-major.
    lods : {k: (vertices (S,), bones (S, k), weights (S, k))} (:func:`bonevat.accuracy.lod_inputs`).

    → fit (V,), drift (P, V), vlo (P, V, 3), vhi (P, V, 3) and {k: (S,)}: each vertex's largest fit
    error and drift over the frames, the bounds of what each precision decodes, each LOD's largest
    error (distances, not squares)."""
    kinds, frames = len(mats), mats[0].shape[2]

    def tables(f0, n):
        table = np.empty((mats[0].shape[3], 4, kinds, 3, n), np.float32)
        for k, m in enumerate(mats):
            table[:, :, k] = m[:, :, f0 : f0 + n].transpose(3, 1, 0, 2)
        return table

    return _passes(positions, bones, weights, kinds, frames, tables, lods, budget_frames)


def _passes(positions, bones, weights, kinds: int, frames: int, tables, lods: dict, budget_frames: int = 0):
    """:func:`_clip_pass` and :func:`_lod_pass` over ``frames`` frames a pass at a time, each pass's
    (B, 4, kinds, 3, n) float32 table from ``tables(f0, n)`` → :func:`linear_clip_pass`' figures."""
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    bones = np.ascontiguousarray(bones, dtype=np.int64)
    weights = np.ascontiguousarray(weights, dtype=np.float64)
    v = len(positions)
    fit = np.zeros(v)
    drift = np.zeros((kinds - 2, v))
    vlo = np.full((kinds - 2, v, 3), np.inf)
    vhi = np.full((kinds - 2, v, 3), -np.inf)
    lod_out = {k: np.zeros(len(sel)) for k, (sel, _, _) in lods.items()}
    lod_in = {
        k: (
            np.asarray(sel, np.int64),
            np.ascontiguousarray(bk, np.int64),
            np.ascontiguousarray(wk, np.float64),
        )
        for k, (sel, bk, wk) in lods.items()
    }
    step = max(1, min(FRAMES_PER_PASS, budget_frames or FRAMES_PER_PASS))
    order = np.lexsort(bones.T[::-1])  # vertices sharing bones in a row: their matrices stay in cache
    for f0 in range(0, frames, step):
        table = tables(f0, min(step, frames - f0))
        _clip_pass(positions, bones, weights, order, table, fit, drift, vlo, vhi)
        for k, (sel, bk, wk) in lod_in.items():
            if len(sel):
                _lod_pass(positions, bones, weights, sel, bk, wk, table, lod_out[k])
    return np.sqrt(fit), np.sqrt(drift), vlo, vhi, {k: np.sqrt(e) for k, e in lod_out.items()}


@kernel(inline="always")
def _affine_into(lbs, tex, f, b, px, py, pz, out):  # pragma: no cover - compiled
    """out (3, 4) float64: the 3×4 matrix [A | c] the mode's skinner applies for bone b at frame f of
    ``tex`` (F, S, T, 4), pivot (px, py, pz): :func:`bonevat.decode.affine_components`' float64
    operations in its order (the lbs quaternion's R(q / |q|) times s; c = (p + moved) − A p)."""
    if lbs:
        x, y, z, w = tex[f, b, 1, 0], tex[f, b, 1, 1], tex[f, b, 1, 2], tex[f, b, 1, 3]
        r = 2.0 / (((x * x + y * y) + z * z) + w * w)
        xx, yy, zz, xy, xz, yz = x * x, y * y, z * z, x * y, x * z, y * z
        wx, wy, wz = w * x, w * y, w * z
        s = tex[f, b, 0, 3]
        out[0, 0] = (1.0 - r * (yy + zz)) * s
        out[0, 1] = (r * (xy - wz)) * s
        out[0, 2] = (r * (xz + wy)) * s
        out[1, 0] = (r * (xy + wz)) * s
        out[1, 1] = (1.0 - r * (xx + zz)) * s
        out[1, 2] = (r * (yz - wx)) * s
        out[2, 0] = (r * (xz - wy)) * s
        out[2, 1] = (r * (yz + wx)) * s
        out[2, 2] = (1.0 - r * (xx + yy)) * s
        m0, m1, m2 = tex[f, b, 0, 0], tex[f, b, 0, 1], tex[f, b, 0, 2]
    else:
        for i in range(3):
            for j in range(3):
                out[i, j] = tex[f, b, i, j]
        m0, m1, m2 = tex[f, b, 0, 3], tex[f, b, 1, 3], tex[f, b, 2, 3]
    out[0, 3] = (px + m0) - ((out[0, 0] * px + out[0, 1] * py) + out[0, 2] * pz)
    out[1, 3] = (py + m1) - ((out[1, 0] * px + out[1, 1] * py) + out[1, 2] * pz)
    out[2, 3] = (pz + m2) - ((out[2, 0] * px + out[2, 1] * py) + out[2, 2] * pz)


@kernel
def _pass_table(lbs, deltas, texels, pivots, stored, stored_pivots, f0, table):  # pragma: no cover
    """table (B, 4, 2 + P, 3, n) float32 of the frames f0 ≤ f < f0 + n, as :func:`linear_clip_pass`
    receives it: kind 0 the exact deltas' rows D (deltas (F, ≥B, 4, 4)), 1 D_fit − D (the affines of
    ``texels`` (F, ≥B, T, 4) with ``pivots`` (B, 3)), 2 + p D_p − D_fit (of stored (P, F, ≥B, T, 4)
    with stored_pivots (P, B, 3)), each difference formed in float64 and rounded once to float32."""
    bones, kinds, frames = table.shape[0], table.shape[2], table.shape[4]
    fitted = np.empty((3, 4))
    st = np.empty((3, 4))
    for g in range(frames):  # frame-major, as the deltas and texels lie
        f = f0 + g
        for b in range(bones):
            px, py, pz = pivots[b, 0], pivots[b, 1], pivots[b, 2]
            _affine_into(lbs, texels, f, b, px, py, pz, fitted)
            for i in range(3):
                for j in range(4):
                    e = deltas[f, b, i, j]
                    table[b, j, 0, i, g] = np.float32(e)
                    table[b, j, 1, i, g] = np.float32(fitted[i, j] - e)
            for p in range(kinds - 2):
                sp = stored_pivots[p, b]
                _affine_into(lbs, stored[p], f, b, sp[0], sp[1], sp[2], st)
                for i in range(3):
                    for j in range(4):
                        table[b, j, 2 + p, i, g] = np.float32(st[i, j] - fitted[i, j])


def clip_pass(positions, bones, weights, mode: str, deltas, texels, pivots, stored: list, lods: dict):
    """:func:`linear_clip_pass` of a whole clip with each pass's table formed by :func:`_pass_table`
    from the clip's deltas (F, B, 4, 4), fitted texels (F, S, T, 4) and pivots (B, 3), and each
    precision's stored (texels, pivots) in ``stored``: the same float32 tables as the numpy
    :func:`bonevat.decode.affine_components` and differences give, so the same figures."""
    nb = len(pivots)
    kinds = 2 + len(stored)
    stored_tx = np.empty((len(stored), len(texels), nb, *texels.shape[2:]))
    stored_pv = np.empty((len(stored), nb, 3))
    for p, (tx, pv) in enumerate(stored):
        stored_tx[p] = tx[:, :nb]
        stored_pv[p] = pv[:nb]
    deltas = np.ascontiguousarray(deltas, dtype=np.float64)
    texels = np.ascontiguousarray(texels, dtype=np.float64)
    pivots = np.ascontiguousarray(pivots, dtype=np.float64)

    def tables(f0, n):
        table = np.empty((nb, 4, kinds, 3, n), np.float32)
        _pass_table(mode == "lbs", deltas, texels, pivots, stored_tx, stored_pv, f0, table)
        return table

    return _passes(positions, bones, weights, kinds, len(deltas), tables, lods)


@kernel
def _rounding_pass(positions, bones, s, order, table, worst):  # pragma: no cover - compiled
    """worst[v, c] = max(worst[v, c], max over f of |Σ_{k<3} s[v, c, k] (D_{b_k} − D_{b_3})(f) x_v|²)
    for the vertices v in ``order``; table (B, 3, 4, F)."""
    cands = s.shape[1]
    frames = table.shape[3]
    pts = np.empty((4, 3, frames))
    err = np.empty((3, frames))
    for j in range(order.shape[0]):
        v = order[j]
        x, y, z = positions[v, 0], positions[v, 1], positions[v, 2]
        for i in range(4):
            b = bones[v, i]
            for c in range(3):
                m = table[b, c]
                p = pts[i, c]
                for f in range(frames):
                    p[f] = ((m[0, f] * x + m[1, f] * y) + m[2, f] * z) + m[3, f]
        for i in range(3):
            for c in range(3):
                p, q = pts[i, c], pts[3, c]
                for f in range(frames):
                    p[f] -= q[f]
        for k in range(cands):
            s0, s1, s2 = s[v, k, 0], s[v, k, 1], s[v, k, 2]
            for c in range(3):  # the error's coordinates over the frames (a loop LLVM vectorises)
                p0, p1, p2, e = pts[0, c], pts[1, c], pts[2, c], err[c]
                for f in range(frames):
                    e[f] = (s0 * p0[f] + s1 * p1[f]) + s2 * p2[f]
            worst[v, k] = _largest_square(err[0], err[1], err[2], frames, worst[v, k])


def rounding_errors(positions, bones, weights, counts, deltas, bits: int = 8, steps: int = 1) -> np.ndarray:
    """Each candidate rounding's worst distance over the frames from the exact-weight skin, (V, C):
    :func:`bonevat.encode.optweights.rounding_errors` (its arguments, less the chunking budget)."""
    v, c = counts.shape[:2]
    s = np.ascontiguousarray((counts / float(steps * (2**bits - 1)) - weights[:, None, :])[..., :3])
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    bones = np.ascontiguousarray(bones, dtype=np.int64)
    worst = np.zeros((v, c))
    order = np.lexsort(bones.T[::-1])
    for f0 in range(0, len(deltas), FRAMES_PER_PASS):
        _rounding_pass(
            positions, bones, s, order, _frames_last(deltas[f0 : f0 + FRAMES_PER_PASS, :, :3]), worst
        )
    return np.sqrt(worst)


#: Frames whose frames-last matrices :func:`rounding_errors_of_groups` forms at once, for every group
#: to read (B × 12 × 1,024 float64: 12 MiB for 128 bones).
GROUP_FRAMES = 16 * FRAMES_PER_PASS


def rounding_errors_of_groups(
    items: list, clips: list, bits: int, steps: int, block: int
) -> list[np.ndarray]:
    """:func:`rounding_errors` of each (positions, bones, weights, counts) in ``items`` over the frames
    of every (F_c, B, 4, 4) deltas in ``clips`` (as over their concatenation), each item ``block``
    vertices at a time: every chunk of frames is made frames-last once for all of them (where one call
    per item made it again for each). The same figures: each vertex's worst is the largest of the
    same per-frame values, in whichever order and chunks."""
    worst = [np.zeros(c.shape[:2]) for _, _, _, c in items]
    for tables in _frame_tables(clips):
        for (positions, bones, weights, counts), out in zip(items, worst, strict=True):
            for v0 in range(0, len(positions), block):
                sl = slice(v0, v0 + block)
                s = np.ascontiguousarray(
                    (counts[sl] / float(steps * (2**bits - 1)) - weights[sl, None, :])[..., :3]
                )
                p = np.ascontiguousarray(positions[sl], dtype=np.float64)
                b = np.ascontiguousarray(bones[sl], dtype=np.int64)
                order = np.lexsort(b.T[::-1])
                for table in tables:
                    _rounding_pass(p, b, s, order, table, out[sl])
    return [np.sqrt(w) for w in worst]


def _frame_tables(clips: list):
    """Lists of frames-last (B, 3, 4, ≤ FRAMES_PER_PASS) matrices of the clips' frames, in order, each
    list about GROUP_FRAMES frames (a pass never spans two clips)."""
    batch, frames = [], 0
    for deltas in clips:
        for f0 in range(0, len(deltas), FRAMES_PER_PASS):
            batch.append(_frames_last(deltas[f0 : f0 + FRAMES_PER_PASS, :, :3]))
            frames += batch[-1].shape[-1]
            if frames >= GROUP_FRAMES:
                yield batch
                batch, frames = [], 0
    if batch:
        yield batch
